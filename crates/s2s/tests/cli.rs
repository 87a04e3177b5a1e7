//! Integration tests: the real `s2s` binary on the built-in tasks, real MuJoCo, real files.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

fn s2s() -> Command {
    Command::new(env!("CARGO_BIN_EXE_s2s"))
}

fn run(args: &[&str]) -> Output {
    s2s().args(args).output().expect("s2s runs")
}

fn stdout_json(output: &Output) -> serde_json::Value {
    assert!(output.status.success(), "failed: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).expect("stdout is JSON")
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).to_string()
}

/// One seed dataset of cylinder-to-box shared by the read-only tests.
fn shared_seeds() -> &'static Path {
    static SEEDS: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, path) = SEEDS.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("seeds");
        let output = run(&["seeds", "--task", "cylinder-to-box", "--out", path.to_str().unwrap()]);
        assert!(output.status.success(), "{}", stderr(&output));
        (dir, path)
    });
    path
}

/// The Python with pyarrow that `scripts/setup.sh --test` makes.
fn test_python() -> PathBuf {
    let cache = std::env::var_os("S2S_CACHE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(std::env::var_os("HOME").expect("HOME is set")).join(".cache/seed2scale"));
    let python = cache.join("test-venv/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup.sh --test", python.display());
    python
}

fn python_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/python").join(name)
}

#[test]
fn tasks_lists_the_three_builtin_tasks() {
    let json = stdout_json(&run(&["tasks", "--json"]));
    let names: Vec<&str> = json["tasks"].as_array().unwrap().iter().map(|t| t["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["cylinder-to-box", "chip-to-basket", "can-stacking"]);
    for task in json["tasks"].as_array().unwrap() {
        assert_eq!(task["grid_points"], 40);
        assert_eq!(task["control_hz"], 15);
    }
}

#[test]
fn the_expert_solves_every_builtin_task() {
    for task in ["cylinder-to-box", "chip-to-basket", "can-stacking"] {
        let json = stdout_json(&run(&["expert", "--task", task, "--json"]));
        assert_eq!(json["task"], task);
        assert_eq!(json["episodes"], 40);
        let rate = json["success_rate"].as_f64().unwrap();
        assert!(rate >= 0.95, "{task}: expert success {rate}");
    }
}

#[test]
fn the_expert_records_from_the_starts_of_a_dataset() {
    let seeds = shared_seeds();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("expert");
    let (seeds_s, out_s) = (seeds.to_str().unwrap(), out.to_str().unwrap());
    let json = stdout_json(&run(&[
        "expert",
        "--task",
        "cylinder-to-box",
        "--record",
        out_s,
        "--starts-of",
        seeds_s,
        "--origin",
        "seed",
        "--image-size",
        "16",
        "--json",
    ]));
    // One demonstration from each seed's start, in the seeds' order (the default placement).
    let sim = s2s_sim::SimModel::load(s2s_sim::Task::load("cylinder-to-box").unwrap()).unwrap();
    let expected = s2s_engine::seeds::SeedPlacement::default().starts(&sim.task.spec.start_area);
    let starts: Vec<[f64; 2]> =
        json["per_episode"].as_array().unwrap().iter().map(|e| serde_json::from_value(e["start_xy_m"].clone()).unwrap()).collect();
    assert_eq!(starts, expected, "{json}");
    let info = stdout_json(&run(&["data", "info", out_s, "--json"]));
    assert_eq!((info["episodes"].as_u64(), info["origins"]["expert"].as_u64()), (Some(4), Some(4)), "{info}");
    // No episode of that origin: refused, nothing written.
    let none = dir.path().join("none");
    let refused = run(&["expert", "--task", "cylinder-to-box", "--record", none.to_str().unwrap(), "--starts-of", seeds_s, "--origin", "collector"]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("holds no episode of cylinder-to-box"), "{}", stderr(&refused));
    assert!(!none.exists());

    // An imprecise expert (8 mm beside the axis, seeded directions), then the plain expert's
    // motion at exactly its grasp points (`--grasp-as-recorded`).
    let offset = dir.path().join("offset");
    let replayed = dir.path().join("replayed");
    let record = |out: &std::path::Path, from: &str, extra: &[&str]| {
        let mut args = vec!["expert", "--task", "cylinder-to-box", "--record", out.to_str().unwrap(), "--starts-of", from, "--image-size", "16"];
        args.extend_from_slice(extra);
        let output = run(&args);
        assert!(output.status.success(), "{}", stderr(&output));
        s2s_data::LeRobotDataset::open(out).unwrap()
    };
    let offset_data = record(&offset, seeds_s, &["--origin", "seed", "--grasp-offset-mm", "8"]);
    let replayed_data = record(&replayed, offset.to_str().unwrap(), &["--grasp-as-recorded", "--seed", "3"]);
    let grasps = |data: &s2s_data::LeRobotDataset| -> Vec<[f64; 2]> {
        (0..4).map(|i| data.read_episode(i, false).unwrap().grasp_offset_xy_m().expect("the gripper closes")).collect()
    };
    let (source, copy) = (grasps(&offset_data), grasps(&replayed_data));
    for (a, b) in source.iter().zip(&copy) {
        assert!((a[0].hypot(a[1]) - 0.008).abs() < 0.002, "8 mm beside the axis: {a:?}");
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 0.002, "the recorded grasp point is replayed: {a:?} {b:?}");
    }
    assert!(source.windows(2).any(|w| (w[0][0] - w[1][0]).abs() > 1e-3), "seeded directions differ: {source:?}");
    // `s2s metrics` reads the same offsets; every start is a seed's, so none is measured for
    // the pull toward the nearest seed. A --seeds dataset without seeds is refused.
    let metrics = stdout_json(&run(&["metrics", offset.to_str().unwrap(), "--seeds", seeds_s, "--json"]));
    let grasp = &metrics["grasp"]["expert, success"];
    assert!((grasp["offset_mm_median"].as_f64().unwrap() - 8.0).abs() < 2.0, "{metrics}");
    assert!(grasp["toward_nearest_seed"].is_null(), "{grasp}");
    let refused = run(&["metrics", offset.to_str().unwrap(), "--seeds", offset.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("no episode of origin seed"), "{}", stderr(&refused));
}

#[test]
fn seeds_are_four_successful_corner_episodes_in_a_sound_dataset() {
    let seeds = shared_seeds();
    let check = run(&["data", "check", seeds.to_str().unwrap(), "--json"]);
    let report = stdout_json(&check);
    assert_eq!(report["problems"].as_array().unwrap().len(), 0, "{report}");
    assert_eq!(report["episodes"], 4);

    let info = stdout_json(&run(&["data", "info", seeds.to_str().unwrap(), "--json"]));
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["episodes"], 4);
    assert_eq!(info["successes"], 4);
    assert_eq!(info["fps"], 15);
    assert_eq!(info["cameras"], serde_json::json!(["front", "wrist"]));
    assert_eq!(info["origins"]["seed"], 4);
    assert!(info["frames"].as_u64().unwrap() > 400);
    // The world state is a feature of every frame, with its names in info.json.
    let environment = info["features"].as_array().unwrap().iter().find(|f| f["name"] == "s2s.environment_state").cloned();
    assert_eq!(environment, Some(serde_json::json!({"name": "s2s.environment_state", "dtype": "float32", "shape": [17]})), "{info}");
    let info_json: serde_json::Value = serde_json::from_slice(&std::fs::read(seeds.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info_json["features"]["s2s.environment_state"]["names"][0], "object_x_m");
}

#[test]
fn seeds_pass_an_independent_pyarrow_and_ffprobe_check() {
    let seeds = shared_seeds();
    let output = Command::new(test_python()).arg(python_script("check_dataset.py")).arg(seeds).output().unwrap();
    let report: serde_json::Value = serde_json::from_slice(&output.stdout)
        .unwrap_or_else(|_| panic!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr)));
    assert!(output.status.success(), "{report}");
    assert_eq!(report["episodes"], 4);
    assert_eq!(report["problems"], serde_json::json!([]));
    assert_eq!(report["video_frames"].as_object().unwrap().len(), 2);
    let columns = report["s2s_columns"].as_array().unwrap();
    for column in ["s2s/origin", "s2s/task", "s2s/rollout_index", "s2s/initial_qpos", "s2s/initial_qvel"] {
        assert!(columns.iter().any(|c| c == column), "{column} missing: {report}");
    }
}

/// Every recorded start restores exactly: the seeds' actions, replayed open loop, succeed again;
/// a dataset another writer made has no recorded starts and says so.
#[test]
fn replay_of_the_seeds_succeeds_and_foreign_data_is_not_replayable() {
    let seeds = shared_seeds();
    let exact = stdout_json(&run(&["replay", "--data", seeds.to_str().unwrap(), "--json"]));
    assert_eq!(
        (exact["episodes"].as_u64(), exact["replayable"].as_u64(), exact["successes"].as_u64(), exact["lost_successes"].as_u64()),
        (Some(4), Some(4), Some(4), Some(0)),
        "{exact}"
    );
    assert_eq!(exact["success_rate"], 1.0);
    let perturbed = stdout_json(&run(&["replay", "--data", seeds.to_str().unwrap(), "--perturb-mm", "30", "--json"]));
    assert_eq!(perturbed["replayable"], 4);
    assert_eq!(perturbed["perturb_mm"], 30.0);
    assert!(perturbed["successes"].as_u64().unwrap() <= 4);
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/lerobot-0.6.1-two-cameras");
    let foreign = stdout_json(&run(&["replay", "--data", fixture.to_str().unwrap(), "--json"]));
    assert_eq!(foreign["replayable"], 0);
    assert_eq!(foreign["not_replayable"], foreign["episodes"]);
    let bad = run(&["replay", "--data", seeds.to_str().unwrap(), "--perturb-mm", "nan"]);
    assert_eq!(bad.status.code(), Some(2), "{}", stderr(&bad));
}

#[test]
fn metrics_of_the_seeds_are_smooth_like_human_demonstrations() {
    let json = stdout_json(&run(&["metrics", shared_seeds().to_str().unwrap(), "--json"]));
    assert_eq!(json["episodes"].as_array().unwrap().len(), 4);
    let tv = json["total_variation"].as_f64().unwrap();
    let jerk = json["mean_abs_jerk"].as_f64().unwrap();
    let hf = json["hf_power_ratio"].as_f64().unwrap();
    // Same order as the paper's expert demonstrations (1.32 / 0.0063 / 0.22%).
    assert!((0.3..3.0).contains(&tv), "TV {tv}");
    assert!(jerk > 0.0 && jerk < 0.02, "jerk {jerk}");
    assert!(hf > 0.0 && hf < 0.02, "HF ratio {hf}");
    // The scripted seeds close on the object's axis and go where it is.
    let grasp = &json["grasp"]["seed, success"];
    assert_eq!((grasp["episodes"].as_u64(), grasp["grasped"].as_u64()), (Some(4), Some(4)), "{grasp}");
    assert!(grasp["offset_mm_median"].as_f64().unwrap() < 1.0, "{grasp}");
    for axis in 0..2 {
        assert!((grasp["tracking"][axis]["gain"].as_f64().unwrap() - 1.0).abs() < 0.02, "{grasp}");
    }
}

/// Starts `seeds --append` paused at `stage` of the append and SIGKILLs it there.
fn kill_append_at(dataset: &Path, stage: &str) {
    kill_seeds_at(&["seeds", "--task", "chip-to-basket", "--append", "--out", dataset.to_str().unwrap()], stage);
}

/// Starts the seeds command `args` paused at `stage` of its append and SIGKILLs it there.
fn kill_seeds_at(args: &[&str], stage: &str) {
    let mut child = s2s().args(args).env("S2S_DEBUG_PAUSE_APPEND", stage).stderr(Stdio::piped()).stdout(Stdio::null()).spawn().unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let paused = lines.any(|line| line.is_ok_and(|l| l.contains(&format!("paused in append at stage {stage}"))));
    assert!(paused, "the append never reached stage {stage}");
    // SIGKILL: no destructors, no cleanup, like a crash or an OOM kill.
    let status = Command::new("kill").args(["-9", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    child.wait().unwrap();
}

#[test]
fn sigkill_in_the_middle_of_an_append_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("ds");
    let output = run(&["seeds", "--task", "cylinder-to-box", "--out", dataset.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let before = stdout_json(&run(&["data", "info", dataset.to_str().unwrap(), "--json"]));
    for stage in ["files", "meta"] {
        kill_append_at(&dataset, stage);
        // Reading reports the interrupted append and changes nothing; recovery finishes it.
        let pending = run(&["data", "check", dataset.to_str().unwrap(), "--json"]);
        assert_eq!(pending.status.code(), Some(2));
        assert!(stderr(&pending).contains("s2s data recover"), "{}", stderr(&pending));
        let recovered = stdout_json(&run(&["data", "recover", dataset.to_str().unwrap(), "--json"]));
        assert_eq!(recovered["recovery"]["action"], "rolled-back", "after a kill at {stage}");
        let report = stdout_json(&run(&["data", "check", dataset.to_str().unwrap(), "--json"]));
        assert_eq!(report["problems"], serde_json::json!([]), "after a kill at {stage}");
        let after = stdout_json(&run(&["data", "info", dataset.to_str().unwrap(), "--json"]));
        assert_eq!(after["episodes"], before["episodes"], "after a kill at {stage}");
        assert_eq!(after["frames"], before["frames"]);
        assert_eq!(after["tasks"], before["tasks"]);
    }
    // The dataset still takes appends afterwards.
    let output = run(&["seeds", "--task", "chip-to-basket", "--append", "--out", dataset.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report = stdout_json(&run(&["data", "check", dataset.to_str().unwrap(), "--json"]));
    assert_eq!(report["episodes"], 8);
    assert_eq!(report["problems"], serde_json::json!([]));
}

#[test]
fn a_first_write_killed_midway_leaves_nothing_that_blocks_the_rerun() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("ds");
    let out = dataset.to_str().unwrap();
    for stage in ["files", "meta"] {
        kill_seeds_at(&["seeds", "--task", "cylinder-to-box", "--image-size", "16", "--out", out], stage);
        assert!(!dataset.exists(), "a killed first write left {out} (at {stage})");
    }
    // The same command again finishes, clearing what the killed one left beside it.
    let output = run(&["seeds", "--task", "cylinder-to-box", "--image-size", "16", "--out", out]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report = stdout_json(&run(&["data", "check", out, "--json"]));
    assert_eq!((report["episodes"].as_u64(), report["problems"].clone()), (Some(4), serde_json::json!([])));
    let names: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["ds"], "only the dataset is left");
}

#[test]
fn merge_of_two_seed_sets_has_both_tasks() {
    let dir = tempfile::tempdir().unwrap();
    let chips = dir.path().join("chips");
    let merged = dir.path().join("merged");
    let output = run(&["seeds", "--task", "chip-to-basket", "--out", chips.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let output = run(&["data", "merge", shared_seeds().to_str().unwrap(), chips.to_str().unwrap(), "--out", merged.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let info = stdout_json(&run(&["data", "info", merged.to_str().unwrap(), "--json"]));
    assert_eq!(info["episodes"], 8);
    assert_eq!(info["tasks"].as_array().unwrap().len(), 2);
    let report = stdout_json(&run(&["data", "check", merged.to_str().unwrap(), "--json"]));
    assert_eq!(report["problems"], serde_json::json!([]));
}

#[test]
fn sim_record_writes_a_side_by_side_video() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("episode.mp4");
    let output = run(&["sim", "record", "--task", "can-stacking", "--seed", "3", "--size", "64", "--out", video.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert!(String::from_utf8_lossy(&output.stdout).contains("success: true"));
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames", "-show_entries", "stream=width,height,nb_read_frames", "-of", "csv=p=0"])
        .arg(&video)
        .output()
        .unwrap();
    let fields: Vec<String> = String::from_utf8_lossy(&probe.stdout).trim().split(',').map(String::from).collect();
    assert_eq!(&fields[..2], ["128", "64"]);
    assert!(fields[2].parse::<u32>().unwrap() > 100);
}

#[test]
fn bad_input_gets_a_clear_error_and_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let unknown = run(&["expert", "--task", "fold-laundry"]);
    assert_eq!(unknown.status.code(), Some(2));
    // The variable a pool sets for its worker processes, set by hand: not a pool's socket.
    let worker = s2s().args(["tasks"]).env("S2S_ENV_WORKER", "1").stdin(Stdio::null()).output().unwrap();
    assert_eq!(worker.status.code(), Some(2));
    assert!(stderr(&worker).contains("not a pool's socket") && stderr(&worker).lines().count() == 1, "{}", stderr(&worker));
    assert!(stderr(&unknown).contains("unknown task 'fold-laundry'"), "{}", stderr(&unknown));
    assert!(!stderr(&unknown).contains("panicked"));

    // A task spec with an unknown key.
    let task_dir = dir.path().join("task");
    std::fs::create_dir_all(&task_dir).unwrap();
    std::fs::write(task_dir.join("task.toml"), "name = \"x\"\ncolour = \"red\"\n").unwrap();
    let malformed = run(&["expert", "--task", task_dir.to_str().unwrap()]);
    assert_eq!(malformed.status.code(), Some(2));
    assert!(stderr(&malformed).contains("malformed task spec"), "{}", stderr(&malformed));

    // A task whose scene is broken MJCF.
    let builtin = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/tasks/cylinder-to-box/task.toml");
    std::fs::write(task_dir.join("task.toml"), std::fs::read_to_string(builtin).unwrap()).unwrap();
    std::fs::write(task_dir.join("scene.xml"), "<mujoco><worldbody><body></mujoco>").unwrap();
    let bad_scene = run(&["expert", "--task", task_dir.to_str().unwrap()]);
    assert_eq!(bad_scene.status.code(), Some(2));
    assert!(stderr(&bad_scene).contains("cannot load MuJoCo scene"), "{}", stderr(&bad_scene));

    // Not a dataset.
    let not_dataset = run(&["data", "info", dir.path().to_str().unwrap()]);
    assert_eq!(not_dataset.status.code(), Some(2));
    assert!(stderr(&not_dataset).contains("not a LeRobot dataset"));

    // An unwritable output path.
    let unwritable = run(&["seeds", "--task", "cylinder-to-box", "--out", "/proc/s2s-seeds"]);
    assert_ne!(unwritable.status.code(), Some(0));
    assert!(stderr(&unwritable).contains("/proc/s2s-seeds"), "{}", stderr(&unwritable));

    // Seeds refuse to overwrite an existing dataset.
    let again = run(&["seeds", "--task", "cylinder-to-box", "--out", shared_seeds().to_str().unwrap()]);
    assert_ne!(again.status.code(), Some(0));
    assert!(stderr(&again).contains("already exists"), "{}", stderr(&again));
}

/// Opt-in (needs `scripts/setup.sh --lerobot`, about 90 s and 1 GB): lerobot's own
/// `LeRobotDataset` loads a multi-task, multi-file dataset we wrote and decodes every camera.
#[test]
fn mimicgen_generates_from_seeds_and_refuses_seeds_without_world_state() {
    let dir = tempfile::tempdir().unwrap();
    let seeds = dir.path().join("seeds");
    assert!(run(&["seeds", "--task", "cylinder-to-box", "--image-size", "32", "--out", seeds.to_str().unwrap()]).status.success());
    let out = dir.path().join("mg");
    let output = run(&[
        "mimicgen",
        "--seeds",
        seeds.to_str().unwrap(),
        "--task",
        "cylinder-to-box",
        "--episodes",
        "2",
        "--envs",
        "2",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let report = stdout_json(&output);
    assert_eq!(report["generated"], 2);
    let rate = report["generation_rate"].as_f64().unwrap();
    assert!(rate > 0.0 && rate <= 1.0 && report["attempts"].as_u64().unwrap() >= 2);
    let info = stdout_json(&run(&["data", "info", out.to_str().unwrap(), "--json"]));
    assert_eq!(info["origins"], serde_json::json!({"baseline": 2}));
    // The same seeds written without the world state (as another writer would).
    let dataset = s2s_data::LeRobotDataset::open(&seeds).unwrap();
    let mut features = dataset.features().clone();
    features.environment_state_names.clear();
    let stripped = dir.path().join("no-world-state");
    let mut without = s2s_data::LeRobotDataset::create(&stripped, features).unwrap();
    let mut episodes = Vec::new();
    for meta in dataset.episodes() {
        let mut episode = dataset.read_episode(meta.episode_index, true).unwrap();
        episode.frames.iter_mut().for_each(|frame| frame.environment_state.clear());
        episodes.push(episode);
    }
    without.append(&episodes).unwrap();
    let refused = dir.path().join("refused");
    let output =
        run(&["mimicgen", "--seeds", stripped.to_str().unwrap(), "--task", "cylinder-to-box", "--episodes", "2", "--out", refused.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    assert!(stderr(&output).contains("seed episode 0: has no world state (s2s.environment_state"), "{}", stderr(&output));
    assert!(!refused.exists(), "nothing is written for a refused input");
}

#[test]
#[ignore = "needs the lerobot venv: scripts/setup.sh --lerobot, then cargo test -p s2s --test cli -- --ignored"]
fn lerobot_loads_our_datasets_and_decodes_every_camera() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("multi");
    for (task, append) in [("cylinder-to-box", false), ("can-stacking", true)] {
        let mut args = vec!["seeds", "--task", task, "--out", dataset.to_str().unwrap()];
        if append {
            args.push("--append");
        }
        let output = run(&args);
        assert!(output.status.success(), "{}", stderr(&output));
    }
    let python = test_python().parent().unwrap().parent().unwrap().parent().unwrap().join("lerobot-venv/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup.sh --lerobot", python.display());
    let output = Command::new(&python).arg(python_script("lerobot_load.py")).arg(&dataset).env("HF_HUB_OFFLINE", "1").output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["lerobot_total_episodes"], 8);
    assert_eq!(report["cameras"].as_array().unwrap().len(), 2);
    assert!(report["decoded_frames"].as_u64().unwrap() >= 8 * 2 * 3);
    assert_eq!(report["environment_state_shape"], serde_json::json!([17]));

    // A run's curated dataset: the seeds, then every admitted rollout appended and packed into
    // the same files, each join checked by lerobot's own frame lookup (by timestamp, 0.1 ms).
    let config = dir.path().join("tiny.toml");
    std::fs::write(
        &config,
        "iterations = 3\nrollouts-per-iteration = 6\ntrain-steps = 4\nbatch-size = 4\nenvs = 2\nimage-size = 32\neval-episodes = 1\nverifier = \"none\"\nheld-out-episodes = 0\n[target]\nenabled = false\n",
    )
    .unwrap();
    let out = dir.path().join("run");
    let output = run(&["run", "--quiet", "--config", config.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let output = Command::new(&python).arg(python_script("lerobot_load.py")).arg(out.join("dataset")).env("HF_HUB_OFFLINE", "1").output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["lerobot_total_episodes"], 16, "4 seeds and 2 x 6 rollouts, all admitted");
}

#[test]
#[ignore = "needs the lerobot venv: scripts/setup.sh --lerobot, then cargo test -p s2s --test cli -- --ignored"]
fn lerobot_trains_act_on_our_seeds_and_evaluates_it_in_our_task() {
    let dir = tempfile::tempdir().unwrap();
    let seeds = dir.path().join("seeds");
    let output = run(&["seeds", "--task", "cylinder-to-box", "--out", seeds.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let bin = test_python().parent().unwrap().parent().unwrap().parent().unwrap().join("lerobot-venv/bin");
    assert!(bin.join("lerobot-train").exists(), "{} has no lerobot-train: run scripts/setup.sh --lerobot", bin.display());
    // ACT from scratch (no weights can be fetched), a few hundred steps on the 4 seeds.
    let trained = dir.path().join("act");
    let output = Command::new(bin.join("lerobot-train"))
        .args(["--policy.type=act", "--dataset.repo_id=local/seeds", "--policy.pretrained_backbone_weights=null", "--policy.device=cpu"])
        .args(["--policy.push_to_hub=false", "--steps=200", "--batch_size=8", "--save_freq=200", "--log_freq=50", "--num_workers=0"])
        .args(["--wandb.enable=false", "--policy.chunk_size=30", "--policy.n_action_steps=30"])
        .arg(format!("--dataset.root={}", seeds.display()))
        .arg(format!("--output_dir={}", trained.display()))
        .env("HF_HUB_OFFLINE", "1")
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    // Trained the ordinary way on our data, the policy sees the cameras and the robot's state:
    // the world state is in every frame, but not under a name lerobot hands its policies.
    let pretrained = trained.join("checkpoints/last/pretrained_model");
    let policy: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(pretrained.join("config.json")).unwrap()).unwrap();
    let inputs: Vec<&String> = policy["input_features"].as_object().unwrap().keys().collect();
    assert_eq!(inputs, ["observation.images.front", "observation.images.wrist", "observation.state"], "{policy}");
    // lerobot-eval in every built-in task through the plugin (`--env.type=seed2scale`), on grid
    // starts, without extra flags, each task at its own episode length.
    for task in ["cylinder-to-box", "chip-to-basket", "can-stacking"] {
        let evaluated = dir.path().join(format!("eval-{task}"));
        let output = Command::new(bin.join("lerobot-eval"))
            .arg(format!("--policy.path={}", pretrained.display()))
            .args(["--env.type=seed2scale", &format!("--env.task={task}"), "--eval.n_episodes=2"])
            .args(["--eval.batch_size=2", "--policy.device=cpu"])
            .arg(format!("--output_dir={}", evaluated.display()))
            .env("HF_HUB_OFFLINE", "1")
            .output()
            .unwrap();
        assert!(output.status.success(), "{task}: {}", stderr(&output));
        let info: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(evaluated.join("eval_info.json")).unwrap()).unwrap();
        let overall = &info["overall"];
        assert_eq!(overall["n_episodes"], 2, "{info}");
        let success = overall["pc_success"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&success), "{info}");
        eprintln!("lerobot-eval: ACT after 200 steps on 4 cylinder-to-box seeds succeeded on {success}% of 2 grid starts of {task}");
    }
}

/// `s2s data world-state`: a copy with the world state as `observation.environment_state` (a
/// privileged dataset) and back, each checking out, the rows and pictures unchanged; the source
/// is only read, and a dataset without a world state, or an output inside the input, is refused.
#[test]
fn the_world_state_moves_between_its_names_and_nothing_else_changes() {
    let dir = tempfile::tempdir().unwrap();
    let seeds = dir.path().join("seeds");
    assert!(run(&["seeds", "--task", "cylinder-to-box", "--image-size", "32", "--out", seeds.to_str().unwrap()]).status.success());
    let features = |dataset: &Path| -> Vec<String> {
        let info: serde_json::Value = serde_json::from_slice(&std::fs::read(dataset.join("meta/info.json")).unwrap()).unwrap();
        info["features"].as_object().unwrap().keys().filter(|k| k.contains("environment_state")).cloned().collect()
    };
    assert_eq!(features(&seeds), ["s2s.environment_state"]);
    let before = std::fs::read(seeds.join("meta/info.json")).unwrap();
    let privileged = dir.path().join("privileged");
    let output = run(&["data", "world-state", seeds.to_str().unwrap(), "--as", "observation", "--out", privileged.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(features(&privileged), ["observation.environment_state"]);
    let back = dir.path().join("back");
    let output = run(&["data", "world-state", privileged.to_str().unwrap(), "--out", back.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    assert_eq!(features(&back), ["s2s.environment_state"]);
    assert_eq!(std::fs::read(seeds.join("meta/info.json")).unwrap(), before, "the source changed");
    let summary = |dataset: &Path| {
        let path = dataset.to_str().unwrap();
        let check = stdout_json(&run(&["data", "check", path, "--json"]));
        assert_eq!(check["problems"], serde_json::json!([]), "{path}: {check}");
        // The grasp metrics read the world state: the same under either name.
        let mut metrics = stdout_json(&run(&["metrics", path, "--json"]));
        metrics.as_object_mut().unwrap().remove("dataset");
        (metrics, stdout_json(&run(&["data", "info", path, "--json"]))["frames"].clone())
    };
    let original = summary(&seeds);
    assert_eq!(summary(&privileged), original);
    assert_eq!(summary(&back), original);
    // The pictures were copied, not encoded again: the videos are as long.
    for camera in ["front", "wrist"] {
        let video = |dataset: &Path| std::fs::read(dataset.join(format!("videos/observation.images.{camera}/chunk-000/file-000.mp4"))).unwrap().len();
        assert_eq!(video(&back), video(&seeds), "{camera}");
    }
    let nested = seeds.join("inside");
    let refused = run(&["data", "world-state", seeds.to_str().unwrap(), "--out", nested.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/lerobot-0.6.1-two-cameras");
    let refused = run(&["data", "world-state", fixture.to_str().unwrap(), "--out", dir.path().join("none").to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("holds no world state"), "{}", stderr(&refused));
    assert!(!dir.path().join("none").exists());
}

/// Seeds lerobot's own writer made, recorded in our Gymnasium environment (4 episodes, the
/// expert's actions), start `s2s run --seeds`: D(0) is those 4 episodes.
#[test]
#[ignore = "needs the lerobot venv: scripts/setup.sh --lerobot, then cargo test -p s2s --test cli -- --ignored"]
fn a_run_starts_from_seeds_lerobot_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let python = test_python().parent().unwrap().parent().unwrap().parent().unwrap().join("lerobot-venv/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup.sh --lerobot", python.display());
    let seeds = dir.path().join("lerobot-seeds");
    let output =
        Command::new(&python).arg(python_script("lerobot_record_seeds.py")).arg(&seeds).arg("32").env("HF_HUB_OFFLINE", "1").output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, "iterations = 1\ntrain-steps = 2\nbatch-size = 2\nenvs = 2\nimage-size = 32\neval-episodes = 1\nheld-out-episodes = 0\n[target]\nenabled = false\n").unwrap();
    let out = dir.path().join("run");
    let output = run(&["run", "--quiet", "--config", config.to_str().unwrap(), "--seeds", seeds.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));
    let info = stdout_json(&run(&["data", "info", out.join("dataset").to_str().unwrap(), "--json"]));
    assert_eq!(info["origins"], serde_json::json!({"seed": 4}), "{info}");
    let check = stdout_json(&run(&["data", "check", out.join("dataset").to_str().unwrap(), "--json"]));
    assert_eq!(check["problems"], serde_json::json!([]), "{check}");
}
