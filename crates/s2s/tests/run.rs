//! `s2s run` end to end on a tiny configuration: it finishes, reports, and after a SIGKILL in
//! the middle of each stage a rerun finishes with exactly the result of an uninterrupted run.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

const TINY: &str = "iterations = 2\nrollouts-per-iteration = 4\nrollout-starts = \"frontier\"\ntrain-steps = 4\nbatch-size = 4\nenvs = 2\nimage-size = 32\neval-episodes = 1\nverifier = \"none\"\ncompute-matched-baseline = true\nheld-out-episodes = 2\n[target]\nsteps = 4\nepochs = 0.02\nbatch-size = 4\n";

fn s2s() -> Command {
    Command::new(env!("CARGO_BIN_EXE_s2s"))
}

fn run_to_end(config: &Path, out: &Path) {
    let output = s2s().args(["run", "--quiet", "--config"]).arg(config).arg("--out").arg(out).output().unwrap();
    assert!(output.status.success(), "{}\n{}", output.status, String::from_utf8_lossy(&output.stderr));
}

/// As [`run_to_end`], with the target models trained after the loop in the run's own process
/// instead of beside it in child processes.
fn run_to_end_in_one_process(config: &Path, out: &Path) {
    let output = s2s().args(["run", "--quiet", "--config"]).arg(config).arg("--out").arg(out).env("S2S_BACKGROUND_TRAINING", "0").output().unwrap();
    assert!(output.status.success(), "{}\n{}", output.status, String::from_utf8_lossy(&output.stderr));
}

/// Waits (up to 10 s) until no `s2s worker` process of the run in `out` is left.
fn no_worker_outlives(out: &Path) {
    let workers = || -> Vec<String> {
        let Ok(entries) = std::fs::read_dir("/proc") else { return Vec::new() };
        entries
            .filter_map(|e| std::fs::read(e.ok()?.path().join("cmdline")).ok())
            .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
            .filter(|c| c.contains("worker train-target") && c.contains(out.to_str().unwrap()))
            .collect()
    };
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while !workers().is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_eq!(workers(), Vec::<String>::new(), "a worker outlived its killed run");
}

/// A digest of a trained model's weights: every tensor's name and bytes (not the file's bytes,
/// which hold burn's random parameter ids).
fn weights_digest(checkpoint: &Path) -> u64 {
    use std::hash::{Hash, Hasher};
    let reader = burn_pack::Reader::from_file_exact(checkpoint.join("model.bpk")).unwrap();
    let mut names = reader.tensor_names();
    names.sort_unstable();
    assert!(!names.is_empty());
    let mut hasher = std::hash::DefaultHasher::new();
    for name in names {
        (name, reader.tensor_data(name).unwrap()).hash(&mut hasher);
    }
    hasher.finish()
}

fn json(args: &[&str]) -> serde_json::Value {
    let output = s2s().args(args).output().unwrap();
    // The status says a signal where stderr is empty (a command killed, not failed).
    assert!(output.status.success(), "s2s {args:?}: {}\n{}", output.status, String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

/// What must be identical between runs: the report's figures (not its timings) and every
/// episode of the curated dataset (via its per-episode trajectory metrics and outcomes).
fn result_of(run: &Path) -> serde_json::Value {
    let mut result = loop_result_of(run);
    // The target models bit for bit (trained beside the loop or after it, resumed or not).
    let target_weights: Vec<u64> = ["seeds-only", "curated"].iter().map(|v| weights_digest(&run.join("target").join(v).join("checkpoint"))).collect();
    result["target_weights"] = serde_json::json!(target_weights);
    result
}

/// [`result_of`] without the target models' weights (for runs that train none).
fn loop_result_of(run: &Path) -> serde_json::Value {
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
    serde_json::json!({"rows": rows, "target": report["target"], "baseline": report["baseline"], "held_out": report["held_out"], "episodes": metrics["episodes"], "frames": info["frames"], "origins": info["origins"]})
}

/// `scripts/results.py` on a manifest naming `run` (and `paper`'s tables) as two run seeds:
/// docs/RESULTS.md's tables hold the run's own figures, pooled, and the README's summary block is
/// replaced; a missing run is one error line with exit 2.
fn the_results_page_comes_from_the_runs(run: &Path, paper: &Path, dir: &Path, expected: &serde_json::Value) {
    std::fs::create_dir_all(dir).unwrap();
    let (manifest, out, readme) = (dir.join("results.toml"), dir.join("RESULTS.md"), dir.join("README.md"));
    let run_s = run.to_str().unwrap();
    std::fs::write(
        &manifest,
        format!(
            "machine = \"the test's\"\n[[default]]\ntask = \"cylinder-to-box\"\ncommand = \"s2s run\"\nruns = [\"{run_s}\", \"{run_s}\"]\n\
             paper = {{ task = \"Can Stacking\", seeds-only = 7.5, seed2scale = 65.9 }}\n\
             [[verifier]]\nname = \"none\"\ncommand = \"s2s run\"\npairs = [[\"{run_s}\", \"{run_s}\"]]\n\
             [[paper]]\ncommand = \"s2s experiment paper\"\ngrid-episodes = 1\nfiles = [\"{tables}\", \"{tables}\"]\n",
            tables = paper.join("tables.json").display()
        ),
    )
    .unwrap();
    std::fs::write(&readme, "# x\n<!-- results-summary: generated by scripts/results.py -->\nold\n<!-- /results-summary -->\nafter\n").unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/results.py");
    let archive = dir.join("archive");
    let generate = |manifest: &Path, collect: bool| {
        let mut command = Command::new("python3");
        command.arg(&script).arg("--archive").arg(&archive).arg("--manifest").arg(manifest).arg("--out").arg(&out).arg("--readme").arg(&readme);
        if collect {
            command.arg("--collect");
        }
        command.output().unwrap()
    };
    // From the runs into the archive, then from the archive alone: the same page.
    let output = generate(&manifest, true);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let page = std::fs::read_to_string(&out).unwrap();
    assert!(archive.join(run_s.trim_start_matches('/')).join("report.json").is_file());
    let output = generate(&manifest, false);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), page, "the archive alone gives another page");
    let held = |model: &str| {
        let row = expected["held_out"].as_array().unwrap().iter().find(|r| r["model"] == model).unwrap();
        (row["successes"].as_u64().unwrap(), row["episodes"].as_u64().unwrap())
    };
    for model in ["collector iteration 0", "collector", "target seeds-only", "target curated"] {
        let (k, n) = held(model);
        // Pooled over the two "run seeds": twice the counts.
        assert!(page.contains(&format!("{}/{} = ", 2 * k, 2 * n)), "{model}: {page}");
        assert!(page.contains(&format!("{k}/{n} = ")), "{model}: {page}");
    }
    assert!(page.contains("spread over run seeds") && page.contains("the test's") && page.contains("Share of the oracle's held-out gain"), "{page}");
    // Table II over the two copies: 4 MimicGen episodes each replay, 4 collector rollouts each fail.
    assert!(page.contains("| cylinder-to-box | mimicgen | 8, 8 |") && page.contains("8/8 = 100.0 %") && page.contains("0/8 = 0.0 %"), "{page}");
    assert!(page.contains("| cylinder-to-box | seeds |") && page.contains("Table III"), "{page}");
    let summary = std::fs::read_to_string(&readme).unwrap();
    assert!(
        summary.contains("(Can Stacking)") && summary.contains("docs/RESULTS.md") && !summary.contains("old") && summary.ends_with("after\n"),
        "{summary}"
    );
    for (runs, expected) in [("no/such/run", "no/such/run/report.json does not exist in the archive"), ("runs/../../etc", "goes up a directory")] {
        std::fs::write(&manifest, format!("[[default]]\ntask = \"cylinder-to-box\"\ncommand = \"s2s run\"\nruns = [\"{runs}\"]\n")).unwrap();
        for collect in [false, true] {
            let refused = generate(&manifest, collect);
            let stderr = String::from_utf8_lossy(&refused.stderr);
            assert_eq!(refused.status.code(), Some(2), "{stderr}");
            assert!(stderr.trim().lines().count() == 1 && stderr.contains(expected), "{stderr}");
        }
    }
}

/// The README's `s2s verify` and `s2s verify calibrate` on RUN/iterations/iter-000/rollouts, as
/// written: the reference seeds are found in the run's dataset, and the learned verifier
/// (trained from them) is calibrated against the oracle. Nothing of the run changes.
fn the_readme_verify_commands_work_on_a_runs_rollouts(run: &Path) {
    let rollouts = run.join("iterations/iter-000/rollouts");
    let before = listing(run);
    for verifier in ["oracle", "learned"] {
        let output = s2s().args(["verify", "calibrate", "--data"]).arg(&rollouts).args(["--verifier", verifier, "--json"]).output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "calibrate {verifier}: {stderr}");
        let json = stdout_of(&output);
        assert_eq!((json["verifier"].as_str(), json["calibration"]["episodes"].as_u64()), (Some(verifier), Some(4)), "{json}");
        for key in ["precision", "recall", "auroc", "true_positives", "false_positives"] {
            assert!(json["calibration"].get(key).is_some(), "{key}: {json}");
        }
        let output = s2s().args(["verify", "--quiet", "--data"]).arg(&rollouts).args(["--verifier", verifier, "--json"]).output().unwrap();
        assert!(output.status.success(), "verify {verifier}: {}", String::from_utf8_lossy(&output.stderr));
        assert_eq!(stdout_of(&output)["scored"].as_u64(), Some(4));
    }
    // `--learned-config`: a `[learned]` table changes how it learns; an unknown key is refused.
    let alone = tempfile::tempdir().unwrap();
    let settings = alone.path().join("learned.toml");
    let calibrate_with = |text: &str| {
        std::fs::write(&settings, text).unwrap();
        s2s()
            .args(["verify", "calibrate", "--data"])
            .arg(&rollouts)
            .args(["--verifier", "learned", "--json", "--learned-config"])
            .arg(&settings)
            .output()
            .unwrap()
    };
    let changed = calibrate_with("[learned]\nscale = \"change\"\nmargin = 0.3\nunfinished-before = 0.5\n");
    assert!(changed.status.success(), "{}", String::from_utf8_lossy(&changed.stderr));
    assert_eq!(stdout_of(&changed)["calibration"]["episodes"].as_u64(), Some(4));
    let unknown = calibrate_with("scale = \"change\"\nmarginn = 0.3\n");
    let stderr = String::from_utf8_lossy(&unknown.stderr);
    assert_eq!(unknown.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("learned.toml") && stderr.contains("marginn"), "{stderr}");
    let out_of_range = calibrate_with("unfinished-before = 0.99\n");
    assert_eq!(out_of_range.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out_of_range.stderr).contains("learned.unfinished-before must be within"));
    // Rollouts that are not in a run name the flag that gives the seeds.
    let copy = alone.path().join("rollouts");
    assert!(Command::new("cp").arg("-r").arg(&rollouts).arg(&copy).status().unwrap().success());
    let output = s2s().args(["verify", "--data"]).arg(&copy).args(["--verifier", "learned"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--reference") && stderr.lines().count() == 1, "{stderr}");
    assert_eq!(listing(run), before, "verify changed the run");
}

#[test]
fn a_sigkill_in_any_stage_then_a_rerun_equals_an_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let reference = dir.path().join("reference");
    // The reference trains its target models in its own process; every other run of this test
    // trains them in child processes beside the loop, and must end with the same weights.
    run_to_end_in_one_process(&config, &reference);
    let expected = result_of(&reference);
    the_readme_verify_commands_work_on_a_runs_rollouts(&reference);
    assert_eq!(expected["rows"].as_array().unwrap().len(), 2);
    // Table I: the target trained on the seeds alone and on the curated data, both evaluated.
    let target = expected["target"].as_array().unwrap();
    assert_eq!(target.len(), 1, "{expected}");
    assert_eq!(target[0]["task"], "cylinder-to-box");
    assert!(target[0]["seeds_only"].is_f64() && target[0]["curated"].is_f64());
    for variant in ["seeds-only", "curated"] {
        let checkpoint = reference.join("target").join(variant).join("checkpoint/checkpoint.json");
        let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&checkpoint).unwrap()).unwrap();
        assert_eq!(meta["family"], "flow-matching");
        let episodes = meta["training"]["episodes"].as_u64().unwrap();
        assert_eq!(episodes, if variant == "seeds-only" { 4 } else { 8 }, "{variant}");
        // `epochs = 0.02`: the 4 seeds' few hundred frames keep `steps = 4`; the curated
        // training makes ceil(0.02 x frames / 4) steps where that is more.
        let frames = meta["training"]["frames"].as_u64().unwrap();
        if variant == "curated" {
            assert_eq!(Some(frames), expected["frames"].as_u64(), "the curated model trains on the whole of D");
        }
        let steps = 4u64.max((0.02 * frames as f64 / 4.0).ceil() as u64);
        assert_eq!(meta["training"]["steps"].as_u64(), Some(steps), "{variant}: {frames} frames");
        assert_eq!(target[0][format!("{}_steps", variant.replace('-', "_"))].as_u64(), Some(steps), "report.json names them");
    }
    assert!(target[0]["curated_steps"].as_u64() > Some(4), "the curated D is long enough to lengthen its training: {expected}");
    // The compute-matched baseline: the seeds alone for both iterations' steps (warm start).
    let baseline = expected["baseline"].as_array().unwrap();
    assert_eq!((baseline.len(), baseline[0]["steps"].as_u64()), (1, Some(8)), "{expected}");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(reference.join("baseline/checkpoint/checkpoint.json")).unwrap()).unwrap();
    assert_eq!((meta["training"]["episodes"].as_u64(), meta["training"]["steps"].as_u64()), (Some(4), Some(8)));
    // Every model on the held-out starts, with its interval.
    let held_out = expected["held_out"].as_array().unwrap();
    let models: Vec<&str> = held_out.iter().map(|r| r["model"].as_str().unwrap()).collect();
    assert_eq!(models, ["collector iteration 0", "collector", "baseline", "target seeds-only", "target curated"], "{expected}");
    assert!(held_out.iter().all(|r| r["episodes"] == 2 && r["wilson_95"].as_array().unwrap().len() == 2));
    // Seeds (4) plus every admitted rollout of iteration 0 (verifier none admits all 4).
    assert_eq!(expected["origins"], serde_json::json!({"collector": 4, "seed": 4}));
    let md = std::fs::read_to_string(reference.join("report.md")).unwrap();
    assert!(md.contains("| 0 | cylinder-to-box |") && md.contains("plots/success.svg") && md.contains("Table I"));
    assert!(md.contains("Compute-matched baseline") && md.contains("rollout starts frontier") && md.contains("Held-out evaluation"), "{md}");
    assert!(std::fs::read_to_string(reference.join("plots/success.svg")).unwrap().starts_with("<svg"));

    verify_the_curated_dataset(&reference.join("dataset"));
    admitted_rollouts_keep_their_pictures(&reference);
    the_paper_tables_come_from_the_run_without_changing_it(&reference, &dir.path().join("paper"), &expected);
    the_results_page_comes_from_the_runs(&reference, &dir.path().join("paper"), &dir.path().join("results"), &expected);

    // The target stage twice: its training in a child process beside the loop (the default),
    // and in the run's own process.
    for (stage, background) in [("train", "1"), ("eval", "1"), ("rollouts", "1"), ("target", "1"), ("target", "0")] {
        let out = dir.path().join(format!("killed-in-{stage}-{background}"));
        let mut child = s2s()
            .args(["run", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&out)
            .env("S2S_DEBUG_PAUSE_STAGE", stage)
            .env("S2S_BACKGROUND_TRAINING", background)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
        assert!(lines.any(|l| l.is_ok_and(|l| l.contains(&format!("paused in stage {stage}")))), "never reached {stage}");
        assert!(Command::new("kill").args(["-9", &child.id().to_string()]).status().unwrap().success());
        child.wait().unwrap();
        // Its background trainings end with it (they see their stdin close).
        no_worker_outlives(&out);
        // Rerunning the same command resumes.
        run_to_end(&config, &out);
        assert_eq!(result_of(&out), expected, "after a SIGKILL in {stage} (background training {background})");
    }

    // --resume continues a finished run without redoing anything, and other settings are refused.
    let resumed = s2s().args(["run", "--quiet", "--resume"]).arg(&reference).output().unwrap();
    assert!(resumed.status.success());
    let other = s2s().args(["run", "--quiet", "--gamma", "3", "--config"]).arg(&config).arg("--out").arg(&reference).output().unwrap();
    assert_eq!(other.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&other.stderr).contains("other settings"));

    // A trained target model of another preset than the config's is not silently reused.
    let config_path = reference.join("config.toml");
    let mut saved: toml::Value = toml::from_str(&std::fs::read_to_string(&config_path).unwrap()).unwrap();
    saved["target"]["preset"] = toml::Value::String("gpu".into());
    std::fs::write(&config_path, toml::to_string(&saved).unwrap()).unwrap();
    let mismatched = s2s().args(["run", "--quiet", "--resume"]).arg(&reference).output().unwrap();
    let stderr = String::from_utf8_lossy(&mismatched.stderr);
    assert_eq!(mismatched.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("target/seeds-only/checkpoint") && stderr.contains("'cpu' checkpoint, expected preset 'gpu'"), "{stderr}");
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

#[test]
fn the_vlm_verifier_judges_through_the_server_and_a_dead_server_stops_the_run_losing_nothing() {
    use s2s_verify::local_server::{LocalServer, Reply};
    let server = LocalServer::start(|request| {
        let images = request
            .json()
            .map_or(0, |body| body["messages"][0]["content"].as_array().map_or(0, |parts| parts.iter().filter(|p| p["type"] == "image_url").count()));
        // 2 reference frames + 2 rollout frames, or the request is refused.
        if images == 4 { Reply::chat(r#"{"score": 8, "success": true, "reason": "fine"}"#) } else { Reply::error(400, &format!("{images} images")) }
    })
    .unwrap();
    let dead_port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("vlm.toml");
    let tiny_vlm = |endpoint: &str| {
        TINY.replace("verifier = \"none\"", "verifier = \"vlm\"")
            + &format!("[vlm]\nendpoint = \"{endpoint}\"\nmodel = \"local\"\nframes = 2\nimage-size = 32\nretries = 0\n")
    };
    std::fs::write(&config, tiny_vlm(&format!("http://127.0.0.1:{dead_port}/v1"))).unwrap();
    let out = dir.path().join("run");
    let failed = s2s().args(["run", "--quiet", "--config"]).arg(&config).arg("--out").arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert_eq!(failed.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("scored none of the 2 rollouts") && stderr.contains("cannot reach"), "{stderr}");
    // The seeds are intact and nothing of the failed batch was stored.
    let info = json(&["data", "info", out.join("dataset").to_str().unwrap(), "--json"]);
    assert_eq!(info["origins"], serde_json::json!({"seed": 4}));

    // The server is back (at another address): the same run resumes and finishes.
    std::fs::write(&config, tiny_vlm(&server.url())).unwrap();
    run_to_end(&config, &out);
    let info = json(&["data", "info", out.join("dataset").to_str().unwrap(), "--json"]);
    assert_eq!(info["origins"], serde_json::json!({"collector": 4, "seed": 4}));
    assert_eq!(server.requests(), 4);
    assert_eq!(std::fs::read_dir(out.join("verifier-cache")).unwrap().count(), 4);
}

/// `s2s experiment paper` on the finished tiny run: MimicGen data for the same N, its target
/// model, the replays and metrics; the run itself is left as it was, and a rerun reuses it all.
fn the_paper_tables_come_from_the_run_without_changing_it(run: &Path, out: &Path, expected: &serde_json::Value) {
    let args = ["experiment", "paper", "--quiet", "--json", "--run", run.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let tables = json(&args);
    assert_eq!(tables["table1"], expected["target"]);
    let row = &tables["table2"][0];
    assert_eq!(row["task"], "cylinder-to-box");
    // N = 8 curated episodes (4 seeds + 4 rollouts); MimicGen's side is the 4 seeds + 4 generated.
    assert_eq!(row["seed2scale"]["episodes"], 8);
    assert_eq!(row["mimicgen"]["episodes"], 8, "{row}");
    assert_eq!(row["mimicgen"]["replayed"], 4);
    assert_eq!(row["seed2scale"]["replayed"], 4);
    // MimicGen keeps only successes, and they replay exactly; the tiny collector's 4 (admitted
    // by verifier none) are failures and stay failures.
    assert_eq!(row["mimicgen"]["replay_success"], 1.0);
    assert_eq!(row["seed2scale"]["replay_success"], 0.0);
    let rate = row["generation_rate"].as_f64().unwrap();
    assert!(rate > 0.0 && rate <= 1.0);
    let data: Vec<&str> = tables["table3"].as_array().unwrap().iter().map(|r| r["data"].as_str().unwrap()).collect();
    assert_eq!(data, ["seeds", "mimicgen", "seed2scale"]);
    assert_eq!(tables["collector_curve"].as_array().unwrap().len(), 2);
    let md = std::fs::read_to_string(out.join("tables.md")).unwrap();
    assert!(md.contains("Table I") && md.contains("Table II") && md.contains("Table III") && md.contains("68.57%"));
    let generated = json(&["data", "info", out.join("mimicgen/cylinder-to-box").to_str().unwrap(), "--json"]);
    assert_eq!(generated["origins"], serde_json::json!({"baseline": 4}));
    assert_eq!(&result_of(run), expected, "the run directory is only read");
    // A rerun trains and generates nothing again and gives the same tables.
    let written = |path: &str| std::fs::metadata(out.join(path)).unwrap().modified().unwrap();
    let before = (written("target-mimicgen/checkpoint/checkpoint.json"), written("mimicgen/cylinder-to-box/meta/info.json"));
    assert_eq!(json(&args), tables);
    assert_eq!((written("target-mimicgen/checkpoint/checkpoint.json"), written("mimicgen/cylinder-to-box/meta/info.json")), before);
}

/// `s2s verify` on a dataset of successes (the seeds) and failures (the tiny collector's
/// rollouts): the oracle matches the predicate exactly and grades the successes; calibration of
/// success-only against it prints its table; the vlm verifier reports unscored episodes with
/// their reasons and fails only when nothing could be scored.
/// Every admitted rollout in D holds the pictures of its rollout to the bit (copied, not
/// encoded again), up to where it was cut.
fn admitted_rollouts_keep_their_pictures(run: &Path) {
    let dataset = s2s_data::LeRobotDataset::open(&run.join("dataset")).unwrap();
    let rollouts = s2s_data::LeRobotDataset::open(&run.join("iterations/iter-000/rollouts")).unwrap();
    let mut compared = 0;
    for meta in dataset.episodes().iter().filter(|m| m.provenance.as_ref().is_some_and(|p| p.origin == s2s_data::Origin::Collector)) {
        let id = meta.provenance.as_ref().unwrap().rollout_index;
        let source = rollouts.episodes().iter().find(|m| m.provenance.as_ref().unwrap().rollout_index == id).unwrap();
        let (admitted, rollout) =
            (dataset.read_episode(meta.episode_index, true).unwrap(), rollouts.read_episode(source.episode_index, true).unwrap());
        assert!(admitted.len() <= rollout.len());
        assert_eq!(admitted.frames, rollout.frames[..admitted.len()], "rollout {id}");
        compared += 1;
    }
    assert_eq!(compared, 4);
}

fn verify_the_curated_dataset(dataset: &Path) {
    let data = dataset.to_str().unwrap();
    let oracle = json(&["verify", "--data", data, "--verifier", "oracle", "--json", "--quiet"]);
    assert_eq!(oracle["episodes"], 8);
    assert_eq!(oracle["unscored"], 0);
    let verdicts = oracle["verdicts"].as_array().unwrap();
    let successes = verdicts.iter().filter(|v| v["predicate_success"] == true).count();
    assert!((4..8).contains(&successes), "{oracle}");
    for verdict in verdicts {
        assert_eq!(verdict["success"], verdict["predicate_success"], "{verdict}");
        let score = verdict["score"].as_f64().unwrap();
        if verdict["predicate_success"] == true { assert!((1.0..=10.0).contains(&score), "{verdict}") } else { assert_eq!(score, 0.0) }
    }
    let table = s2s().args(["verify", "calibrate", "--data", data, "--verifier", "success-only", "--quiet"]).output().unwrap();
    let table = String::from_utf8_lossy(&table.stdout).to_string();
    assert!(table.contains("| admitted        |") && table.contains("AUROC 1.000"), "{table}");

    // A VLM that scores the first 3 requests and then answers garbage.
    let answered = std::sync::atomic::AtomicUsize::new(0);
    let server = s2s_verify::local_server::LocalServer::start(move |_| {
        if answered.fetch_add(1, std::sync::atomic::Ordering::SeqCst) < 3 {
            s2s_verify::local_server::Reply::chat(r#"{"score": 7, "success": true}"#)
        } else {
            s2s_verify::local_server::Reply::chat("cannot tell")
        }
    })
    .unwrap();
    let vlm = |endpoint: &str| {
        s2s()
            .args(["verify", "--data", data, "--verifier", "vlm", "--endpoint", endpoint, "--model", "m", "--frames", "2", "--json", "--quiet"])
            .output()
            .unwrap()
    };
    let partly = vlm(&server.url());
    let summary = String::from_utf8_lossy(&partly.stderr).to_string();
    assert_eq!(partly.status.code(), Some(0), "{summary}");
    assert!(summary.contains("5 unscored: no score in the answer: 'cannot tell' (5x)"), "{summary}");
    let partly = stdout_of(&partly);
    assert_eq!((partly["scored"].as_u64(), partly["unscored"].as_u64(), partly["admitted"].as_u64()), (Some(3), Some(5), Some(3)));
    // Nothing listens there: nothing scored, exit 1, the reason in the summary.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dead = vlm(&format!("http://127.0.0.1:{port}/v1"));
    let summary = String::from_utf8_lossy(&dead.stderr).to_string();
    assert_eq!(dead.status.code(), Some(1), "{summary}");
    assert!(summary.contains("8 unscored: cannot reach") && summary.contains("nothing could be scored"), "{summary}");
}

/// Opens `page` in headless Chromium (scripts/setup.sh --test installs it), asserts that it
/// logs nothing to the console, that its self-check found no error, and that a screenshot of it
/// (written to `png`) is not blank; returns the self-check's attributes.
fn the_page_renders_in_headless_chromium(page: &Path, png: &Path) -> std::collections::BTreeMap<String, String> {
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    let chromium = |extra: &[&str]| {
        let output = Command::new("chromium")
            .args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--enable-logging=stderr", "--v=0"])
            .args(["--window-size=1200,2400", "--virtual-time-budget=10000"])
            .args(extra)
            .arg(&url)
            .output()
            .unwrap_or_else(|e| panic!("cannot start chromium ({e}); scripts/setup.sh --test installs it"));
        assert!(output.status.success(), "{}\n{}", output.status, String::from_utf8_lossy(&output.stderr));
        let stderr = String::from_utf8_lossy(&output.stderr).to_string();
        let console: Vec<&str> = stderr.lines().filter(|l| l.contains(":CONSOLE")).collect();
        assert!(console.is_empty(), "{} logged to the console: {console:#?}", page.display());
        String::from_utf8_lossy(&output.stdout).to_string()
    };
    let dom = chromium(&["--dump-dom"]);
    let start = dom.find("id=\"self-check\"").unwrap_or_else(|| panic!("no self-check in the page's DOM:\n{dom}"));
    let tag = &dom[start..start + dom[start..].find('>').unwrap()];
    let attributes: std::collections::BTreeMap<String, String> =
        tag.split(" data-").skip(1).filter_map(|a| a.split_once('=').map(|(k, v)| (format!("data-{k}"), v.trim_matches('"').to_string()))).collect();
    assert_eq!(attributes.get("data-errors").map(String::as_str), Some("0"), "{tag}");
    chromium(&[&format!("--screenshot={}", png.display())]);
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut pixels).unwrap();
    let channels = info.color_type.samples();
    let pixels = &pixels[..info.buffer_size()];
    let inked = pixels.chunks(channels).filter(|p| p.iter().take(3).any(|&v| v < 200)).count();
    let colours: std::collections::HashSet<&[u8]> = pixels.chunks(channels).collect();
    let total = pixels.len() / channels;
    assert!(
        inked * 100 > total && colours.len() > 20,
        "{}: the screenshot looks blank ({inked} of {total} pixels inked, {} colours)",
        png.display(),
        colours.len()
    );
    attributes
}

fn stdout_of(output: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&output.stdout).unwrap()
}

/// `s2s sweep`: each seed an ordinary run in OUT/seed-S, the figures' mean and spread over the
/// seeds; a rerun reuses the finished runs; repeated seeds are refused.
#[test]
fn a_sweep_runs_each_seed_and_reports_the_spread() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, TINY.replace("compute-matched-baseline = true\n", "")).unwrap();
    let out = dir.path().join("sweep");
    let sweep =
        |seeds: &str| s2s().args(["sweep", "--quiet", "--json", "--seeds", seeds, "--config"]).arg(&config).arg("--out").arg(&out).output().unwrap();
    let output = sweep("3,5");
    assert!(output.status.success(), "{}\n{}", output.status, String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["seeds"], serde_json::json!([3, 5]));
    let rows = report["iterations"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{report}");
    for (seed, run) in [(3, "seed-3"), (5, "seed-5")] {
        let saved: toml::Value = toml::from_str(&std::fs::read_to_string(out.join(run).join("config.toml")).unwrap()).unwrap();
        assert_eq!(saved["seed"].as_integer(), Some(seed));
        let single: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join(run).join("report.json")).unwrap()).unwrap();
        let index = if seed == 3 { 0 } else { 1 };
        assert_eq!(rows[0]["success_rate"]["values"][index], single["iterations"][0]["success_rate"]);
    }
    let values: Vec<f64> = rows[1]["dataset_episodes"]["values"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let mean = values.iter().sum::<f64>() / 2.0;
    assert!((rows[1]["dataset_episodes"]["mean"].as_f64().unwrap() - mean).abs() < 1e-9);
    assert_eq!(report["target"].as_array().unwrap().len(), 1);
    // Held-out success per model, each seed's value in seed order.
    let held_out = report["held_out"].as_array().unwrap();
    assert_eq!(held_out.len(), 4, "{report}");
    let single: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("seed-5/report.json")).unwrap()).unwrap();
    assert_eq!(held_out[0][2]["values"][1], single["held_out"][0]["success_rate"], "{report}");
    assert!(std::fs::read_to_string(out.join("sweep.md")).unwrap().contains("mean ± sample standard deviation"));
    // report.html of the sweep and of a run, in a real browser: each loads without a console
    // message or error, holds its plot (and the run's its rollout videos, all decodable), and
    // its screenshot is not blank.
    let check = the_page_renders_in_headless_chromium(&out.join("seed-3/report.html"), &dir.path().join("run.png"));
    assert_eq!(check["data-plots"], "1", "{check:?}");
    // Iteration 0's 4 rollouts, all admitted (verifier none): 2 clips.
    assert_eq!((check["data-videos"].as_str(), check["data-videos-loaded"].as_str()), ("2", "2"), "{check:?}");
    let check = the_page_renders_in_headless_chromium(&out.join("report.html"), &dir.path().join("sweep.png"));
    assert_eq!((check["data-plots"].as_str(), check["data-videos"].as_str()), ("1", "0"), "{check:?}");
    // A rerun reuses the finished runs: nothing is trained again.
    let checkpoint = out.join("seed-3/iterations/iter-000/checkpoint/model.bpk");
    let before = std::fs::metadata(&checkpoint).unwrap().modified().unwrap();
    assert!(sweep("3,5").status.success());
    assert_eq!(std::fs::metadata(&checkpoint).unwrap().modified().unwrap(), before);
    let repeated = sweep("3,3");
    assert_eq!(repeated.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&repeated.stderr).contains("the sweep's seeds repeat"));

    // A sweep of forks: each seed's run forked from this sweep's run of the same seed at
    // iteration 0, its rollouts judged by another verifier.
    let oracle = dir.path().join("oracle.toml");
    std::fs::write(&oracle, TINY.replace("compute-matched-baseline = true\n", "").replace("verifier = \"none\"", "verifier = \"oracle\"")).unwrap();
    let forks = dir.path().join("forks");
    let output = s2s()
        .args(["sweep", "--quiet", "--json", "--seeds", "3,5", "--config"])
        .arg(&oracle)
        .arg("--out")
        .arg(&forks)
        .arg("--fork")
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}\n{}", output.status, String::from_utf8_lossy(&output.stderr));
    let forked = stdout_of(&output);
    assert_eq!(forked["iterations"][0]["success_rate"]["values"], rows[0]["success_rate"]["values"], "iteration 0 is each forked run's");
    for run in ["seed-3", "seed-5"] {
        let origin: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(forks.join(run).join("fork.json")).unwrap()).unwrap();
        assert_eq!(origin, serde_json::json!({"from": out.join(run), "at": 0}));
    }
}

/// Every file under `root` with its size and modification time (to show a command wrote nothing).
fn listing(root: &Path) -> Vec<(std::path::PathBuf, u64, std::time::SystemTime)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let meta = std::fs::symlink_metadata(&path).unwrap();
            if meta.is_dir() {
                stack.push(path);
            } else {
                out.push((path, meta.len(), meta.modified().unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// `s2s run --fork RUN --fork-at K`: a new run from another's first iterations. With the same
/// settings it ends where RUN ended, bit for bit, forked at any iteration (at 1 of 3 it rebuilds
/// D(1) from the copied verdicts and trains iteration 2 on it); with another verifier it shares
/// iteration 0 and its rollouts and differs in what it admits; with fewer iterations its last
/// collector is RUN's of that iteration; a setting that decides the copied part is refused, a
/// rerun resumes the fork, and RUN is never written.
#[test]
fn a_fork_shares_the_first_iterations_and_changes_only_what_follows() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = TINY.replace("compute-matched-baseline = true\n", "").replace("iterations = 2\n", "iterations = 3\nheld-out-every-iteration = true\n")
        + "enabled = false\n";
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, &tiny).unwrap();
    let original = dir.path().join("original");
    run_to_end(&config, &original);
    let expected = loop_result_of(&original);
    let untouched = listing(&original);
    let fork = |config: &Path, at: &str, out: &Path| {
        s2s()
            .args(["run", "--quiet", "--config"])
            .arg(config)
            .arg("--out")
            .arg(out)
            .arg("--fork")
            .arg(&original)
            .args(["--fork-at", at])
            .output()
            .unwrap()
    };
    let ok = |output: std::process::Output| assert!(output.status.success(), "{}\n{}", output.status, String::from_utf8_lossy(&output.stderr));
    let last_weights = |run: &Path| weights_digest(&run.join("iterations/iter-002/checkpoint"));
    for at in ["0", "1", "2"] {
        let out = dir.path().join(format!("same-{at}"));
        ok(fork(&config, at, &out));
        assert_eq!(loop_result_of(&out), expected, "forked at {at} with the same settings");
        assert_eq!(last_weights(&out), last_weights(&original), "forked at {at}");
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(md.contains(&format!("Forked from `{}` at iteration {at}", original.display())), "{md}");
    }
    // Two iterations of the three: the last collector is the original's iteration 1, under the
    // name of a final one.
    let short = dir.path().join("short.toml");
    std::fs::write(&short, tiny.replace("iterations = 3", "iterations = 2")).unwrap();
    let out = dir.path().join("short-1");
    ok(fork(&short, "1", &out));
    let result = loop_result_of(&out);
    let row = |result: &serde_json::Value, model: &str| result["held_out"].as_array().unwrap().iter().find(|r| r["model"] == model).cloned();
    let (ours, theirs) = (row(&result, "collector").unwrap(), row(&expected, "collector iteration 1").unwrap());
    assert_eq!((&ours["successes"], &ours["episodes"]), (&theirs["successes"], &theirs["episodes"]), "{result}");
    // Its last iteration makes no rollouts: the grid figures are the original's, D is D(1).
    assert_eq!((&result["rows"][0], &result["rows"][1][1]), (&expected["rows"][0], &expected["rows"][1][1]), "{result}");

    // Another verifier: the same collector and rollouts at iteration 0, its own verdicts.
    let oracle = dir.path().join("oracle.toml");
    std::fs::write(&oracle, tiny.replace("verifier = \"none\"", "verifier = \"oracle\"")).unwrap();
    let out = dir.path().join("oracle-0");
    ok(fork(&oracle, "0", &out));
    let result = loop_result_of(&out);
    // rows: [iteration, success rate, rollouts, admitted, dataset episodes, rollout successes]
    let (ours, theirs) = (&result["rows"][0], &expected["rows"][0]);
    assert_eq!((&ours[1], &ours[2], &ours[5]), (&theirs[1], &theirs[2], &theirs[5]), "{result}\n{expected}");
    assert_eq!(theirs[3], 4, "the forked run's verifier `none` admitted all 4");
    assert!(ours[3].as_u64() <= ours[5].as_u64(), "the oracle admits no failure: {result}");
    assert_eq!(row(&result, "collector iteration 0"), row(&expected, "collector iteration 0"), "iteration 0's held-out figures are the forked run's");
    let verdicts = std::fs::read_to_string(out.join("iterations/iter-000/verdicts.jsonl")).unwrap();
    assert!(verdicts.lines().count() == 4 && !verdicts.contains("admit all"), "the oracle judged them: {verdicts}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["fork"], serde_json::json!({"from": original.canonicalize().unwrap(), "at": 0}), "report.json names the forked run");

    // Refused, naming why, with nothing created: a setting of the copied part, an iteration
    // past either run's end, an output that holds another fork or a run that is none.
    let never = dir.path().join("never");
    let other = dir.path().join("other.toml");
    std::fs::write(&other, tiny.replace("train-steps = 4", "train-steps = 5")).unwrap();
    let held_out = dir.path().join("held-out.toml");
    std::fs::write(&held_out, tiny.replace("held-out-episodes = 2", "held-out-episodes = 3")).unwrap();
    for (config, at, out, says) in [
        (&other, "0", &never, "also changes train-steps (4 there, 5 here)"),
        (&held_out, "0", &never, "also changes held-out-episodes"),
        (&config, "3", &never, "--fork-at 3 must be an iteration of both runs"),
        (&config, "1", &out, "not of"),
        (&oracle, "0", &dir.path().join("same-1"), "at iteration 1, not"),
        (&config, "0", &dir.path().join("same-0").join("iterations"), "exists and is not a run directory"),
    ] {
        let refused = fork(config, at, out);
        let stderr = String::from_utf8_lossy(&refused.stderr);
        assert_eq!(refused.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(says) && stderr.lines().count() == 1, "{says}: {stderr}");
    }
    assert!(!never.exists() && !dir.path().join(".never.fork-partial").exists());
    let into_a_run = s2s()
        .args(["run", "--quiet", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(&original)
        .arg("--fork")
        .arg(dir.path().join("same-0"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&into_a_run.stderr);
    assert_eq!(into_a_run.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("holds a run that is not a fork"), "{stderr}");
    // A rerun of a fork's command resumes it and computes nothing again.
    let computed = || {
        let mut files = listing(&out.join("dataset"));
        files.extend(
            listing(&out.join("iterations"))
                .into_iter()
                .filter(|(p, _, _)| p.to_str().unwrap().contains("/checkpoint/") || p.to_str().unwrap().contains("/rollouts/")),
        );
        files
    };
    let before = computed();
    ok(fork(&oracle, "0", &out));
    assert_eq!(computed(), before, "no checkpoint, rollout or episode written again");
    assert_eq!(loop_result_of(&out), result);
    assert_eq!(listing(&original), untouched, "the forked run was written");

    // A source whose checkpoint is damaged (one bit of the weights): refused before anything is
    // written, so the same --out takes a good fork afterwards.
    let damaged = dir.path().join("damaged");
    assert!(Command::new("cp").arg("-r").arg(&original).arg(&damaged).status().unwrap().success());
    let weights = damaged.join("iterations/iter-000/checkpoint/model.bpk");
    let mut bytes = std::fs::read(&weights).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x10;
    std::fs::write(&weights, &bytes).unwrap();
    let target = dir.path().join("from-damaged");
    let refused = s2s().args(["run", "--quiet", "--config"]).arg(&oracle).arg("--out").arg(&target).arg("--fork").arg(&damaged).output().unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("checksum") && stderr.lines().count() == 1, "{stderr}");
    assert!(!target.exists() && !dir.path().join(".from-damaged.fork-partial").exists());
}

/// `s2s run --verifier learned`: the loop trains the learned verifier from D(0)'s seeds once
/// (RUN_DIR/learned-verifier.json, kept across a resume), judges the rollouts by their pictures,
/// and its report names the verifier, shows its admitted and rejected rollouts beside the
/// simulator's outcome, and the true precision of what it admitted.
#[test]
fn a_run_with_the_learned_verifier_names_it_and_judges_by_pictures() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("learned.toml");
    let tiny =
        TINY.replace("verifier = \"none\"", "verifier = \"learned\"").replace("compute-matched-baseline = true", "compute-matched-baseline = false");
    std::fs::write(&config, tiny.replace("[target]\n", "[target]\nenabled = false\n")).unwrap();
    let out = dir.path().join("run");
    run_to_end(&config, &out);
    let model = out.join("learned-verifier.json");
    let saved: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(saved["tasks"].as_object().unwrap().len(), 1, "one model per task: {saved}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["config"]["verifier"], "learned", "{report}");
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(markdown.contains("verifier `learned`"), "{markdown}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("Rollouts: a few admitted and rejected per iteration") && (html.contains("succeeded") || html.contains("failed")),
        "report.html shows the rollouts with the outcome"
    );
    // Every verdict is the learned verifier's, scored from the pictures.
    let verdicts = std::fs::read_to_string(out.join("iterations/iter-000/verdicts.jsonl")).unwrap();
    assert_eq!(verdicts.lines().count(), 4);
    for line in verdicts.lines() {
        let verdict: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(verdict["judgement"]["rationale"].as_str().unwrap_or("").contains("seeds' ends"), "{verdict}");
    }
    // A resume loads the saved model and changes nothing.
    let before = std::fs::read(&model).unwrap();
    run_to_end(&config, &out);
    assert_eq!(std::fs::read(&model).unwrap(), before);
}

/// `s2s run --seeds DIR`: the loop starts from the seeds a dataset holds (here 4 that `s2s seeds`
/// recorded at other starts, with another seed, than the run's own would be), D(0) is those
/// seeds, and config.toml names the dataset. A dataset lerobot wrote for another robot is
/// refused before anything is created, in one line with exit 2; a resume may not change them.
#[test]
fn a_run_starts_from_the_seeds_a_dataset_holds() {
    let dir = tempfile::tempdir().unwrap();
    let seeds = dir.path().join("seeds");
    let recorded = s2s()
        .args(["seeds", "--task", "cylinder-to-box", "--image-size", "32", "--at", "corners", "--seed", "3", "--out"])
        .arg(&seeds)
        .output()
        .unwrap();
    assert!(recorded.status.success(), "{}", String::from_utf8_lossy(&recorded.stderr));
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        "iterations = 1\ntrain-steps = 4\nbatch-size = 4\nenvs = 2\nimage-size = 32\neval-episodes = 1\nheld-out-episodes = 0\n[target]\nenabled = false\n",
    )
    .unwrap();
    let run = dir.path().join("run");
    let output = s2s().args(["run", "--quiet", "--config"]).arg(&config).arg("--seeds").arg(&seeds).arg("--out").arg(&run).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    // The same action trajectories, episode by episode, and as many frames.
    let trajectories = |dataset: &Path| {
        let path = dataset.to_str().unwrap();
        (json(&["metrics", path, "--json"])["episodes"].clone(), json(&["data", "info", path, "--json"])["frames"].clone())
    };
    let d0 = run.join("dataset");
    assert_eq!(trajectories(&d0), trajectories(&seeds), "D(0) is not the dataset's seeds");
    let saved = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(saved.contains(&format!("seeds = \"{}\"", std::fs::canonicalize(&seeds).unwrap().display())), "{saved}");
    let check = json(&["data", "check", d0.to_str().unwrap(), "--json"]);
    assert_eq!(check["problems"], serde_json::json!([]), "{check}");

    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/lerobot-0.6.1-one-camera-60x80");
    let refused_run = dir.path().join("refused");
    let refused =
        s2s().args(["run", "--quiet", "--config"]).arg(&config).arg("--seeds").arg(&fixture).arg("--out").arg(&refused_run).output().unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(stderr.trim().lines().count() == 1 && stderr.contains("its cameras are [top]"), "{stderr}");
    assert!(!refused_run.exists(), "a refused run left its directory behind");
    let missing = s2s().args(["run", "--quiet", "--seeds", "/no/such/seeds", "--out"]).arg(&refused_run).output().unwrap();
    assert_eq!(missing.status.code(), Some(2), "{}", String::from_utf8_lossy(&missing.stderr));
    let resumed = s2s().args(["run", "--quiet", "--resume"]).arg(&run).arg("--seeds").arg(&seeds).output().unwrap();
    assert_eq!(resumed.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&resumed.stderr).contains("--seeds"));
}
