//! A background training that fails stops the run with the worker's own words, after the
//! loop's results are written (its own process: background training is enabled process-wide).
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::os::unix::fs::PermissionsExt;

#[test]
fn a_failing_background_training_stops_the_run_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    // A stand-in for `s2s worker train-target`: it reads nothing, says it has, and fails.
    let worker = dir.path().join("worker.sh");
    std::fs::write(&worker, "#!/bin/sh\necho loaded\necho 'error: the disk is full' >&2\nexit 1\n").unwrap();
    std::fs::set_permissions(&worker, std::fs::Permissions::from_mode(0o755)).unwrap();
    s2s_engine::run::enable_background_training(worker);
    let config = s2s_engine::RunConfig::from_toml(
        "iterations = 1\ntrain-steps = 2\nbatch-size = 2\nenvs = 2\nimage-size = 32\neval-episodes = 1\nheld-out-episodes = 0\n[target]\nsteps = 2\nbatch-size = 2\n",
        "test",
    )
    .unwrap();
    let root = dir.path().join("run");
    let error = s2s_engine::run(&root, &config, 2, |_| {}).unwrap_err().to_string();
    assert!(error.contains("background training of target seeds-only") && error.contains("error: the disk is full"), "{error}");
    // Nothing the loop made is lost: its iteration is reported and its checkpoint kept.
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(root.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["iterations"].as_array().unwrap().len(), 1);
    assert!(root.join("iterations/iter-000/checkpoint/checkpoint.json").is_file());
    assert!(!root.join("target/seeds-only/checkpoint/checkpoint.json").exists());
}
