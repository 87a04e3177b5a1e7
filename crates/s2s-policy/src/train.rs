//! Training SuperTiny: masked L1 on the action chunk (ACT-style padding at episode ends), AdamW,
//! linear warm-up then cosine decay, gradient clipping, random-shift image augmentation,
//! deterministic under a seed.

use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::lr_scheduler::cosine::CosineAnnealingLrSchedulerConfig;
use burn::optim::AdamWConfig;
use burn::prelude::*;
use s2s_data::Rng;
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::checkpoint::{Checkpoint, CheckpointMeta, TrainingSummary};
use crate::model::{SuperTiny, SuperTinyConfig, SuperTinyInput};
use crate::samples::TrainingSet;
use crate::text::TextEncoder;

/// Optimisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct TrainConfig {
    pub steps: u64,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
    /// Linear warm-up steps before the cosine decay.
    pub warmup_steps: u64,
    /// Per-parameter gradient norm clip.
    pub grad_clip_norm: f32,
    /// Images shift by up to this many pixels (replicate padding), per sample and camera.
    pub shift_pixels: usize,
    pub seed: u64,
    /// Parts each batch is split into for data-parallel steps on the CPU (1: none, the
    /// default). See `parallel`: 2 overlaps one part's backward with the other's forward;
    /// measured +4-14 % samples/s on 2 cores with the cpu preset (BENCHMARKS.md), at the price
    /// of batch norm seeing each part's statistics.
    #[serde(default = "one")]
    pub parts: usize,
    /// The decay of an exponential moving average of the weights kept while training (`ema`):
    /// the checkpoint then holds the average over about the last 1 / (1 - decay) steps instead
    /// of the last step's weights. 0 (the default, and every checkpoint written before the
    /// setting existed): no average.
    #[serde(default)]
    pub ema_decay: f64,
}

fn one() -> usize {
    1
}

impl TrainConfig {
    /// Rejects settings that cannot train, naming the setting.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |message: String| Err(PolicyError::Config(message));
        if self.steps == 0 {
            return bad("steps must be at least 1 (0 would write an untrained checkpoint)".into());
        }
        if !(1..=4096).contains(&self.batch_size) {
            return bad(format!("batch size must be 1-4096, got {}", self.batch_size));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate <= 1.0) {
            return bad(format!("learning rate must be in (0, 1], got {}", self.learning_rate));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad(format!("weight decay must be finite and non-negative, got {}", self.weight_decay));
        }
        if !(self.grad_clip_norm.is_finite() && self.grad_clip_norm > 0.0) {
            return bad(format!("gradient clip norm must be positive, got {}", self.grad_clip_norm));
        }
        if self.shift_pixels > 64 {
            return bad(format!("shift must be at most 64 pixels, got {}", self.shift_pixels));
        }
        if !(self.ema_decay.is_finite() && (0.0..1.0).contains(&self.ema_decay)) {
            return bad(format!("ema-decay must be in [0, 1) (0: no average), got {:?}", self.ema_decay));
        }
        if !(1..=self.batch_size.max(1)).contains(&self.parts) || self.parts > 2 {
            return bad(format!("parts must be 1 or 2 (and at most the batch size), got {}", self.parts));
        }
        Ok(())
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 1500,
            batch_size: 32,
            learning_rate: 1e-3,
            weight_decay: 1e-4,
            warmup_steps: 100,
            grad_clip_norm: 1.0,
            shift_pixels: 4,
            seed: 0,
            parts: 1,
            ema_decay: 0.0,
        }
    }
}

/// One sample's inputs before batching.
pub struct SampleInput<'a> {
    /// One RGB HWC image per camera, `source_width` x `source_height` pixels (any aspect: it is
    /// resized to the model's square input).
    pub images: Vec<&'a [u8]>,
    pub source_width: usize,
    pub source_height: usize,
    /// Normalised state.
    pub state: Vec<f32>,
    pub text: &'a [Vec<f32>],
}

/// Builds a batch on `device`; with `augment`, shifts each image by a random offset.
pub fn build_input(samples: &[SampleInput], config: &SuperTinyConfig, device: &Device, mut augment: Option<(&mut Rng, usize)>) -> SuperTinyInput {
    let batch = samples.len();
    let size = config.image_size;
    let mut pixels = Vec::with_capacity(batch * config.cameras * 3 * size * size);
    for sample in samples {
        for camera in 0..config.cameras {
            let (dx, dy) = match augment.as_mut() {
                Some((rng, shift)) if *shift > 0 => {
                    let span = (2 * *shift + 1) as f64;
                    ((rng.uniform() * span) as i64 - *shift as i64, (rng.uniform() * span) as i64 - *shift as i64)
                }
                _ => (0, 0),
            };
            write_chw(sample.images[camera], (sample.source_width, sample.source_height), size, dx, dy, &mut pixels);
        }
    }
    let images = Tensor::<5>::from_data(TensorData::new(pixels, [batch, config.cameras, 3, size, size]), device);
    let state: Vec<f32> = samples.iter().flat_map(|s| s.state.iter().copied()).collect();
    let state = Tensor::<2>::from_data(TensorData::new(state, [batch, config.state_dim]), device);
    let tokens = config.max_text_tokens;
    let mut text = vec![0.0f32; batch * tokens * config.text_dim];
    let mut pad = vec![true; batch * tokens];
    for (b, sample) in samples.iter().enumerate() {
        for (t, token) in sample.text.iter().take(tokens).enumerate() {
            let start = (b * tokens + t) * config.text_dim;
            let width = token.len().min(config.text_dim);
            text[start..start + width].copy_from_slice(&token[..width]);
            pad[b * tokens + t] = false;
        }
    }
    SuperTinyInput {
        images,
        state,
        text: Tensor::<3>::from_data(TensorData::new(text, [batch, tokens, config.text_dim]), device),
        text_pad: Tensor::<2, Bool>::from_data(TensorData::new(pad, [batch, tokens]), device),
    }
}

/// Appends an HWC u8 image as CHW f32 in [-1, 1], resized (nearest) from `(width, height)` to
/// `target` pixels square and shifted by (dx, dy) with replicated borders. The caller checks
/// that `rgb` holds width x height x 3 bytes.
fn write_chw(rgb: &[u8], (width, height): (usize, usize), target: usize, dx: i64, dy: i64, out: &mut Vec<f32>) {
    let map = |v: usize, shift: i64, source: usize| -> usize {
        let shifted = (v as i64 + shift).clamp(0, target as i64 - 1) as usize;
        (shifted * source / target).min(source - 1)
    };
    let columns: Vec<usize> = (0..target).map(|x| map(x, dx, width)).collect();
    for channel in 0..3 {
        for y in 0..target {
            let row = map(y, dy, height) * width;
            for &column in &columns {
                out.push(f32::from(rgb[(row + column) * 3 + channel]) / 127.5 - 1.0);
            }
        }
    }
}

/// The training device: the CPU (flex) backend, CUDA with the `cuda` feature, or LibTorch
/// (its CPU kernels) with the `tch` feature.
pub fn device() -> Device {
    #[cfg(feature = "cuda")]
    {
        Device::cuda(0)
    }
    // burn 0.22 marks its LibTorch backend deprecated; measured here as the faster CPU path.
    #[cfg(all(feature = "tch", not(feature = "cuda")))]
    #[allow(deprecated)]
    {
        Device::libtorch()
    }
    #[cfg(not(any(feature = "cuda", feature = "tch")))]
    {
        Device::flex()
    }
}

/// The backend [`device`] runs on, as benchmarks name it: `flex`, `cuda` or `libtorch`.
pub fn backend_name() -> &'static str {
    if cfg!(feature = "cuda") {
        "cuda"
    } else if cfg!(feature = "tch") {
        "libtorch"
    } else {
        "flex"
    }
}

/// With the `tch` feature, makes LibTorch run its kernels on one thread per process unless the
/// user set `OMP_NUM_THREADS`; without it, does nothing. A run trains its target models in child
/// processes beside its own training, so two LibTorch processes share the 2 cores: at LibTorch's
/// default (a thread per core each) their OpenMP threads wait for each other and both train at a
/// quarter of their speed, while at one thread each they make 190-220 samples/s together against
/// 104-112 for one process alone; spinning OpenMP threads also slow the simulator's threads
/// beside inference (BENCHMARKS.md, "LibTorch's threads"). One thread also keeps the figures
/// independent of the machine's load (a count that followed what is free would change the order
/// of sums). LibTorch applies the setting to every thread that calls it (libgomp has read the
/// environment before `main`, so setting `OMP_NUM_THREADS` here would be too late).
pub fn one_kernel_thread_unless_told() {
    #[cfg(all(feature = "tch", not(feature = "cuda")))]
    if std::env::var_os("OMP_NUM_THREADS").is_none() {
        tch::set_num_threads(1);
    }
}

/// The threads of [`device`]'s backend's kernels with the `tch` feature (LibTorch's intra-op
/// threads); `None` for Flex and CUDA, which choose their own.
pub fn kernel_threads() -> Option<i32> {
    #[cfg(all(feature = "tch", not(feature = "cuda")))]
    {
        Some(tch::get_num_threads())
    }
    #[cfg(not(all(feature = "tch", not(feature = "cuda"))))]
    {
        None
    }
}

/// What `train` reports per logged step.
#[derive(Debug, Clone, Copy)]
pub struct TrainProgress {
    pub step: u64,
    pub loss: f32,
    pub learning_rate: f64,
}

/// Refuses a model that does not fit the data, the text encoder or sane settings.
pub(crate) fn check_fits(
    set: &TrainingSet,
    model_config: &SuperTinyConfig,
    text_encoder: &TextEncoder,
    config: &TrainConfig,
) -> Result<(), PolicyError> {
    if set.features.state_names.len() != model_config.state_dim || set.features.action_names.len() != model_config.action_dim {
        return Err(PolicyError::Data(format!(
            "the data has state/action dimensions {}/{}, the model {}/{}",
            set.features.state_names.len(),
            set.features.action_names.len(),
            model_config.state_dim,
            model_config.action_dim
        )));
    }
    if set.features.cameras.len() != model_config.cameras {
        return Err(PolicyError::Data(format!("the data has {} cameras, the model {}", set.features.cameras.len(), model_config.cameras)));
    }
    config.validate()?;
    model_config.validate().map_err(PolicyError::Config)?;
    if text_encoder.dim() != model_config.text_dim {
        return Err(PolicyError::Data(format!(
            "the text encoder gives {} values per token, the model takes {}",
            text_encoder.dim(),
            model_config.text_dim
        )));
    }
    Ok(())
}

/// The loss read back every 25 steps and at the last (a read-back synchronises the backend);
/// a non-finite one stops training as diverged.
pub(crate) fn logged_loss(loss: Tensor<1>, step: u64, steps: u64, last: f32) -> Result<f32, PolicyError> {
    if !step.is_multiple_of(25) && step + 1 != steps {
        return Ok(last);
    }
    let value = loss.into_scalar::<f32>();
    if !value.is_finite() {
        return Err(PolicyError::Diverged { step, loss: value });
    }
    Ok(value)
}

/// AdamW with the settings' weight decay and per-parameter gradient-norm clipping.
pub(crate) fn adamw(config: &TrainConfig) -> AdamWConfig {
    AdamWConfig::new().with_weight_decay(config.weight_decay as f32).with_grad_clipping(Some(GradientClippingConfig::Norm(config.grad_clip_norm)))
}

/// Linear warm-up then cosine decay to 5 % of the peak.
pub(crate) struct Schedule {
    warmup: u64,
    peak: f64,
    cosine: burn::lr_scheduler::module_lr_scheduler::ModuleLrScheduler,
}

impl Schedule {
    pub(crate) fn new(config: &TrainConfig) -> Result<Schedule, PolicyError> {
        let warmup = config.warmup_steps.min(config.steps.saturating_sub(1));
        let cosine = CosineAnnealingLrSchedulerConfig::new(config.learning_rate, (config.steps - warmup).max(1) as usize)
            .with_min_lr(config.learning_rate * 0.05)
            .init()
            .map_err(PolicyError::Config)?;
        Ok(Schedule { warmup, peak: config.learning_rate, cosine })
    }

    pub(crate) fn rate(&mut self, step: u64) -> f64 {
        if step < self.warmup { self.peak * (step + 1) as f64 / (self.warmup + 1) as f64 } else { self.cosine.step().base() }
    }
}

/// A part of a training batch: the model's input, the action chunks' targets
/// `[size * chunk_len * action_dim]` and their validity `[size * chunk_len]`.
pub(crate) struct Batch {
    pub size: usize,
    pub input: SuperTinyInput,
    pub targets: Vec<f32>,
    pub mask: Vec<f32>,
}

impl Batch {
    /// Valid target values (valid steps times the action's dimension).
    pub(crate) fn valid_values(&self, action_dim: usize) -> f32 {
        self.mask.iter().sum::<f32>() * action_dim as f32
    }
}

/// Draws a batch of `config.batch_size` samples, split into `config.parts` parts.
pub(crate) fn draw_batch(
    set: &TrainingSet,
    index: &[(usize, usize)],
    instructions: &std::collections::BTreeMap<String, Vec<Vec<f32>>>,
    model_config: &SuperTinyConfig,
    config: &TrainConfig,
    rng: &mut Rng,
    device: &Device,
) -> Vec<Batch> {
    let (source_width, source_height) = (set.features.image_width as usize, set.features.image_height as usize);
    let picks: Vec<(usize, usize)> = (0..config.batch_size).map(|_| index[(rng.uniform() * index.len() as f64) as usize % index.len()]).collect();
    let mut parts = Vec::new();
    let mut rest = picks.as_slice();
    for size in crate::parallel::part_sizes(config.batch_size, config.parts) {
        let (part, tail) = rest.split_at(size);
        rest = tail;
        let samples: Vec<SampleInput> = part
            .iter()
            .map(|&(e, t)| {
                let episode = &set.episodes[e];
                SampleInput {
                    images: episode.images[t].iter().map(Vec::as_slice).collect(),
                    source_width,
                    source_height,
                    state: set.state_norm.normalize(&episode.states[t]),
                    text: &instructions[&episode.instruction],
                }
            })
            .collect();
        let input = build_input(&samples, model_config, device, Some((&mut *rng, config.shift_pixels)));
        let mut targets = Vec::with_capacity(size * model_config.chunk_len * model_config.action_dim);
        let mut mask = Vec::with_capacity(size * model_config.chunk_len);
        for &(e, t) in part {
            let (values, valid) = set.chunk(e, t, model_config.chunk_len);
            targets.extend(values);
            mask.extend(valid);
        }
        parts.push(Batch { size, input, targets, mask });
    }
    parts
}

/// checkpoint.json for weights trained on `set` with these settings.
#[expect(clippy::too_many_arguments, reason = "the fields of one record")]
pub(crate) fn checkpoint_meta(
    set: &TrainingSet,
    family: crate::PolicyFamily,
    model_config: &SuperTinyConfig,
    flow: Option<crate::flow::FlowSettings>,
    text_encoder: &TextEncoder,
    instructions: std::collections::BTreeMap<String, Vec<Vec<f32>>>,
    config: &TrainConfig,
    final_loss: f32,
    secs: f64,
) -> CheckpointMeta {
    CheckpointMeta {
        family,
        flow,
        format: Checkpoint::format().into(),
        model: model_config.clone(),
        state_norm: set.state_norm.clone(),
        action_norm: set.action_norm.clone(),
        text_encoder: match text_encoder {
            TextEncoder::T5 { .. } => "t5".into(),
            TextEncoder::Hashed { .. } => "hashed".into(),
        },
        instructions,
        camera_names: set.features.cameras.clone(),
        source_image_size: set.features.image_width,
        source_image_height: (set.features.image_height != set.features.image_width).then_some(set.features.image_height),
        training: TrainingSummary {
            steps: config.steps,
            batch_size: config.batch_size,
            episodes: set.episodes.len(),
            frames: set.frames(),
            final_loss,
            seed: config.seed,
            secs,
            settings: serde_json::to_value(config).ok(),
        },
    }
}

/// The keys in which model `old` (a checkpoint's) and `new` differ, with both values.
pub fn model_differences(old: &SuperTinyConfig, new: &SuperTinyConfig) -> String {
    let as_map = |config: &SuperTinyConfig| match serde_json::to_value(config) {
        Ok(serde_json::Value::Object(map)) => map,
        _ => serde_json::Map::new(),
    };
    let (old_map, new_map) = (as_map(old), as_map(new));
    let differences: Vec<String> = new_map
        .iter()
        .filter(|(key, value)| old_map.get(*key) != Some(value))
        .map(|(key, value)| format!("{key} {} in the checkpoint, {value} here", old_map.get(key).map_or("absent".to_string(), ToString::to_string)))
        .collect();
    differences.join("; ")
}

/// Why a warm start from a checkpoint of model `old` cannot train model `new`.
pub fn warm_start_mismatch(old: &SuperTinyConfig, new: &SuperTinyConfig) -> String {
    format!(
        "cannot warm-start from a '{}' checkpoint of another model ({}): a checkpoint made before the preset changed \
         continues only with its own model (`s2s train collector --set`), and a run started before it cannot be resumed \
         (start a new run directory)",
        old.preset,
        model_differences(old, new)
    )
}

/// Trains a collector on `set` (from scratch, or continuing `warm_start`).
pub fn train(
    set: &TrainingSet,
    model_config: &SuperTinyConfig,
    text_encoder: &TextEncoder,
    config: &TrainConfig,
    warm_start: Option<Checkpoint>,
    mut progress: impl FnMut(TrainProgress),
) -> Result<Checkpoint, PolicyError> {
    check_fits(set, model_config, text_encoder, config)?;
    let started = Instant::now();
    let device = device().autodiff();
    device.seed(config.seed);
    let model = match warm_start {
        Some(checkpoint) => {
            if &checkpoint.meta.model != model_config {
                return Err(PolicyError::Checkpoint { path: Default::default(), message: warm_start_mismatch(&checkpoint.meta.model, model_config) });
            }
            checkpoint.model.to_device(&device).train()
        }
        None => model_config.init(&device),
    };
    let instructions = Checkpoint::embed_instructions(text_encoder, &set.instructions());
    let mut optimizer = adamw(config).init();
    let mut schedule = Schedule::new(config)?;
    let mut rng = Rng::new(config.seed ^ 0xA11CE);
    let index = set.sample_index();
    let (chunk_len, action_dim) = (model_config.chunk_len, model_config.action_dim);
    let mut last_loss = f32::NAN;
    // The masked L1 of one part, divided by the whole batch's valid values.
    let part_loss = |model: &SuperTiny, part: Batch, valid_values: f32, device: &Device| {
        let targets = Tensor::<3>::from_data(TensorData::new(part.targets, [part.size, chunk_len, action_dim]), device);
        let mask = Tensor::<3>::from_data(TensorData::new(part.mask, [part.size, chunk_len, 1]), device);
        ((model.forward(part.input) - targets).abs() * mask).sum().div_scalar(valid_values)
    };
    let mut average = crate::ema::WeightAverage::new(config.ema_decay as f32);
    let model = crate::parallel::with_helper(config.batch_size, config.parts, |helper| -> Result<SuperTiny, PolicyError> {
        let mut model = model;
        for step in 0..config.steps {
            let parts = draw_batch(set, &index, &instructions, model_config, config, &mut rng, &device);
            let valid_values = parts.iter().map(|part| part.valid_values(action_dim)).sum::<f32>().max(action_dim as f32);
            let (grads, loss) =
                crate::parallel::step_gradients(helper, &model, parts, &device, |replica, part| part_loss(replica, part, valid_values, &device));
            let learning_rate = schedule.rate(step);
            model = optimizer.step(learning_rate, model, grads);
            if let Some(average) = average.as_mut() {
                average.update(&model);
            }
            last_loss = logged_loss(loss, step, config.steps, last_loss)?;
            progress(TrainProgress { step, loss: last_loss, learning_rate });
        }
        Ok(model)
    })?;
    let model = match &average {
        Some(average) => average.apply(model.valid()),
        None => model.valid(),
    };
    let meta = checkpoint_meta(
        set,
        crate::PolicyFamily::SuperTiny,
        model_config,
        None,
        text_encoder,
        instructions,
        config,
        last_loss,
        started.elapsed().as_secs_f64(),
    );
    Ok(Checkpoint::new(meta, model))
}

#[cfg(test)]
mod tests {
    use super::write_chw;

    #[test]
    fn shift_replicates_borders_and_resize_is_nearest() {
        // A 2x2 image: pixel values 0, 1, 2, 3 in the red channel.
        let rgb = [0u8, 0, 0, 51, 0, 0, 102, 0, 0, 153, 0, 0];
        let mut out = Vec::new();
        write_chw(&rgb, (2, 2), 4, 0, 0, &mut out);
        let red: Vec<i32> = out[..16].iter().map(|v| ((v + 1.0) * 127.5).round() as i32).collect();
        assert_eq!(red, vec![0, 0, 51, 51, 0, 0, 51, 51, 102, 102, 153, 153, 102, 102, 153, 153]);
        let mut shifted = Vec::new();
        write_chw(&rgb, (2, 2), 2, 1, 0, &mut shifted);
        let red: Vec<i32> = shifted[..4].iter().map(|v| ((v + 1.0) * 127.5).round() as i32).collect();
        assert_eq!(red, vec![51, 51, 153, 153]);
    }
}
