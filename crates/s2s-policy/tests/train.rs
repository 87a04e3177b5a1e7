//! Training, checkpoints and inference on a small synthetic set: determinism under a seed,
//! a save/load round trip, and clear errors on mismatches.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use s2s_data::{DatasetFeatures, Image};
use s2s_policy::flow::{FlowConfig, FlowSettings};
use s2s_policy::{
    Checkpoint, CollectorPolicy, FlowCheckpoint, NormKind, Policy, PolicyFamily, PolicyInput, SuperTinyConfig, TargetPolicy, TextEncoder,
    TrainConfig, TrainingEpisode, TrainingSet, load_policy, train, train_target, train_target_keeping_last,
};

const SIZE: u32 = 32;

/// burn's CPU backend seeds one process-wide generator (weights are drawn lazily, dropout
/// draws too), so trainings in one process are deterministic only one at a time: the engine
/// trains sequentially, and these tests take turns.
static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn small_config() -> SuperTinyConfig {
    SuperTinyConfig { image_size: SIZE as usize, d_model: 32, d_ff: 64, heads: 2, chunk_len: 6, text_dim: 16, ..SuperTinyConfig::cpu(2, 3, 3) }
}

fn set() -> TrainingSet {
    let features = DatasetFeatures {
        fps: 15,
        robot_type: "t".into(),
        cameras: vec!["front".into(), "wrist".into()],
        image_height: SIZE,
        image_width: SIZE,
        state_names: vec!["a".into(), "b".into(), "c".into()],
        action_names: vec!["a".into(), "b".into(), "c".into()],
        environment_state_names: Vec::new(),
        world_state: Default::default(),
    };
    let episodes = (0..3)
        .map(|e| TrainingEpisode {
            instruction: if e == 2 { "stack".into() } else { "place".into() },
            images: (0..12).map(|t| (0..2).map(|c| vec![((t * 20 + c * 60 + e * 7) % 256) as u8; (SIZE * SIZE * 3) as usize]).collect()).collect(),
            states: (0..12).map(|t| vec![t as f32 * 0.1, e as f32, 1.0]).collect(),
            actions: (0..12).map(|t| vec![t as f32 * 0.1 + 0.05, e as f32 * 0.5, -1.0]).collect(),
        })
        .collect();
    TrainingSet::from_episodes(features, episodes).unwrap()
}

fn train_once(seed: u64) -> Checkpoint {
    train_in_parts(seed, 1, &small_config())
}

fn train_in_parts(seed: u64, parts: usize, model: &SuperTinyConfig) -> Checkpoint {
    let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let config = TrainConfig { steps: 4, batch_size: 4, warmup_steps: 1, seed, parts, ..TrainConfig::default() };
    train(&set(), model, &TextEncoder::Hashed { dim: 16 }, &config, None, |_| {}).unwrap()
}

#[test]
fn data_parallel_training_in_two_parts_is_deterministic_and_learns() {
    // Batch norm: the trunk whose parts see different statistics than the whole batch.
    let model = SuperTinyConfig { norm: NormKind::Batch, ..small_config() };
    let a = train_in_parts(3, 2, &model);
    let b = train_in_parts(3, 2, &model);
    let whole = train_in_parts(3, 1, &model);
    let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (pa, pb, pw) = (
        predict(&CollectorPolicy::from_checkpoint(a)),
        predict(&CollectorPolicy::from_checkpoint(b)),
        predict(&CollectorPolicy::from_checkpoint(whole)),
    );
    assert_eq!(pa, pb, "two parts: same seed, same weights");
    // The same data and steps: close to the one-part model (batch norm sees each part's
    // statistics, so not equal), and not the untrained one.
    let gap = pa.iter().flatten().zip(pw.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(gap < 0.5, "two parts and one part differ by {gap}");
    assert!(pa != pw);
}

fn predict(policy: &dyn Policy) -> Vec<Vec<f32>> {
    let image = Image::new(SIZE, SIZE, vec![90; (SIZE * SIZE * 3) as usize]);
    let images = vec![image.clone(), image];
    let state = vec![0.3, 1.0, 1.0];
    let inputs = vec![
        PolicyInput { images: &images, state: &state, instruction: "place" },
        PolicyInput { images: &images, state: &state, instruction: "stack" },
    ];
    policy.predict(&inputs).unwrap()
}

#[test]
fn training_is_deterministic_under_a_seed_and_checkpoints_round_trip() {
    let a = CollectorPolicy::from_checkpoint(train_once(7));
    let b = CollectorPolicy::from_checkpoint(train_once(7));
    let c = CollectorPolicy::from_checkpoint(train_once(8));
    // Loading builds a model (drawing from burn's one generator): not while another test trains.
    let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (pa, pb, pc) = (predict(&a), predict(&b), predict(&c));
    assert_eq!(pa, pb, "same seed, same weights");
    assert_ne!(pa, pc, "another seed, other weights");
    assert_eq!(pa.len(), 2);
    assert_eq!(pa[0].len(), 6 * 3);
    // Instructions condition the output.
    assert_ne!(pa[0], pa[1]);

    let dir = tempfile::tempdir().unwrap();
    a.checkpoint().save(dir.path()).unwrap();
    let loaded = CollectorPolicy::load(dir.path()).unwrap();
    assert_eq!(predict(&loaded), pa);
    assert_eq!(loaded.checkpoint().meta.training.steps, 4);

    // A checkpoint of another preset, a corrupt one, an empty directory: named errors.
    let device = s2s_policy::train::device();
    let error = Checkpoint::load(dir.path(), &device, Some("paper")).err().unwrap().to_string();
    assert!(error.contains("'cpu' checkpoint, expected preset 'paper'"), "{error}");
    std::fs::write(dir.path().join("model.bpk"), b"not weights").unwrap();
    let error = Checkpoint::load(dir.path(), &device, None).err().unwrap().to_string();
    assert!(error.contains("model.bpk"), "{error}");
    let empty = tempfile::tempdir().unwrap();
    let error = Checkpoint::load(empty.path(), &device, None).err().unwrap().to_string();
    assert!(error.contains("not a policy checkpoint"), "{error}");
}

#[test]
fn mismatched_dimensions_are_refused() {
    let config = SuperTinyConfig { state_dim: 5, ..small_config() };
    let turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let error = train(&set(), &config, &TextEncoder::Hashed { dim: 16 }, &TrainConfig { steps: 1, ..TrainConfig::default() }, None, |_| {})
        .err()
        .unwrap()
        .to_string();
    assert!(error.contains("state/action dimensions 3/3, the model 5/3"), "{error}");
    drop(turn);
    let policy = CollectorPolicy::from_checkpoint(train_once(1));
    let image = Image::new(SIZE, SIZE, vec![0; (SIZE * SIZE * 3) as usize]);
    let images = vec![image];
    let state = vec![0.0; 3];
    let error = policy.predict(&[PolicyInput { images: &images, state: &state, instruction: "place" }]).err().unwrap().to_string();
    assert!(error.contains("1 images"), "{error}");
}

fn small_target() -> FlowConfig {
    FlowConfig { base: small_config(), flow: FlowSettings { context_layers: 1, n_action_steps: 3, euler_steps: 4, noise_scale: 1.0, noise_draws: 1 } }
}

fn train_target_once(seed: u64) -> FlowCheckpoint {
    train_target_with(seed, small_target())
}

fn train_target_with(seed: u64, model: FlowConfig) -> FlowCheckpoint {
    let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let config = TrainConfig { steps: 4, batch_size: 4, warmup_steps: 1, seed, ..TrainConfig::default() };
    train_target(&set(), &model, &TextEncoder::Hashed { dim: 16 }, &config, |_| {}).unwrap()
}

#[test]
fn a_weight_average_reads_out_the_same_training_and_keeps_its_last_weights() {
    let config = |ema_decay| TrainConfig { steps: 6, batch_size: 4, warmup_steps: 1, seed: 5, ema_decay, ..TrainConfig::default() };
    let encoder = TextEncoder::Hashed { dim: 16 };
    let (plain, (averaged, last)) = {
        let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let plain = train_target(&set(), &small_target(), &encoder, &config(0.0), |_| {}).unwrap();
        (plain, train_target_keeping_last(&set(), &small_target(), &encoder, &config(0.5), |_| {}).unwrap())
    };
    let last = last.expect("an average keeps the last step's weights too");
    // The average only reads the weights out: the training itself (losses, last weights) is the
    // one without it.
    assert_eq!(last.meta.training.final_loss, plain.meta.training.final_loss);
    assert_eq!(averaged.meta.training.final_loss, plain.meta.training.final_loss);
    let setting = |checkpoint: &FlowCheckpoint| checkpoint.meta.training.settings.as_ref().unwrap()["ema-decay"].as_f64().unwrap();
    assert_eq!((setting(&averaged), setting(&last), setting(&plain)), (0.5, 0.0, 0.0), "checkpoint.json says which is which");
    let (plain, averaged, last) =
        (TargetPolicy::from_checkpoint(plain), TargetPolicy::from_checkpoint(averaged), TargetPolicy::from_checkpoint(last));
    let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (plain, averaged, last) = (predict(&plain), predict(&averaged), predict(&last));
    assert_eq!(last, plain, "the last weights are the unaveraged training's");
    assert_ne!(averaged, plain, "the average is other weights");
    assert!(averaged.iter().flatten().all(|v| v.is_finite()));
    let no_average = train_target_keeping_last(&set(), &small_target(), &encoder, &config(0.0), |_| {}).unwrap();
    assert!(no_average.1.is_none(), "without an average there is one readout");
}

#[test]
fn several_noise_draws_per_sample_train_deterministically_and_differ_from_one() {
    let mut model = small_target();
    model.flow.noise_draws = 3;
    let (a, b) = (train_target_with(9, model.clone()), train_target_with(9, model));
    let one = train_target_with(9, small_target());
    assert_eq!(a.meta.flow.as_ref().unwrap().noise_draws, 3, "checkpoint.json records the draws");
    assert_eq!(a.meta.training.final_loss, b.meta.training.final_loss);
    assert!(a.meta.training.final_loss.is_finite());
    assert_ne!(a.meta.training.final_loss, one.meta.training.final_loss);
    let (a, b) = (TargetPolicy::from_checkpoint(a), TargetPolicy::from_checkpoint(b));
    let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    assert_eq!(predict(&a), predict(&b), "same seed and draws, same weights");
}

#[test]
fn the_target_model_trains_deterministically_and_round_trips() {
    let a = TargetPolicy::from_checkpoint(train_target_once(5));
    let b = TargetPolicy::from_checkpoint(train_target_once(5));
    let c = TargetPolicy::from_checkpoint(train_target_once(6));
    let collector_checkpoint = train_once(1);
    // Loading builds a model (drawing from burn's one generator): not while another test trains.
    let _turn = TRAINING.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (pa, pb, pc) = (predict(&a), predict(&b), predict(&c));
    assert_eq!(pa, pb, "same seed, same weights, same noise");
    assert_ne!(pa, pc);
    assert_eq!((pa.len(), pa[0].len()), (2, 6 * 3));
    assert!(pa.iter().flatten().all(|v| v.is_finite()));
    assert_eq!(a.receding_horizon(), Some(3));
    assert_eq!(a.family(), PolicyFamily::FlowMatching);
    // Fresh noise on every call; reseeding restarts the sequence.
    let again = predict(&a);
    assert_ne!(again, pa);
    a.reseed(0x7A26E7);
    assert_eq!(predict(&a), pa);

    let dir = tempfile::tempdir().unwrap();
    a.checkpoint().save(dir.path()).unwrap();
    let loaded = load_policy(dir.path()).unwrap();
    assert_eq!(loaded.family(), PolicyFamily::FlowMatching);
    assert_eq!(predict(loaded.as_ref()), pa, "a saved and loaded target predicts exactly as before");

    // A target checkpoint where a collector is needed, and the other way round: named errors.
    let device = s2s_policy::train::device();
    let error = Checkpoint::load(dir.path(), &device, None).err().unwrap().to_string();
    assert!(error.contains("holds a flow-matching policy; a super-tiny checkpoint is needed here"), "{error}");
    let collector = tempfile::tempdir().unwrap();
    collector_checkpoint.save(collector.path()).unwrap();
    let error = FlowCheckpoint::load(collector.path(), &device, None).err().unwrap().to_string();
    assert!(error.contains("holds a super-tiny policy; a flow-matching checkpoint is needed here"), "{error}");
    let error = FlowCheckpoint::load(dir.path(), &device, Some("gpu")).err().unwrap().to_string();
    assert!(error.contains("expected preset 'gpu'"), "{error}");

    // At noise scale 0 the chunk is the flow from the noise's mean: every call predicts the same,
    // whatever the generator's state. Scales outside 0-10 are refused.
    let mut deterministic = TargetPolicy::load(dir.path()).unwrap();
    deterministic.set_noise_scale(0.0).unwrap();
    let first = predict(&deterministic);
    assert_eq!(predict(&deterministic), first);
    assert_ne!(first, pa);
    for bad in [-0.5, f32::NAN, 11.0] {
        let error = deterministic.set_noise_scale(bad).err().unwrap().to_string();
        assert!(error.contains("noise-scale must be within 0-10"), "{error}");
    }
    // A checkpoint written before the setting existed samples at 1, SmolVLA's.
    let json_path = dir.path().join("checkpoint.json");
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(json["flow"]["noise-scale"], 1.0);
    json["flow"].as_object_mut().unwrap().remove("noise-scale");
    std::fs::write(&json_path, json.to_string()).unwrap();
    assert_eq!(FlowCheckpoint::load(dir.path(), &device, None).unwrap().meta.flow.unwrap().noise_scale, 1.0);
}
