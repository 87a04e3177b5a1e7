//! `s2s run` end to end on a tiny configuration: it finishes, reports, and after a SIGKILL in
//! the middle of each stage a rerun finishes with exactly the result of an uninterrupted run.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

const TINY: &str = "iterations = 2\nrollouts-per-iteration = 4\ntrain-steps = 4\nbatch-size = 4\nenvs = 2\nimage-size = 32\neval-episodes = 1\nverifier = \"none\"\n";

fn s2s() -> Command {
    Command::new(env!("CARGO_BIN_EXE_s2s"))
}

fn run_to_end(config: &Path, out: &Path) {
    let output = s2s().args(["run", "--quiet", "--config"]).arg(config).arg("--out").arg(out).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
}

fn json(args: &[&str]) -> serde_json::Value {
    let output = s2s().args(args).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

/// What must be identical between runs: the report's figures (not its timings) and every
/// episode of the curated dataset (via its per-episode trajectory metrics and outcomes).
fn result_of(run: &Path) -> serde_json::Value {
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    let rows: Vec<serde_json::Value> = report["iterations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| serde_json::json!([r["iteration"], r["success_rate"], r["rollouts"], r["admitted"], r["dataset_episodes"], r["rollout_successes"]]))
        .collect();
    let dataset = run.join("dataset");
    let check = json(&["data", "check", dataset.to_str().unwrap(), "--json"]);
    assert_eq!(check["problems"], serde_json::json!([]), "{check}");
    let metrics = json(&["metrics", dataset.to_str().unwrap(), "--json"]);
    let info = json(&["data", "info", dataset.to_str().unwrap(), "--json"]);
    serde_json::json!({"rows": rows, "episodes": metrics["episodes"], "frames": info["frames"], "origins": info["origins"]})
}

#[test]
fn a_sigkill_in_any_stage_then_a_rerun_equals_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let reference = dir.path().join("reference");
    run_to_end(&config, &reference);
    let expected = result_of(&reference);
    assert_eq!(expected["rows"].as_array().unwrap().len(), 2);
    // Seeds (4) plus every admitted rollout of iteration 0 (verifier none admits all 4).
    assert_eq!(expected["origins"], serde_json::json!({"collector": 4, "seed": 4}));
    let md = std::fs::read_to_string(reference.join("report.md")).unwrap();
    assert!(md.contains("| 0 | cylinder-to-box |") && md.contains("plots/success.svg"));
    assert!(std::fs::read_to_string(reference.join("plots/success.svg")).unwrap().starts_with("<svg"));

    for stage in ["train", "eval", "rollouts"] {
        let out = dir.path().join(format!("killed-in-{stage}"));
        let mut child = s2s()
            .args(["run", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&out)
            .env("S2S_DEBUG_PAUSE_STAGE", stage)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        assert!(lines.any(|l| l.is_ok_and(|l| l.contains(&format!("paused in stage {stage}")))), "never reached {stage}");
        assert!(Command::new("kill").args(["-9", &child.id().to_string()]).status().unwrap().success());
        child.wait().unwrap();
        // Rerunning the same command resumes.
        run_to_end(&config, &out);
        assert_eq!(result_of(&out), expected, "after a SIGKILL in {stage}");
    }

    // --resume continues a finished run without redoing anything, and other settings are refused.
    let resumed = s2s().args(["run", "--quiet", "--resume"]).arg(&reference).output().unwrap();
    assert!(resumed.status.success());
    let other = s2s().args(["run", "--quiet", "--gamma", "3", "--config"]).arg(&config).arg("--out").arg(&reference).output().unwrap();
    assert_eq!(other.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&other.stderr).contains("other settings"));
}

#[test]
fn bad_run_configs_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (text, key) in [("gama = 3.0\n", "gama"), ("gamma = 12.0\n", "gamma"), ("rollouts-per-iteration = 0\n", "rollouts-per-iteration")] {
        let config = dir.path().join("bad.toml");
        std::fs::write(&config, text).unwrap();
        let output = s2s().args(["run", "--config"]).arg(&config).arg("--out").arg(dir.path().join("never")).output().unwrap();
        assert_eq!(output.status.code(), Some(2), "{text}");
        assert!(String::from_utf8_lossy(&output.stderr).contains(key), "{}", String::from_utf8_lossy(&output.stderr));
        assert!(!dir.path().join("never").exists());
    }
}
