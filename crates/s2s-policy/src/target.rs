//! The flow-matching target model's checkpoint, training and inference (the model is in
//! [`crate::flow`]).

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;
use s2s_data::Rng;

use crate::PolicyError;
use crate::checkpoint::{Checkpoint, CheckpointMeta, PolicyFamily, load_meta, load_weights, save_parts};
use crate::flow::{FlowConfig, FlowMatching, euler, flow_loss_over, noisy_and_target, repeat_rows, sample_time, time_embedding};
use crate::policy::{Policy, PolicyInput, check_inputs};
use crate::samples::TrainingSet;
use crate::text::TextEncoder;
use crate::train::{
    Batch, SampleInput, Schedule, TrainConfig, TrainProgress, adamw, build_input, check_fits, checkpoint_meta, device, draw_batch, logged_loss,
};

/// Flow-matching weights plus everything needed to use them.
pub struct FlowCheckpoint {
    pub meta: CheckpointMeta,
    pub model: FlowMatching,
}

impl FlowCheckpoint {
    /// The model's sizes (`meta.model` with `meta.flow`).
    pub fn config(&self) -> FlowConfig {
        FlowConfig { base: self.meta.model.clone(), flow: self.meta.flow.clone().expect("a flow-matching checkpoint has flow settings (validated)") }
    }

    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        save_parts(dir, self.model.clone(), &self.meta)
    }

    /// Checks, without loading the weights, that `dir` holds a flow-matching checkpoint of
    /// `preset` (a run reusing a trained target model); returns its metadata.
    pub fn check(dir: &Path, preset: &str) -> Result<CheckpointMeta, PolicyError> {
        load_meta(dir, PolicyFamily::FlowMatching, Some(preset))
    }

    /// Loads a flow-matching checkpoint onto `device`; refuses one of another family, and with
    /// `expected_preset`, one of another preset.
    pub fn load(dir: &Path, device: &Device, expected_preset: Option<&str>) -> Result<FlowCheckpoint, PolicyError> {
        let meta = load_meta(dir, PolicyFamily::FlowMatching, expected_preset)?;
        let flow = meta.flow.clone().expect("validated: a flow-matching checkpoint has flow settings");
        let model = load_weights(dir, FlowConfig { base: meta.model.clone(), flow }.init(device))?;
        Ok(FlowCheckpoint { meta, model })
    }
}

/// Trains the target model on `set` from scratch.
pub fn train_target(
    set: &TrainingSet,
    model_config: &FlowConfig,
    text_encoder: &TextEncoder,
    config: &TrainConfig,
    progress: impl FnMut(TrainProgress),
) -> Result<FlowCheckpoint, PolicyError> {
    Ok(train_target_keeping_last(set, model_config, text_encoder, config, progress)?.0)
}

/// [`train_target`], and with a weight average (`TrainConfig::ema_decay` > 0) also the last
/// step's weights as a checkpoint of their own (its `ema_decay` recorded as 0): two readouts of
/// one training, to compare.
pub fn train_target_keeping_last(
    set: &TrainingSet,
    model_config: &FlowConfig,
    text_encoder: &TextEncoder,
    config: &TrainConfig,
    mut progress: impl FnMut(TrainProgress),
) -> Result<(FlowCheckpoint, Option<FlowCheckpoint>), PolicyError> {
    model_config.validate().map_err(PolicyError::Config)?;
    check_fits(set, &model_config.base, text_encoder, config)?;
    let started = Instant::now();
    let device = device().autodiff();
    device.seed(config.seed);
    let model = model_config.init(&device);
    let instructions = Checkpoint::embed_instructions(text_encoder, &set.instructions());
    let mut optimizer = adamw(config).init();
    let mut schedule = Schedule::new(config)?;
    let mut rng = Rng::new(config.seed ^ 0xF10E);
    let index = set.sample_index();
    let base = &model_config.base;
    let (horizon, action_dim, d) = (base.chunk_len, base.action_dim, base.d_model);
    let mut last_loss = f32::NAN;
    // One part's noisy chunks, times and target velocities, `draws` of each per sample (drawn
    // here, on the calling thread, in order: a sample's draws are adjacent rows), then its masked
    // velocity MSE divided by the whole batch's valid values. The context is encoded once per
    // sample and repeated for its draws.
    let draws = model_config.flow.noise_draws;
    let prepare = |part: Batch, rng: &mut Rng| {
        let per_sample = horizon * action_dim;
        let mut noisy = Vec::with_capacity(part.targets.len() * draws);
        let mut velocity = Vec::with_capacity(part.targets.len() * draws);
        let mut times = Vec::with_capacity(part.size * draws);
        let mut mask = Vec::with_capacity(part.mask.len() * draws);
        for (actions, valid) in part.targets.chunks(per_sample).zip(part.mask.chunks(horizon)) {
            for _ in 0..draws {
                let t = sample_time(rng);
                let noise: Vec<f32> = (0..per_sample).map(|_| rng.normal() as f32).collect();
                let (x, u) = noisy_and_target(actions, &noise, t);
                noisy.extend(x);
                velocity.extend(u);
                times.push(t);
                mask.extend_from_slice(valid);
            }
        }
        (part, noisy, velocity, mask, time_embedding(&times, d))
    };
    let part_loss = |model: &FlowMatching, prepared: (Batch, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>), valid_values: f32, device: &Device| {
        let (part, noisy, velocity, mask, time) = prepared;
        let rows = part.size * draws;
        let shape = [rows, horizon, action_dim];
        let noisy = Tensor::<3>::from_data(TensorData::new(noisy, shape), device);
        let velocity = Tensor::<3>::from_data(TensorData::new(velocity, shape), device);
        let time = Tensor::<2>::from_data(TensorData::new(time, [rows, d]), device);
        let mask = Tensor::<3>::from_data(TensorData::new(mask, [rows, horizon, 1]), device);
        let (context, pad) = model.context(part.input);
        let (context, pad) = (repeat_rows(context, draws), repeat_rows(pad, draws));
        flow_loss_over(model.velocity(context, pad, noisy, time), velocity, mask, valid_values)
    };
    let mut average = crate::ema::WeightAverage::new(config.ema_decay as f32);
    let model = crate::parallel::with_helper(config.batch_size, config.parts, |helper| -> Result<FlowMatching, PolicyError> {
        let mut model = model;
        for step in 0..config.steps {
            let parts = draw_batch(set, &index, &instructions, base, config, &mut rng, &device);
            let valid_values = (parts.iter().map(|part| part.valid_values(action_dim)).sum::<f32>() * draws as f32).max(action_dim as f32);
            let prepared: Vec<_> = parts.into_iter().map(|part| prepare(part, &mut rng)).collect();
            let (grads, loss) = crate::parallel::step_gradients(helper, &model, prepared, &device, |replica, prepared| {
                part_loss(replica, prepared, valid_values, &device)
            });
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
    let meta = checkpoint_meta(
        set,
        PolicyFamily::FlowMatching,
        base,
        Some(model_config.flow.clone()),
        text_encoder,
        instructions,
        config,
        last_loss,
        started.elapsed().as_secs_f64(),
    );
    let last = model.valid();
    Ok(match average {
        Some(average) => {
            let averaged = FlowCheckpoint { meta: meta.clone(), model: average.apply(last.clone()) };
            let mut last_meta = meta;
            if let Some(serde_json::Value::Object(settings)) = last_meta.training.settings.as_mut() {
                settings.insert("ema-decay".into(), serde_json::json!(0.0));
            }
            (averaged, Some(FlowCheckpoint { meta: last_meta, model: last }))
        }
        None => (FlowCheckpoint { meta, model: last }, None),
    })
}

/// A trained target model ready to act: each call integrates fresh noise (drawn from a seeded
/// generator, so a sequence of calls is reproducible, and scaled by the checkpoint's
/// `noise-scale`; at 0 the policy is deterministic) to a chunk of H actions.
pub struct TargetPolicy {
    checkpoint: FlowCheckpoint,
    device: Device,
    dir: PathBuf,
    rng: RefCell<Rng>,
}

impl TargetPolicy {
    pub fn load(dir: &Path) -> Result<TargetPolicy, PolicyError> {
        let device = device();
        let checkpoint = FlowCheckpoint::load(dir, &device, None)?;
        Ok(TargetPolicy { checkpoint, device, dir: dir.to_path_buf(), rng: RefCell::new(Rng::new(0x7A26E7)) })
    }

    pub fn from_checkpoint(checkpoint: FlowCheckpoint) -> TargetPolicy {
        let device = device();
        let model = checkpoint.model.to_device(&device);
        TargetPolicy {
            checkpoint: FlowCheckpoint { meta: checkpoint.meta, model },
            device,
            dir: PathBuf::new(),
            rng: RefCell::new(Rng::new(0x7A26E7)),
        }
    }

    pub fn checkpoint(&self) -> &FlowCheckpoint {
        &self.checkpoint
    }

    /// Replaces the checkpoint's inference noise scale ([`crate::flow::FlowSettings::noise_scale`])
    /// for this policy; refuses one outside 0-10.
    pub fn set_noise_scale(&mut self, scale: f32) -> Result<(), PolicyError> {
        crate::flow::check_noise_scale(scale).map_err(PolicyError::Config)?;
        self.checkpoint.meta.flow.as_mut().expect("a flow-matching checkpoint has flow settings (validated)").noise_scale = scale;
        Ok(())
    }

    /// Replaces how many actions of each chunk are executed before the next is predicted
    /// ([`crate::flow::FlowSettings::n_action_steps`]) for this policy; refuses 0 or more than
    /// the chunk's length.
    pub fn set_n_action_steps(&mut self, steps: usize) -> Result<(), PolicyError> {
        crate::flow::check_n_action_steps(steps, self.checkpoint.meta.model.chunk_len).map_err(PolicyError::Config)?;
        self.checkpoint.meta.flow.as_mut().expect("a flow-matching checkpoint has flow settings (validated)").n_action_steps = steps;
        Ok(())
    }

    /// Restarts the noise sequence (so two evaluations of the same checkpoint agree).
    pub fn reseed(&self, seed: u64) {
        *self.rng.borrow_mut() = Rng::new(seed);
    }
}

impl Policy for TargetPolicy {
    fn family(&self) -> PolicyFamily {
        PolicyFamily::FlowMatching
    }

    fn meta(&self) -> &CheckpointMeta {
        &self.checkpoint.meta
    }

    fn receding_horizon(&self) -> Option<usize> {
        self.checkpoint.meta.flow.as_ref().map(|flow| flow.n_action_steps)
    }

    fn predict(&self, inputs: &[PolicyInput]) -> Result<Vec<Vec<f32>>, PolicyError> {
        if inputs.is_empty() {
            return Ok(Vec::new());
        }
        let meta = &self.checkpoint.meta;
        let config = self.checkpoint.config();
        let base = &config.base;
        let texts: Vec<Vec<Vec<f32>>> = inputs.iter().map(|i| meta.instruction_tokens(i.instruction)).collect::<Result<_, _>>()?;
        check_inputs(inputs, base.cameras, base.state_dim)?;
        let samples: Vec<SampleInput> = inputs
            .iter()
            .zip(&texts)
            .map(|(input, text)| SampleInput {
                images: input.images.iter().map(|i| i.rgb.as_slice()).collect(),
                source_width: input.images[0].width as usize,
                source_height: input.images[0].height as usize,
                state: meta.state_norm.normalize(input.state),
                text,
            })
            .collect();
        let batch = inputs.len();
        let (context, pad) = self.checkpoint.model.context(build_input(&samples, base, &self.device, None));
        let shape = [batch, base.chunk_len, base.action_dim];
        let noise: Vec<f32> = {
            let mut rng = self.rng.borrow_mut();
            let scale = config.flow.noise_scale;
            (0..shape.iter().product::<usize>()).map(|_| scale * rng.normal() as f32).collect()
        };
        let mut failure = None;
        let chunks = euler(noise, config.flow.euler_steps, |x, t| {
            let noisy = Tensor::<3>::from_data(TensorData::new(x.to_vec(), shape), &self.device);
            let time = Tensor::<2>::from_data(TensorData::new(time_embedding(&vec![t; batch], base.d_model), [batch, base.d_model]), &self.device);
            let velocity = self.checkpoint.model.velocity(context.clone(), pad.clone(), noisy, time);
            match velocity.into_data().try_into_vec::<f32>() {
                Ok(values) => values,
                Err(error) => {
                    failure = Some(format!("{error:?}"));
                    vec![0.0; x.len()]
                }
            }
        });
        if let Some(error) = failure {
            return Err(PolicyError::Inference(error));
        }
        let per_chunk = base.chunk_len * base.action_dim;
        Ok(chunks.chunks(per_chunk).map(|chunk| chunk.chunks(base.action_dim).flat_map(|row| meta.action_norm.denormalize(row)).collect()).collect())
    }

    fn source(&self) -> &Path {
        &self.dir
    }
}
