//! Bad input never deletes, panics or hangs. Bounded fuzzing of the readers of task.toml, run
//! configs, checkpoint.json and VLM answers, and the example commands of each class of fault
//! found by probing the binary: each gives one clear line and the right exit code.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use proptest::prelude::*;
use s2s_engine::RunConfig;
use s2s_policy::checkpoint::TrainingSummary;
use s2s_policy::{Checkpoint, CheckpointMeta, Normalizer, SuperTinyConfig};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2s")).args(args).output().expect("s2s runs")
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).to_string()
}

/// Exit 2, one line starting "error:", naming `needle`, no panic.
#[track_caller]
fn assert_bad_input(output: &Output, needle: &str) {
    let text = stderr(output);
    assert_eq!(output.status.code(), Some(2), "{text}");
    assert!(!text.contains("panicked"), "{text}");
    let last = text.trim_end().lines().last().unwrap_or("");
    assert!(last.starts_with("error: ") && last.contains(needle), "expected one error line naming '{needle}': {text}");
    assert!(last.len() < 700, "error line too long: {last}");
}

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets")
}

/// A writable copy of the built-in assets (task files include the robot by relative path).
fn assets_copy() -> &'static Path {
    static COPY: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, path) = COPY.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("assets");
        copy_dir(&assets(), &root);
        (dir, root)
    });
    path
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

fn nasty_toml() -> impl Strategy<Value = toml::Value> {
    prop_oneof![
        Just(toml::Value::Integer(0)),
        Just(toml::Value::Integer(-1)),
        Just(toml::Value::Integer(4_000_000_000)),
        Just(toml::Value::Integer(i64::MAX)),
        Just(toml::Value::Float(f64::NAN)),
        Just(toml::Value::Float(f64::INFINITY)),
        Just(toml::Value::Float(-0.5)),
        Just(toml::Value::Float(1e9)),
        Just(toml::Value::Float(0.3)),
        Just(toml::Value::String(String::new())),
        Just(toml::Value::String("../../../../etc/passwd".into())),
        Just(toml::Value::Boolean(true)),
        Just(toml::Value::Array(vec![])),
        (0i64..2000).prop_map(toml::Value::Integer),
    ]
}

/// Sets the value at a path of tables chosen by `choices` to `new`.
fn mutate(value: &mut toml::Value, choices: &[usize], new: toml::Value) {
    let Some((&choice, rest)) = choices.split_first() else {
        *value = new;
        return;
    };
    match value {
        toml::Value::Table(table) if !table.is_empty() => {
            let key = table.keys().nth(choice % table.len()).cloned().unwrap();
            mutate(table.get_mut(&key).unwrap(), rest, new);
        }
        _ => *value = new,
    }
}

fn tiny_model() -> SuperTinyConfig {
    SuperTinyConfig {
        preset: "cpu".into(),
        image_size: 16,
        stem_kernel: 3,
        widths: vec![2, 2, 2, 2, 2],
        blocks: vec![1, 1, 1, 1],
        d_model: 8,
        heads: 2,
        decoder_layers: 1,
        d_ff: 8,
        chunk_len: 4,
        text_dim: 4,
        max_text_tokens: 4,
        ..SuperTinyConfig::cpu(2, 8, 8)
    }
}

/// A small real checkpoint, saved once.
fn checkpoint_template() -> &'static Path {
    static TEMPLATE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, path) = TEMPLATE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ckpt");
        let model = tiny_model();
        let norm = Normalizer { mean: vec![0.0; 8], std: vec![1.0; 8] };
        let meta = CheckpointMeta {
            family: s2s_policy::PolicyFamily::SuperTiny,
            flow: None,
            format: Checkpoint::format().into(),
            model: model.clone(),
            state_norm: norm.clone(),
            action_norm: norm,
            text_encoder: "hashed".into(),
            instructions: [("pick".to_string(), vec![vec![0.5; 4]; 2])].into_iter().collect(),
            camera_names: vec!["front".into(), "wrist".into()],
            source_image_size: 16,
            source_image_height: None,
            training: TrainingSummary::default(),
        };
        Checkpoint::new(meta, model.init(&s2s_policy::train::device())).save(&path).unwrap();
        (dir, path)
    });
    path
}

fn json_path_mutate(value: &mut serde_json::Value, choices: &[usize], new: serde_json::Value) {
    let Some((&choice, rest)) = choices.split_first() else {
        *value = new;
        return;
    };
    match value {
        serde_json::Value::Object(map) if !map.is_empty() => {
            let key = map.keys().nth(choice % map.len()).cloned().unwrap();
            json_path_mutate(map.get_mut(&key).unwrap(), rest, new);
        }
        serde_json::Value::Array(items) if !items.is_empty() => {
            let len = items.len();
            json_path_mutate(&mut items[choice % len], rest, new);
        }
        _ => *value = new,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, failure_persistence: None, ..ProptestConfig::default() })]

    /// A task.toml someone wrote: loading it and its MuJoCo model never panics, and an error
    /// names the task file (or its scene).
    #[test]
    fn a_mutated_task_toml_loads_or_names_the_file(task in 0usize..3, choices in proptest::collection::vec(0usize..32, 1..3), new in nasty_toml()) {
        let name = s2s_sim::BUILTIN_TASKS[task];
        let dir = tempfile::tempdir().unwrap();
        let task_dir = assets_copy().join("tasks").join(format!("fuzz-{}-{}", name, dir.path().file_name().unwrap().to_string_lossy()));
        std::fs::create_dir_all(&task_dir).unwrap();
        for file in std::fs::read_dir(assets_copy().join("tasks").join(name)).unwrap() {
            let file = file.unwrap();
            std::fs::copy(file.path(), task_dir.join(file.file_name())).unwrap();
        }
        let path = task_dir.join("task.toml");
        let mut spec: toml::Value = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        mutate(&mut spec, &choices, new);
        std::fs::write(&path, toml::to_string(&spec).unwrap_or_default()).unwrap();
        let result = s2s_sim::Task::load(path.to_str().unwrap()).and_then(s2s_sim::SimModel::load);
        if let Err(error) = result {
            let text = error.to_string();
            prop_assert!(text.contains("task.toml") || text.contains("scene"), "{}", text);
            prop_assert!(!text.contains('\n'), "{}", text);
        }
        std::fs::remove_dir_all(&task_dir).unwrap();
    }

    /// A run config: parsed and validated without panicking; an error names the file.
    #[test]
    fn a_mutated_run_config_is_valid_or_names_the_file(choices in proptest::collection::vec(0usize..32, 1..3), new in nasty_toml()) {
        let mut config: toml::Value = toml::from_str(&RunConfig::default().to_toml()).unwrap();
        mutate(&mut config, &choices, new);
        let text = toml::to_string(&config).unwrap_or_default();
        if let Err(error) = RunConfig::from_toml(&text, "fuzz-run.toml") {
            let message = error.to_string();
            prop_assert!(message.contains("fuzz-run.toml"), "{}", message);
            prop_assert!(!message.contains('\n'), "{}", message);
        }
    }

    /// A checkpoint someone else made: loading never panics (no model built from nonsense sizes),
    /// and an error names the checkpoint.
    #[test]
    fn a_mutated_checkpoint_json_loads_or_names_the_checkpoint(choices in proptest::collection::vec(0usize..40, 1..4), new in prop_oneof![
        Just(serde_json::json!(0)), Just(serde_json::json!(-1)), Just(serde_json::json!(3)), Just(serde_json::json!(4096)),
        Just(serde_json::json!(1e30)), Just(serde_json::json!(null)), Just(serde_json::json!("")), Just(serde_json::json!([])),
        Just(serde_json::json!([1.0])), (0u32..100).prop_map(|v| serde_json::json!(v)),
    ]) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ckpt");
        copy_dir(checkpoint_template(), &path);
        let meta_path = path.join("checkpoint.json");
        let mut meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
        json_path_mutate(&mut meta, &choices, new);
        std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
        if let Err(error) = s2s_policy::CollectorPolicy::load(&path) {
            let text = error.to_string();
            prop_assert!(text.contains(&path.display().to_string()), "{}", text);
            prop_assert!(text.len() < 600 && !text.contains('\n'), "{}", text);
        }
    }

    /// Whatever a VLM answers, parsing it never panics; a score, when found, is within 0-10.
    #[test]
    fn any_vlm_answer_parses_or_is_rejected(answer in prop_oneof![
        any::<String>(),
        "\\{\"score\": -?[0-9]{1,4}(\\.[0-9]{1,3})?, \"success\": (true|false|1|\"yes\")\\}",
        "(<think>[a-z ]{0,20}</think>)?```(json)?\n\\{\"score\": [0-9e.+-]{1,8}\\}\n```",
        "[Ss]core:? -?[0-9]{1,3}(/10| out of 10)?",
    ]) {
        if let Ok(parsed) = s2s_verify::parse::parse_answer(&answer) {
            prop_assert!((0.0..=10.0).contains(&parsed.score), "{}", parsed.score);
        }
    }
}

#[test]
fn a_checkpoint_with_zero_heads_or_heads_not_dividing_d_model_is_refused() {
    for (heads, needle) in [(0, "heads"), (3, "does not divide")] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ckpt");
        copy_dir(checkpoint_template(), &path);
        let meta_path = path.join("checkpoint.json");
        let mut meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
        meta["model"]["heads"] = serde_json::json!(heads);
        std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
        let output = run(&["eval", "--policy", path.to_str().unwrap(), "--task", "cylinder-to-box"]);
        assert_bad_input(&output, needle);
    }
}

#[test]
fn a_mismatched_checkpoint_is_bad_input_naming_both_sides() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ckpt");
    copy_dir(checkpoint_template(), &path);
    let meta_path = path.join("checkpoint.json");
    let mut meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    meta["camera_names"] = serde_json::json!(["top", "side"]);
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let output = run(&["eval", "--policy", path.to_str().unwrap(), "--task", "cylinder-to-box"]);
    assert_bad_input(&output, "trained on cameras [top, side]");
    assert!(!stderr(&output).contains("controller failed"));
}

/// checkpoint.json names its policy family; one written before families existed (no `family`)
/// is a SuperTiny collector; an unknown family is bad input naming the known ones.
#[test]
fn checkpoints_name_their_family_and_old_ones_load_as_super_tiny() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ckpt");
    copy_dir(checkpoint_template(), &path);
    let meta_path = path.join("checkpoint.json");
    let mut meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    assert_eq!(meta["family"], "super-tiny");
    let policy = s2s_policy::load_policy(&path).unwrap();
    assert_eq!((policy.family(), policy.chunk_len(), policy.image_size()), (s2s_policy::PolicyFamily::SuperTiny, tiny_model().chunk_len, (16, 16)));
    meta.as_object_mut().unwrap().remove("family");
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    assert_eq!(s2s_policy::load_policy(&path).unwrap().family(), s2s_policy::PolicyFamily::SuperTiny);
    meta["family"] = serde_json::json!("diffusion");
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let output = run(&["eval", "--policy", path.to_str().unwrap(), "--task", "cylinder-to-box"]);
    assert_bad_input(&output, "policy family \"diffusion\", which this build does not know (known: super-tiny, flow-matching)");
    // A family without the settings it needs, and a target where a collector is needed.
    meta["family"] = serde_json::json!("flow-matching");
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let output = run(&["eval", "--policy", path.to_str().unwrap(), "--task", "cylinder-to-box"]);
    assert_bad_input(&output, "flow settings missing");
    let out = dir.path().join("out");
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/lerobot-0.6.1-two-cameras");
    let output = run(&[
        "train",
        "collector",
        "--data",
        fixture.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--warm-start",
        path.to_str().unwrap(),
        "--quiet",
    ]);
    assert_bad_input(&output, "holds a flow-matching policy; a super-tiny checkpoint is needed here");
    assert!(!out.join("checkpoint.json").exists());
}

/// `s2s eval --json` with `flag N` (a set of starts): the JSON and its episodes' starts.
fn eval_on_starts(policy: &str, flag: &str, n: usize) -> (serde_json::Value, Vec<[f64; 2]>) {
    let count = n.to_string();
    let output = run(&["eval", "--policy", policy, "--task", "cylinder-to-box", flag, &count, "--envs", &count, "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!((json["set"].as_str(), json["episodes"].as_u64()), (Some(flag.trim_start_matches('-')), Some(n as u64)));
    let starts = json["per_episode"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| [e["start_xy_m"][0].as_f64().unwrap(), e["start_xy_m"][1].as_f64().unwrap()])
        .collect();
    assert_bad_input(&run(&["eval", "--policy", policy, "--task", "cylinder-to-box", flag, "0"]), &format!("{flag} must be 1-100000"));
    (json, starts)
}

/// `--held-out N`: the first N starts of the task's own stream, not the grid, with the set and
/// the Wilson interval in the JSON.
#[test]
fn eval_on_held_out_starts_reports_the_set_and_its_interval() {
    let policy = checkpoint_template().to_str().unwrap();
    let (json, starts) = eval_on_starts(policy, "--held-out", 3);
    assert_eq!(starts, s2s_sim::Task::load("cylinder-to-box").unwrap().held_out_starts(3));
    let (rate, low, high) = (json["success_rate"].as_f64().unwrap(), json["wilson_95"][0].as_f64().unwrap(), json["wilson_95"][1].as_f64().unwrap());
    assert!(low <= rate && rate <= high && high - low > 0.3, "{rate} in [{low}, {high}] for 3 episodes");
}

/// `--validation N`: the first N starts of the task's second stream, apart from the held-out
/// one; the two flags together are refused.
#[test]
fn eval_on_validation_starts_uses_its_own_stream_and_excludes_held_out() {
    let policy = checkpoint_template().to_str().unwrap();
    let (_, starts) = eval_on_starts(policy, "--validation", 2);
    let task = s2s_sim::Task::load("cylinder-to-box").unwrap();
    assert_eq!(starts, task.validation_starts(2));
    assert_ne!(starts, task.held_out_starts(2));
    let both = run(&["eval", "--policy", policy, "--task", "cylinder-to-box", "--validation", "2", "--held-out", "2"]);
    assert_eq!(both.status.code(), Some(2), "{}", stderr(&both));
    assert!(stderr(&both).contains("cannot be used with"), "{}", stderr(&both));
}

/// `--policy` given more than once: one ensemble whose chunk is the members' mean. The same
/// checkpoint twice acts exactly as it does alone; a member of another shape is refused, named.
#[test]
fn eval_with_several_policies_acts_as_their_mean_and_refuses_a_mismatched_member() {
    let policy = checkpoint_template().to_str().unwrap();
    let eval = |extra: &[&str]| {
        let output = run(&[&["eval", "--task", "cylinder-to-box", "--held-out", "2", "--envs", "2", "--json"], extra].concat());
        assert!(output.status.success(), "{}", stderr(&output));
        serde_json::from_slice::<serde_json::Value>(&output.stdout).unwrap()
    };
    let alone = eval(&["--policy", policy]);
    let twice = eval(&["--policy", policy, "--policy", policy]);
    assert_eq!((alone["ensemble"].as_u64(), twice["ensemble"].as_u64()), (Some(1), Some(2)));
    assert_eq!(twice["policy"].as_array().map(Vec::len), Some(2));
    assert_eq!(alone["per_episode"], twice["per_episode"]);
    let dir = tempfile::tempdir().unwrap();
    let other = dir.path().join("other");
    copy_dir(checkpoint_template(), &other);
    let meta_path = other.join("checkpoint.json");
    let mut meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    meta["source_image_size"] = serde_json::json!(24);
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let output = run(&["eval", "--task", "cylinder-to-box", "--policy", policy, "--policy", other.to_str().unwrap()]);
    assert_bad_input(&output, "24x24 images");
    assert!(stderr(&output).contains("cannot join an ensemble"), "{}", stderr(&output));
}

/// A sweep writes only into its own directory, and a config file that cannot be read is bad
/// input for `run` and `sweep` alike.
#[test]
fn a_sweep_refuses_a_directory_that_is_not_a_sweeps_and_a_missing_config() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
    let out = dir.path().to_str().unwrap();
    assert_bad_input(&run(&["sweep", "--seeds", "0", "--out", out]), "holds notes.txt, which is not a sweep's");
    assert!(!dir.path().join("seed-0").exists());
    let file = dir.path().join("notes.txt");
    assert_bad_input(&run(&["sweep", "--seeds", "0", "--out", file.to_str().unwrap()]), "a sweep needs a directory");
    let new = dir.path().join("new");
    let new = new.to_str().unwrap();
    for args in [vec!["run", "--out", new], vec!["sweep", "--seeds", "0", "--out", new]] {
        let output = run(&[args.as_slice(), &["--config", "/nonexistent/run.toml"]].concat());
        assert_bad_input(&output, "cannot read /nonexistent/run.toml");
    }
    assert!(!dir.path().join("new").exists());
}

/// A training whose --data is wrong creates no output directory.
#[test]
fn a_training_with_missing_data_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    for kind in ["collector", "target"] {
        let out = dir.path().join(format!("out-{kind}"));
        let output = run(&["train", kind, "--data", "/nonexistent/data", "--out", out.to_str().unwrap(), "--quiet"]);
        assert_bad_input(&output, "/nonexistent/data is not a LeRobot dataset");
        assert!(!out.exists(), "{kind}: {} was created", out.display());
    }
    let out = dir.path().join("out-noise");
    let output = run(&["train", "target", "--data", "/nonexistent/data", "--out", out.to_str().unwrap(), "--noise-scale=-1"]);
    assert_bad_input(&output, "--noise-scale must be within 0-10, got -1");
    assert!(!out.exists());
    let output = run(&["train", "target", "--data", "/nonexistent/data", "--out", out.to_str().unwrap(), "--epochs", "NaN"]);
    assert_bad_input(&output, "--epochs must be within 0-10000, got NaN");
    assert!(!out.exists());
    let output = run(&["replay", "--data", "/nonexistent/data", "--perturb-mm", "1e300"]);
    assert_bad_input(&output, "--perturb-mm must be within 0-100, got 1e300");
}

#[test]
fn nonsense_flags_are_refused_before_any_work() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/lerobot-0.6.1-two-cameras");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ckpt");
    let data = fixture.to_str().unwrap();
    let out_s = out.to_str().unwrap();
    assert_bad_input(&run(&["train", "collector", "--data", data, "--out", out_s, "--batch-size", "0"]), "batch size");
    assert_bad_input(&run(&["train", "collector", "--data", data, "--out", out_s, "--steps", "0"]), "steps");
    assert_bad_input(&run(&["train", "collector", "--data", data, "--out", out_s, "--lr=-1"]), "learning rate");
    let lr = stderr(&run(&["train", "collector", "--data", data, "--out", out_s, "--lr=-1"]));
    assert!(!lr.contains("training data"), "{lr}");
    assert!(!out.exists(), "a refused training leaves nothing behind");
    assert_bad_input(&run(&["expert", "--task", "cylinder-to-box", "--record", out_s, "--episodes", "0"]), "--episodes");
    assert_bad_input(&run(&["expert", "--task", "cylinder-to-box", "--record", out_s, "--grasp-offset-mm", "500"]), "--grasp-offset-mm");
    assert_bad_input(&run(&["seeds", "--task", "cylinder-to-box", "--out", out_s, "--image-size", "1"]), "image size 1x1");
    assert!(!out.exists(), "a refused seeds command leaves nothing behind");
    // The same command with a good size then works (nothing stale blocks it).
    let seeds = run(&["seeds", "--task", "cylinder-to-box", "--out", out_s, "--image-size", "16"]);
    assert!(seeds.status.success(), "{}", stderr(&seeds));
    // `--set`: a wrong name, a value of the wrong type, a key the data decides, or a model that
    // cannot be built is refused before any training, and nothing is written.
    let ckpt = dir.path().join("ckpt-set");
    let ckpt_s = ckpt.to_str().unwrap();
    for (set, needle) in [
        ("model.no-such-key=1", "--set model.no-such-key: no such setting"),
        ("model.blocks=3", "--set model.blocks: invalid type"),
        ("model.norm=layer", "unknown variant `layer`"),
        ("model.state-dim=3", "the data decides it"),
        ("train.seed=3", "--seed decides it"),
        ("keypoints=3", "must start with `model.` or `train.`"),
        ("model.keypoints", "is not SECTION.KEY=VALUE"),
        ("model.keypoints=100000", "keypoints = 100000 is not within 0-1024"),
        ("train.shift-pixels=-1", "--set train.shift-pixels"),
        ("model.blocks=[1 1]", "--set model.blocks: '[1 1]' is not a TOML value"),
    ] {
        assert_bad_input(&run(&["train", "collector", "--data", out_s, "--out", ckpt_s, "--set", set]), needle);
        assert!(!ckpt.exists(), "a refused --set {set} left {ckpt_s} behind");
    }
    let twice = run(&["train", "collector", "--data", out_s, "--out", ckpt_s, "--set", "model.dropout=0", "--set", "model.dropout=0.2"]);
    assert_bad_input(&twice, "--set model.dropout is given twice");
    // One wrong value among several: the error names that one.
    let named = run(&["train", "collector", "--data", out_s, "--out", ckpt_s, "--set", "model.keypoints=2", "--set", "model.dropout=yes"]);
    assert_bad_input(&named, "--set model.dropout: invalid type");
    assert!(!ckpt.exists());
    // Accepted ones (spaces around the value are fine) build that model and are recorded in
    // checkpoint.json, and `s2s eval` rebuilds the model from it.
    let sets = ["model.image-size=16", "model.keypoints=2", "model.norm = group", "model.coord-channels=false", "train.shift-pixels=1"];
    let mut args = vec!["train", "collector", "--data", out_s, "--out", ckpt_s, "--steps", "2", "--batch-size", "2", "--quiet"];
    for set in &sets {
        args.extend(["--set", set]);
    }
    let trained = run(&args);
    assert!(trained.status.success(), "{}", stderr(&trained));
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(ckpt.join("checkpoint.json")).unwrap()).unwrap();
    assert_eq!(meta["model"]["keypoints"], 2);
    assert_eq!(meta["model"]["norm"], "group");
    assert_eq!(meta["model"]["coord-channels"], false);
    assert_eq!(meta["model"]["image-size"], 16);
    assert_eq!(meta["training"]["settings"]["shift-pixels"], 1);
    let evaluated = run(&["eval", "--policy", ckpt_s, "--task", "cylinder-to-box", "--held-out", "1", "--json", "--quiet"]);
    assert!(evaluated.status.success(), "{}", stderr(&evaluated));
    let report: serde_json::Value = serde_json::from_slice(&evaluated.stdout).unwrap();
    assert_eq!(report["episodes"], 1);
    // A warm start from it without the same --set is another model: refused before anything is
    // created, naming what differs.
    let warm = dir.path().join("ckpt-warm");
    let refused =
        run(&["train", "collector", "--data", out_s, "--out", warm.to_str().unwrap(), "--warm-start", ckpt_s, "--set", "model.image-size=16"]);
    assert_bad_input(&refused, "coord-channels false in the checkpoint, true here");
    assert!(!warm.exists(), "a refused warm start created its --out");
    // The target model's `--set`: `model.` keys change its SuperTiny part, `flow.` keys its
    // flow-matching settings; the collector has no `flow.` section, and the noise scale has a
    // flag of its own.
    let target = dir.path().join("target-set");
    let target_s = target.to_str().unwrap();
    for (set, needle) in [
        ("flow.euler-steps=0", "euler-steps 0 (1-1000)"),
        ("flow.n-action-steps=51", "n-action-steps 51 (1-50, the horizon)"),
        ("flow.no-such-key=1", "--set flow.no-such-key: no such setting"),
        ("flow.noise-scale = 1", "--noise-scale decides it"),
        ("flow.noise-scales=1", "--set flow.noise-scales: no such setting"),
        ("model.cameras=1", "the data decides it"),
        ("zz.a=1", "must start with `model.`, `flow.` or `train.`"),
        ("flow.noise-draws=0", "noise-draws 0 (1-64)"),
        ("train.ema-decay=1.0", "ema-decay must be in [0, 1) (0: no average), got 1"),
    ] {
        assert_bad_input(&run(&["train", "target", "--data", out_s, "--out", target_s, "--set", set]), needle);
        assert!(!target.exists(), "a refused --set {set} left {target_s} behind");
    }
    // The last step's weights beside the average: only with an average, never inside --out.
    let last = dir.path().join("target-last");
    let last_s = last.to_str().unwrap();
    assert_bad_input(&run(&["train", "target", "--data", out_s, "--out", target_s, "--last-out", last_s]), "--last-out needs a weight average");
    let inside = target.join("last");
    let refused =
        run(&["train", "target", "--data", out_s, "--out", target_s, "--last-out", inside.to_str().unwrap(), "--set", "train.ema-decay=0.9"]);
    assert_bad_input(&refused, "would be inside (or contain) the input");
    assert!(!target.exists() && !last.exists(), "a refused --last-out left a directory behind");
    assert_bad_input(
        &run(&["train", "collector", "--data", out_s, "--out", ckpt_s, "--force", "--set", "flow.euler-steps=2"]),
        "`model.` or `train.`",
    );
    // `--epochs 0.01` on the 4 seeds (a few hundred frames): more than `--steps 2`.
    let mut args = vec![
        "train",
        "target",
        "--data",
        out_s,
        "--out",
        target_s,
        "--steps",
        "2",
        "--epochs",
        "0.01",
        "--batch-size",
        "2",
        "--quiet",
        "--last-out",
        last_s,
    ];
    for set in [
        "model.image-size=16",
        "model.norm=group",
        "model.coord-channels=true",
        "flow.euler-steps=3",
        "model.chunk-len=12",
        "flow.n-action-steps=4",
        "flow.noise-draws=2",
        "train.ema-decay=0.9",
    ] {
        args.extend(["--set", set]);
    }
    let trained = run(&args);
    assert!(trained.status.success(), "{}", stderr(&trained));
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(target.join("checkpoint.json")).unwrap()).unwrap();
    assert_eq!((&meta["family"], &meta["model"]["norm"], &meta["model"]["coord-channels"]), (&"flow-matching".into(), &"group".into(), &true.into()));
    assert_eq!((&meta["model"]["chunk-len"], &meta["flow"]["euler-steps"], &meta["flow"]["n-action-steps"]), (&12.into(), &3.into(), &4.into()));
    assert_eq!((&meta["flow"]["noise-draws"], &meta["training"]["settings"]["ema-decay"]), (&2.into(), &0.9.into()));
    let last_meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(last.join("checkpoint.json")).unwrap()).unwrap();
    assert_eq!(last_meta["training"]["settings"]["ema-decay"], 0.0, "the last step's weights are not averaged");
    assert_eq!(last_meta["training"]["steps"], meta["training"]["steps"], "one training, two readouts");
    let frames = meta["training"]["frames"].as_u64().unwrap();
    assert!(frames > 400, "{frames} frames");
    assert_eq!(meta["training"]["steps"].as_u64(), Some((0.01 * frames as f64 / 2.0).ceil() as u64), "{frames} frames");
    let evaluated = run(&["eval", "--policy", target_s, "--task", "cylinder-to-box", "--held-out", "1", "--json", "--quiet"]);
    assert!(evaluated.status.success(), "{}", stderr(&evaluated));
    let report: serde_json::Value = serde_json::from_slice(&evaluated.stdout).unwrap();
    assert_eq!((&report["n_action_steps"], &report["query_every"]), (&4.into(), &serde_json::Value::Null));
    // The target replans every n-action-steps: `--n-action-steps` replaces the checkpoint's
    // (within the chunk), and the collector's ensembling flags, which it would ignore, are refused.
    let replanned =
        run(&["eval", "--policy", target_s, "--task", "cylinder-to-box", "--held-out", "1", "--json", "--quiet", "--n-action-steps", "12"]);
    assert!(replanned.status.success(), "{}", stderr(&replanned));
    let report: serde_json::Value = serde_json::from_slice(&replanned.stdout).unwrap();
    assert_eq!(report["n_action_steps"], 12);
    for (flags, needle) in [
        (&["--n-action-steps", "0"][..], "--n-action-steps must be 1-12 (the checkpoint's chunk length), got 0"),
        (&["--n-action-steps", "13"], "got 13"),
        (&["--query-every", "2"], "--query-every applies to collector checkpoints"),
        (&["--lambda", "0.5"], "--lambda applies to collector checkpoints"),
        (&["--fade-in", "true"], "use --n-action-steps"),
    ] {
        let mut args = vec!["eval", "--policy", target_s, "--task", "cylinder-to-box", "--held-out", "1"];
        args.extend(flags);
        assert_bad_input(&run(&args), needle);
    }
    // The internal worker on what is not a run directory, or asked for no known training. The
    // seeds directory holds a dataset but no config.toml, and is left as it was.
    assert_bad_input(&run(&["worker", "train-target", out_s, "seeds-only"]), "not a run directory");
    let run_dir = dir.path().join("run");
    std::fs::create_dir(&run_dir).unwrap();
    std::fs::write(run_dir.join("config.toml"), "").unwrap();
    assert_bad_input(&run(&["worker", "train-target", run_dir.to_str().unwrap(), "everything"]), "'everything' is not one of");
    assert_eq!(std::fs::read_dir(&run_dir).unwrap().count(), 1, "a refused worker writes nothing");
    for (flag, needle) in [("--gamma=11", "gamma"), ("--frames=0", "frames"), ("--verifier=vibes", "unknown verifier")] {
        let mut args = vec!["verify", "--data", out_s];
        if flag.starts_with("--frames") {
            args.push("--verifier=vlm");
        }
        args.push(flag);
        let output = run(&args);
        assert_bad_input(&output, needle);
        assert!(!stderr(&output).contains("training data"), "{}", stderr(&output));
    }
}

#[test]
fn a_bad_first_run_does_not_poison_its_directory() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let run_s = run_dir.to_str().unwrap();
    assert_bad_input(&run(&["run", "--out", run_s, "--tasks", "fold-laundry", "--iterations", "1"]), "unknown task 'fold-laundry'");
    assert!(!run_dir.exists(), "an unknown task created {}", run_dir.display());
    let config = dir.path().join("run.toml");
    std::fs::write(&config, "t5 = \"/nonexistent/t5\"\niterations = 1\n").unwrap();
    let t5 = run(&["run", "--config", config.to_str().unwrap(), "--out", run_s]);
    assert_ne!(t5.status.code(), Some(0));
    assert!(!run_dir.exists(), "a bad t5 path created {}", run_dir.display());
    for (text, needle) in [
        ("image-size = 7", "image-size"),
        ("image-size = 4096", "image-size"),
        ("query-every = 31", "query-every"),
        ("lambda = -1.0", "lambda"),
        ("lambda = nan", "lambda"),
    ] {
        std::fs::write(&config, text).unwrap();
        assert_bad_input(&run(&["run", "--config", config.to_str().unwrap(), "--out", run_s]), needle);
        assert!(!run_dir.exists());
    }
    // A directory that is not a run is refused, not filled.
    std::fs::create_dir_all(&run_dir).unwrap();
    std::fs::write(run_dir.join("notes.txt"), b"mine").unwrap();
    assert_bad_input(&run(&["run", "--out", run_s, "--iterations", "1"]), "not a run directory");
    // A resume refuses flags that would change the run.
    assert_bad_input(&run(&["run", "--resume", run_s, "--gamma", "3"]), "--gamma");
}

#[test]
fn nonsense_task_specs_are_refused() {
    let builtin = std::fs::read_to_string(assets().join("tasks/cylinder-to-box/task.toml")).unwrap();
    let cases = [
        ("xy-radius-m = 0.07", "xy-radius-m = -0.07", "xy-radius-m"),
        ("xy-radius-m = 0.07", "xy-radius-m = nan", "xy-radius-m"),
        ("dz-min-m = 0.0", "dz-min-m = 0.5", "dz-min-m"),
        ("control-hz = 15", "control-hz = 1000", "control-hz"),
        ("max-steps = 190", "max-steps = 4000000000", "max-steps"),
        ("x-max-m = 0.62", "x-max-m = 3.0", "arm's base"),
        ("scene = \"scene.xml\"", "scene = \"../../../etc/scene.xml\"", "scene"),
    ];
    for (from, to, needle) in cases {
        let dir = assets_copy().join("tasks").join(format!("bad-{}", needle.replace(' ', "-")));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(assets_copy().join("tasks/cylinder-to-box/scene.xml"), dir.join("scene.xml")).unwrap();
        assert!(builtin.contains(from), "{from}");
        std::fs::write(dir.join("task.toml"), builtin.replace(from, to)).unwrap();
        let output = run(&["expert", "--task", dir.to_str().unwrap(), "--json"]);
        assert_bad_input(&output, needle);
    }
}

#[test]
fn outputs_never_overwrite_or_nest() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    for path in [&a, &b] {
        let output = run(&["seeds", "--task", "cylinder-to-box", "--out", path.to_str().unwrap(), "--image-size", "16"]);
        assert!(output.status.success(), "{}", stderr(&output));
    }
    let before = std::fs::read(a.join("meta/info.json")).unwrap();
    let nested = a.join("data/merged");
    assert_bad_input(&run(&["data", "merge", a.to_str().unwrap(), b.to_str().unwrap(), "--out", nested.to_str().unwrap()]), "inside");
    assert!(!nested.exists());
    // train collector into a dataset, or over an existing checkpoint without --force.
    assert_bad_input(&run(&["train", "collector", "--data", b.to_str().unwrap(), "--out", a.to_str().unwrap(), "--steps", "1"]), "exists");
    assert_bad_input(
        &run(&["train", "collector", "--data", b.to_str().unwrap(), "--out", a.join("ckpt").to_str().unwrap(), "--steps", "1"]),
        "inside the dataset",
    );
    let video = dir.path().join("v.mp4");
    std::fs::write(&video, b"keep me").unwrap();
    assert_bad_input(&run(&["sim", "record", "--task", "cylinder-to-box", "--out", video.to_str().unwrap(), "--size", "16"]), "--force");
    assert_eq!(std::fs::read(&video).unwrap(), b"keep me");
    assert_eq!(std::fs::read(a.join("meta/info.json")).unwrap(), before);
    // An unwritable video path names the permission problem, not a broken pipe.
    let output = run(&["sim", "record", "--task", "cylinder-to-box", "--out", "/proc/s2s.mp4", "--size", "16"]);
    assert_ne!(output.status.code(), Some(0));
    assert!(!stderr(&output).contains("Broken pipe"), "{}", stderr(&output));
}

#[test]
fn datasets_that_would_divide_by_zero_are_refused_by_check() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let output = run(&["seeds", "--task", "cylinder-to-box", "--out", root.to_str().unwrap(), "--image-size", "16"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let info_path = root.join("meta/info.json");
    let original: serde_json::Value = serde_json::from_slice(&std::fs::read(&info_path).unwrap()).unwrap();
    let mut chunks = original.clone();
    chunks["chunks_size"] = serde_json::json!(0);
    let mut shape = original.clone();
    shape["features"]["observation.images.front"]["shape"] = serde_json::json!([0, 0, 3]);
    let mut size = original.clone();
    for camera in ["front", "wrist"] {
        size["features"][format!("observation.images.{camera}")]["shape"] = serde_json::json!([32, 32, 3]);
    }
    for (info, needle) in [(chunks, "chunks_size"), (shape, "shape")] {
        std::fs::write(&info_path, serde_json::to_vec(&info).unwrap()).unwrap();
        assert_bad_input(&run(&["data", "check", root.to_str().unwrap()]), needle);
    }
    std::fs::write(&info_path, serde_json::to_vec(&size).unwrap()).unwrap();
    let output = run(&["data", "check", root.to_str().unwrap()]);
    assert_ne!(output.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&output.stdout).contains("16x16 video, info.json declares 32x32"), "{}", String::from_utf8_lossy(&output.stdout));
}

#[test]
fn a_corrupt_report_is_named() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("report.json"), b"{\"iterations\": [").unwrap();
    assert_bad_input(&run(&["compare", dir.path().to_str().unwrap()]), "report.json");
    // A rate no run can have (it printed "500.0%" and "inf%").
    std::fs::write(dir.path().join("report.json"), br#"{"iterations": [{"iteration": 0, "task": "t", "success_rate": 5.0}]}"#).unwrap();
    assert_bad_input(&run(&["compare", dir.path().to_str().unwrap()]), "success_rate 5.0, not a rate 0-1");
}

/// `--vlm-config` takes the `[vlm]` keys with or without the header (as a run config has it),
/// and names a wrong key either way.
#[test]
fn a_vlm_config_file_is_read_with_or_without_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("no-data-needed-before-the-config");
    for (name, text) in [("bare.toml", "frames = 4\nno-such-key = 1\n"), ("headed.toml", "[vlm]\nframes = 4\nno-such-key = 1\n")] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let output = run(&["verify", "--data", data.to_str().unwrap(), "--verifier", "vlm", "--vlm-config", path.to_str().unwrap()]);
        assert_bad_input(&output, "no-such-key");
    }
}

#[test]
fn non_square_images_from_another_writer_train() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/lerobot-0.6.1-one-camera-60x80");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ckpt");
    let output = run(&[
        "train",
        "collector",
        "--data",
        fixture.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--steps",
        "2",
        "--batch-size",
        "2",
        "--quiet",
    ]);
    let text = stderr(&output);
    assert!(!text.contains("panicked"), "{text}");
    assert!(output.status.success(), "{text}");
    {
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("checkpoint.json")).unwrap()).unwrap();
        assert_eq!((meta["source_image_size"].as_u64(), meta["source_image_height"].as_u64()), (Some(80), Some(60)));
    }
}

#[test]
fn eval_refuses_a_nan_lambda_and_a_query_every_past_the_chunk() {
    let policy = checkpoint_template().to_str().unwrap();
    assert_bad_input(&run(&["eval", "--policy", policy, "--task", "cylinder-to-box", "--lambda=NaN"]), "lambda");
    assert_bad_input(&run(&["eval", "--policy", policy, "--task", "cylinder-to-box", "--query-every", "5"]), "query-every");
    // The noise scale belongs to the target model: refused for a collector, before any episode.
    assert_bad_input(
        &run(&["eval", "--policy", policy, "--task", "cylinder-to-box", "--noise-scale", "0.5"]),
        "--noise-scale applies to target (flow-matching) checkpoints",
    );
    assert_bad_input(
        &run(&["eval", "--policy", policy, "--task", "cylinder-to-box", "--n-action-steps", "5"]),
        "--n-action-steps applies to target (flow-matching) checkpoints",
    );
}

/// Runs `s2s args`, killed if it takes longer than `secs` (a hang is the test failing, not CI
/// stalling).
fn run_within(args: &[&str], secs: u64) -> Output {
    let child = Command::new(env!("CARGO_BIN_EXE_s2s"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("s2s runs");
    let id = child.id();
    let watchdog = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_secs(secs));
        let _ = Command::new("kill").args(["-9", &id.to_string()]).status();
    });
    let output = child.wait_with_output().unwrap();
    assert!(output.status.code().is_some(), "s2s {args:?} did not finish within {secs} s");
    drop(watchdog);
    output
}

/// Every file below `root` with its size (for "nothing changed" checks).
fn sizes(root: &Path) -> Vec<(PathBuf, u64)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let entry = entry.unwrap();
            if entry.file_type().unwrap().is_dir() {
                stack.push(entry.path());
            } else {
                out.push((entry.path(), entry.metadata().unwrap().len()));
            }
        }
    }
    out.sort();
    out
}

fn seed_dataset(dir: &Path) -> PathBuf {
    let root = dir.join("ds");
    let output = run(&["seeds", "--task", "cylinder-to-box", "--out", root.to_str().unwrap(), "--image-size", "16"]);
    assert!(output.status.success(), "{}", stderr(&output));
    root
}

#[test]
fn no_writer_puts_anything_inside_a_dataset_or_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let ds = seed_dataset(dir.path());
    let ckpt = dir.path().join("ckpt");
    copy_dir(checkpoint_template(), &ckpt);
    let (before_ds, before_ckpt) = (sizes(&ds), sizes(&ckpt));
    let inside = ds.join("meta/run");
    assert_bad_input(&run(&["run", "--out", inside.to_str().unwrap(), "--iterations", "1"]), "inside the dataset");
    assert_bad_input(&run(&["run", "--out", ds.to_str().unwrap(), "--iterations", "1"]), "inside the dataset");
    let ds_s = ds.to_str().unwrap();
    for cache in [ds.join("meta/cache"), ckpt.join("cache")] {
        let output = run(&["verify", "--data", ds_s, "--verifier", "vlm", "--cache", cache.to_str().unwrap()]);
        assert_bad_input(&output, "inside the");
        let output = run(&["verify", "calibrate", "--data", ds_s, "--verifier", "oracle", "--cache", cache.to_str().unwrap()]);
        assert_bad_input(&output, "inside the");
    }
    assert_eq!((sizes(&ds), sizes(&ckpt)), (before_ds, before_ckpt), "a refused command wrote into the dataset or the checkpoint");
}

#[test]
fn endless_and_blocking_files_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let run_dir = dir.path().join("run");
    for path in ["/dev/zero", fifo.to_str().unwrap()] {
        assert_bad_input(&run_within(&["run", "--config", path, "--out", run_dir.to_str().unwrap()], 60), "not a regular file");
        assert_bad_input(&run_within(&["verify", "--data", "/nonexistent", "--verifier", "vlm", "--vlm-config", path], 60), "not a regular file");
        assert_bad_input(&run_within(&["verify", "--data", "/nonexistent", "--verifier", "vlm", "--prompt", path], 60), "not a regular file");
        assert_bad_input(&run_within(&["run", "--tasks", path, "--out", run_dir.to_str().unwrap()], 60), path);
    }
    assert!(!run_dir.exists());
    // A checkpoint whose weights are a pipe, or /dev/zero.
    for weights in [Some(&fifo), None] {
        let ckpt = dir.path().join("ckpt");
        let _ = std::fs::remove_dir_all(&ckpt);
        copy_dir(checkpoint_template(), &ckpt);
        std::fs::remove_file(ckpt.join("model.bpk")).unwrap();
        match weights {
            Some(fifo) => assert!(Command::new("mkfifo").arg(ckpt.join("model.bpk")).status().unwrap().success(), "{}", fifo.display()),
            None => std::os::unix::fs::symlink("/dev/zero", ckpt.join("model.bpk")).unwrap(),
        }
        let output = run_within(&["eval", "--policy", ckpt.to_str().unwrap(), "--task", "cylinder-to-box", "--held-out", "1"], 120);
        assert_bad_input(&output, "model.bpk");
    }
}

#[test]
fn damaged_weights_are_refused_by_their_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("ckpt");
    for damage in ["flip", "double"] {
        let _ = std::fs::remove_dir_all(&ckpt);
        copy_dir(checkpoint_template(), &ckpt);
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(ckpt.join("checkpoint.json")).unwrap()).unwrap();
        assert_eq!(meta["weights-sha256"].as_str().map(str::len), Some(64), "checkpoint.json records the weights' checksum");
        let weights = ckpt.join("model.bpk");
        let mut bytes = std::fs::read(&weights).unwrap();
        if damage == "flip" {
            let middle = bytes.len() / 2;
            bytes[middle] ^= 0x01;
        } else {
            bytes.extend_from_slice(&bytes.clone());
        }
        std::fs::write(&weights, &bytes).unwrap();
        let output = run(&["eval", "--policy", ckpt.to_str().unwrap(), "--task", "cylinder-to-box", "--held-out", "1"]);
        assert_bad_input(&output, "checksum");
    }
    // A checkpoint from before the checksum was recorded still loads.
    let _ = std::fs::remove_dir_all(&ckpt);
    copy_dir(checkpoint_template(), &ckpt);
    let path = ckpt.join("checkpoint.json");
    let mut meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    meta.as_object_mut().unwrap().remove("weights-sha256");
    std::fs::write(&path, serde_json::to_vec(&meta).unwrap()).unwrap();
    assert!(s2s_policy::load_policy(&ckpt).is_ok());
}

#[test]
fn exit_codes_say_whose_fault_it_is() {
    let dir = tempfile::tempdir().unwrap();
    // --out that is a file: the user's mistake, exit 2, and the file is kept.
    let file = dir.path().join("file");
    std::fs::write(&file, b"keep").unwrap();
    assert_bad_input(&run(&["run", "--out", file.to_str().unwrap(), "--iterations", "1"]), "not a directory");
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
    // A VLM endpoint that is no URL, a camera that is a path: refused before any round.
    let out = dir.path().join("r");
    let out_s = out.to_str().unwrap();
    assert_bad_input(&run(&["run", "--out", out_s, "--verifier", "vlm", "--vlm-endpoint", "http://[::1"]), "endpoint");
    let config = dir.path().join("camera.toml");
    std::fs::write(&config, "verifier = \"vlm\"\n[vlm]\ncamera = \"../../etc\"\n").unwrap();
    assert_bad_input(&run(&["run", "--out", out_s, "--config", config.to_str().unwrap()]), "camera");
    // A task twice, more evaluation episodes than the grid has starts.
    std::fs::write(&config, "tasks = [\"cylinder-to-box\", \"cylinder-to-box\"]\n").unwrap();
    assert_bad_input(&run(&["run", "--out", out_s, "--config", config.to_str().unwrap()]), "twice");
    std::fs::write(&config, "eval-episodes = 41\n").unwrap();
    assert_bad_input(&run(&["run", "--out", out_s, "--config", config.to_str().unwrap()]), "eval-episodes 41");
    assert!(!out.exists(), "a refused run created its directory");
    // A dataset whose data file is missing, or whose video is damaged: its fault, exit 2.
    let ds = seed_dataset(dir.path());
    let ckpt = dir.path().join("trained");
    let video = ds.join("videos/observation.images.front/chunk-000/file-000.mp4");
    let mut bytes = std::fs::read(&video).unwrap();
    let mdat = bytes.windows(4).position(|w| w == b"mdat").unwrap() + 4;
    bytes[mdat..mdat + 4].copy_from_slice(&[0x7f, 0xff, 0xff, 0xff]);
    std::fs::write(&video, &bytes).unwrap();
    let train = |ds: &Path| run(&["train", "collector", "--data", ds.to_str().unwrap(), "--out", ckpt.to_str().unwrap(), "--steps", "1", "--quiet"]);
    assert_bad_input(&train(&ds), "file-000.mp4");
    // data check: problems it finds are the dataset's fault too.
    assert_bad_input(&run(&["data", "check", ds.to_str().unwrap()]), "failed the check");
    std::fs::remove_file(ds.join("data/chunk-000/file-000.parquet")).unwrap();
    assert_bad_input(&train(&ds), "missing");
    assert!(!ckpt.exists());
}

#[test]
fn a_task_named_like_a_path_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim_ds");
    std::fs::create_dir_all(victim.join("meta")).unwrap();
    std::fs::write(victim.join("meta/info.json"), b"{}").unwrap();
    for name in [victim.to_str().unwrap(), "../..", ".."] {
        let task = assets_copy().join("tasks/cylinder-to-box/task.toml");
        let hostile = assets_copy().join("tasks/hostile");
        std::fs::create_dir_all(&hostile).unwrap();
        let spec = std::fs::read_to_string(&task).unwrap().replace("name = \"cylinder-to-box\"", &format!("name = {name:?}"));
        std::fs::write(hostile.join("task.toml"), spec.replace("scene = \"scene.xml\"", "scene = \"../cylinder-to-box/scene.xml\"")).unwrap();
        let out = dir.path().join("run");
        let output = run(&["run", "--tasks", hostile.to_str().unwrap(), "--out", out.to_str().unwrap(), "--iterations", "1"]);
        assert_bad_input(&output, "name");
        assert!(!out.exists());
    }
    assert_eq!(std::fs::read(victim.join("meta/info.json")).unwrap(), b"{}");
}

/// A full disk is the machine's failure (exit 1), not the input's, and the first write leaves
/// nothing behind. Needs a small tmpfs, so it runs where the test may mount one (root, as on
/// CI) and says so where it may not.
#[test]
fn a_full_disk_exits_1_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mount = dir.path().join("small");
    std::fs::create_dir_all(&mount).unwrap();
    let mounted = Command::new("mount").args(["-t", "tmpfs", "-o", "size=96k", "tmpfs"]).arg(&mount).output();
    if !mounted.is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: cannot mount a tmpfs here (not root)");
        return;
    }
    let out = mount.join("ds");
    let output = run(&["seeds", "--task", "cylinder-to-box", "--image-size", "32", "--out", out.to_str().unwrap()]);
    let listing: Vec<_> = std::fs::read_dir(&mount).unwrap().map(|e| e.unwrap().file_name()).collect();
    let _ = Command::new("umount").arg(&mount).status();
    let text = stderr(&output);
    assert_eq!(output.status.code(), Some(1), "{text}");
    assert!(text.contains("No space left"), "{text}");
    assert!(listing.is_empty(), "a failed first write left {listing:?}");
}
