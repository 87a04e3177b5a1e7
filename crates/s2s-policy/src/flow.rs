//! The target model: a SmolVLA-style flow-matching policy.
//!
//! Context: SuperTiny's image tokens per camera, instruction tokens and a state token, through
//! a transformer encoder. Action expert: a transformer over H action tokens (the noisy chunk
//! plus a learned position and a timestep embedding); each of its layers self-attends over the
//! chunk, then cross-attends to the context (SmolVLA alternates whole layers of the two kinds,
//! and its context is a pretrained VLM's; here the backbone is trained from scratch). It
//! outputs a velocity per token.
//!
//! Training (SmolVLA's): t ~ Beta(1.5, 1.0), x_t = t·ε + (1 − t)·a with ε ~ N(0, I), loss
//! ‖v(x_t, t) − (ε − a)‖² over the valid steps of the chunk. Inference: Euler steps from noise
//! (t = 1) to the chunk (t = 0), then the first `n_action_steps` actions are executed and the
//! policy replans (receding horizon). The starting noise is scaled by `noise_scale`: SmolVLA
//! samples at 1; the presets start from its mean (0), which the development grid preferred.

use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::silu;
use serde::{Deserialize, Serialize};

use crate::model::{SuperTiny, SuperTinyConfig, SuperTinyInput};
use s2s_data::Rng;

/// SmolVLA's time distribution, Beta(alpha, beta).
pub const TIME_BETA: (f64, f64) = (1.5, 1.0);

/// What the flow-matching family adds to SuperTiny's sizes (saved in checkpoint.json `flow`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct FlowSettings {
    /// Transformer encoder layers over the context tokens (0: none).
    pub context_layers: usize,
    /// Actions executed from each predicted chunk before replanning.
    pub n_action_steps: usize,
    /// Euler steps from noise to the chunk at inference.
    pub euler_steps: usize,
    /// Standard deviation of the noise the integration starts from at inference. 1 samples the
    /// learned distribution (SmolVLA's); 0 integrates from the noise's mean, a deterministic
    /// policy. Chosen on the development grid (docs/EXPERIMENTS.md, "The noise scale"): on 100 expert
    /// demonstrations the cpu preset makes 2/40 at 1, 8/40 at 0.5, 21/40 at 0.25, 25/40 at 0.
    /// A checkpoint written before this setting existed samples at 1.
    #[serde(default = "unit_noise")]
    pub noise_scale: f32,
    /// Training only: the (time, noise) pairs drawn for each sample of a batch. The context
    /// (images, text, state) is encoded once per sample and shared by its draws, so more draws
    /// average the flow-matching loss's noise over one pass of the trunk. 1 (SmolVLA's, and every
    /// checkpoint written before the setting existed) draws one pair per sample.
    #[serde(default = "one_draw")]
    pub noise_draws: usize,
}

fn unit_noise() -> f32 {
    1.0
}

fn one_draw() -> usize {
    1
}

/// The most (time, noise) draws per training sample a config may ask for.
pub const MAX_NOISE_DRAWS: usize = 64;

/// The presets' noise scale (see [`FlowSettings::noise_scale`]).
pub const DEFAULT_NOISE_SCALE: f32 = 0.0;

/// The whole model's sizes: the context encoder and action expert share SuperTiny's widths
/// (`base.chunk_len` is the horizon H, `base.decoder_layers` the expert's layers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlowConfig {
    pub base: SuperTinyConfig,
    pub flow: FlowSettings,
}

impl FlowConfig {
    /// `cpu`: trains on 2 cores in minutes (96 px, quarter-width ResNet, d_model 128, H = 50).
    pub fn cpu(cameras: usize, state_dim: usize, action_dim: usize) -> FlowConfig {
        // The collector's trunk (group norm, coordinate channels). Chosen on the development grid
        // (docs/EXPERIMENTS.md, "The target model's trunk and training length"): trained 3000 steps
        // on a curated D(2), 35/120 against 29/120 for the earlier batch-norm trunk without
        // coordinate channels at 1000 steps. A run saved with that earlier trunk keeps it (`RunConfig::from_saved_toml`), and a checkpoint carries
        // its own config.
        let base = SuperTinyConfig { chunk_len: 50, decoder_layers: 2, ..SuperTinyConfig::cpu(cameras, state_dim, action_dim) };
        FlowConfig {
            base,
            flow: FlowSettings { context_layers: 1, n_action_steps: 10, euler_steps: 10, noise_scale: DEFAULT_NOISE_SCALE, noise_draws: 1 },
        }
    }

    /// `gpu`: full ResNet-18 at 224 px, d_model 256, a 4-layer context and 4-layer expert.
    pub fn gpu(cameras: usize, state_dim: usize, action_dim: usize) -> FlowConfig {
        let base =
            SuperTinyConfig { preset: "gpu".into(), chunk_len: 50, decoder_layers: 4, ..SuperTinyConfig::paper(cameras, state_dim, action_dim) };
        FlowConfig {
            base,
            flow: FlowSettings { context_layers: 4, n_action_steps: 10, euler_steps: 10, noise_scale: DEFAULT_NOISE_SCALE, noise_draws: 1 },
        }
    }

    pub const PRESETS: &'static str = "cpu, gpu";

    pub fn preset(name: &str, cameras: usize, state_dim: usize, action_dim: usize) -> Option<FlowConfig> {
        match name {
            "cpu" => Some(Self::cpu(cameras, state_dim, action_dim)),
            "gpu" => Some(Self::gpu(cameras, state_dim, action_dim)),
            _ => None,
        }
    }

    /// Checks every size before anything is built (a checkpoint's config may come from anyone).
    pub fn validate(&self) -> Result<(), String> {
        self.base.validate()?;
        let f = &self.flow;
        if f.context_layers > 64 || !(1..=1000).contains(&f.euler_steps) || !(1..=self.base.chunk_len).contains(&f.n_action_steps) {
            return Err(format!(
                "flow settings out of range: context-layers {} (0-64), euler-steps {} (1-1000), n-action-steps {} (1-{}, the horizon)",
                f.context_layers, f.euler_steps, f.n_action_steps, self.base.chunk_len
            ));
        }
        if !(1..=MAX_NOISE_DRAWS).contains(&f.noise_draws) {
            return Err(format!("flow settings out of range: noise-draws {} (1-{MAX_NOISE_DRAWS})", f.noise_draws));
        }
        check_noise_scale(f.noise_scale)
    }

    /// An upper bound on the parameter count (SuperTiny's, plus the context layers and the
    /// action and time inputs).
    pub fn approx_parameters(&self) -> usize {
        let d = self.base.d_model;
        let context = self.flow.context_layers.saturating_mul(4usize.saturating_mul(d * d).saturating_add(2 * d * self.base.d_ff));
        self.base.approx_parameters().saturating_add(context).saturating_add(2 * d * d + self.base.action_dim * d)
    }

    pub fn init(&self, device: &Device) -> FlowMatching {
        let b = &self.base;
        let d = b.d_model;
        FlowMatching {
            base: b.init(device),
            context: (self.flow.context_layers > 0).then(|| {
                TransformerEncoderConfig::new(d, b.d_ff, b.heads, self.flow.context_layers).with_dropout(b.dropout).with_norm_first(true).init(device)
            }),
            action_in: LinearConfig::new(b.action_dim, d).init(device),
            time_in: LinearConfig::new(d, d).init(device),
            time_out: LinearConfig::new(d, d).init(device),
        }
    }
}

/// The flow-matching network.
#[derive(Module, Debug)]
pub struct FlowMatching {
    /// Image, text and state encoders, the position embeddings of the H action tokens, the
    /// expert's layers and the velocity head.
    base: SuperTiny,
    context: Option<TransformerEncoder>,
    action_in: Linear,
    time_in: Linear,
    time_out: Linear,
}

impl FlowMatching {
    /// The context tokens `[B, tokens, d_model]` and their padding mask.
    pub fn context(&self, input: SuperTinyInput) -> (Tensor<3>, Tensor<2, Bool>) {
        let (memory, pad) = self.base.memory(input);
        let memory = match &self.context {
            Some(encoder) => encoder.forward(TransformerEncoderInput::new(memory).mask_pad(pad.clone())),
            None => memory,
        };
        (memory, pad)
    }

    /// The velocity `[B, H, action_dim]` at noisy chunks `x_t` `[B, H, action_dim]`, given the
    /// times' sinusoidal embeddings `[B, d_model]` ([`time_embedding`]).
    pub fn velocity(&self, context: Tensor<3>, pad: Tensor<2, Bool>, noisy: Tensor<3>, time: Tensor<2>) -> Tensor<3> {
        let time = self.time_out.forward(silu(self.time_in.forward(time))).unsqueeze_dim::<3>(1);
        let tokens = self.action_in.forward(noisy) + self.base.queries().unsqueeze_dim::<3>(0) + time;
        self.base.decode(tokens, context, pad)
    }
}

/// Each row of `[B, ...]` repeated `times` times in place: `[B * times, ...]`, sample b's copies
/// at rows b * times .. (b + 1) * times (how a sample's context meets its noise draws).
pub fn repeat_rows<const D: usize, K>(tensor: Tensor<D, K>, times: usize) -> Tensor<D, K>
where
    K: burn::tensor::kind::Basic,
{
    if times == 1 {
        return tensor;
    }
    let dims = tensor.dims();
    let mut shape = dims;
    shape[0] = dims[0] * times;
    // [B, ...] -> [B, 1 * rest] -> [B, times * rest] -> [B * times, ...].
    let rest: usize = dims[1..].iter().product();
    tensor.reshape([dims[0], rest]).repeat_dim(1, times).reshape(shape)
}

/// Sinusoidal embeddings of times in [0, 1], `times.len()` rows of `dim` values (sines then
/// cosines over geometric frequencies; the time is scaled by 1000 as in diffusion models).
pub fn time_embedding(times: &[f32], dim: usize) -> Vec<f32> {
    let half = (dim / 2).max(1);
    let mut out = Vec::with_capacity(times.len() * dim);
    for &t in times {
        let row_start = out.len();
        for i in 0..half {
            let frequency = (-(10_000f64.ln()) * i as f64 / half as f64).exp();
            out.push((f64::from(t) * 1000.0 * frequency).sin() as f32);
        }
        for i in 0..half {
            let frequency = (-(10_000f64.ln()) * i as f64 / half as f64).exp();
            out.push((f64::from(t) * 1000.0 * frequency).cos() as f32);
        }
        out.resize(row_start + dim, 0.0);
    }
    out
}

/// A draw from Beta(alpha, 1) by inversion (its CDF is x^alpha); SmolVLA's Beta(1.5, 1.0).
pub fn sample_time(rng: &mut Rng) -> f32 {
    let (alpha, beta) = TIME_BETA;
    debug_assert_eq!(beta, 1.0, "inversion holds for beta = 1");
    // 1 - u is in (0, 1]: t never reaches 0 exactly.
    (1.0 - rng.uniform()).powf(1.0 / alpha) as f32
}

/// The flow-matching regression pair for clean actions `a` and noise `eps` at time `t`:
/// `x_t = t·eps + (1 − t)·a` and the target velocity `eps − a`.
pub fn noisy_and_target(actions: &[f32], noise: &[f32], t: f32) -> (Vec<f32>, Vec<f32>) {
    let noisy = actions.iter().zip(noise).map(|(a, e)| t * e + (1.0 - t) * a).collect();
    let target = actions.iter().zip(noise).map(|(a, e)| e - a).collect();
    (noisy, target)
}

/// Mean squared velocity error over the valid steps: `mask` is `[B, H, 1]` (1 valid, 0 past the
/// episode's end), `prediction` and `target` `[B, H, A]`.
pub fn flow_loss(prediction: Tensor<3>, target: Tensor<3>, mask: Tensor<3>) -> Tensor<1> {
    let action_dim = prediction.dims()[2] as f32;
    let valid = mask.clone().sum().clamp_min(1.0).mul_scalar(action_dim);
    ((prediction - target).powi_scalar(2) * mask).sum().div(valid)
}

/// [`flow_loss`]'s squared error summed over a part of a batch, divided by `valid_values`, the
/// whole batch's count of valid values: the parts' losses add up to the batch's.
pub(crate) fn flow_loss_over(prediction: Tensor<3>, target: Tensor<3>, mask: Tensor<3>, valid_values: f32) -> Tensor<1> {
    ((prediction - target).powi_scalar(2) * mask).sum().div_scalar(valid_values)
}

/// Integrates dx/dt = v(x, t) from t = 1 (`x1`, noise) to t = 0 in `steps` Euler steps:
/// x ← x − v(x, t)/steps at t = 1, 1 − 1/steps, ...
pub fn euler(x1: Vec<f32>, steps: usize, mut field: impl FnMut(&[f32], f32) -> Vec<f32>) -> Vec<f32> {
    let mut x = x1;
    let dt = 1.0 / steps.max(1) as f32;
    for k in 0..steps.max(1) {
        let t = 1.0 - k as f32 * dt;
        let v = field(&x, t);
        for (xi, vi) in x.iter_mut().zip(v) {
            *xi -= dt * vi;
        }
    }
    x
}

/// A noise scale must be finite and within 0-10.
/// How many actions of a `chunk_len`-step chunk a receding horizon may execute: 1 to all of them.
pub fn check_n_action_steps(steps: usize, chunk_len: usize) -> Result<(), String> {
    if (1..=chunk_len).contains(&steps) {
        Ok(())
    } else {
        Err(format!("n-action-steps must be 1-{chunk_len} (the checkpoint's chunk length), got {steps}"))
    }
}

pub fn check_noise_scale(scale: f32) -> Result<(), String> {
    if scale.is_finite() && (0.0..=10.0).contains(&scale) { Ok(()) } else { Err(format!("noise-scale must be within 0-10, got {scale}")) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loss_is_zero_for_the_exact_velocity_and_masked_past_the_end() {
        let device = crate::train::device();
        let actions = [0.5f32, -1.0, 2.0, 0.25];
        let noise = [0.1f32, 0.3, -0.7, 1.2];
        let (_, target) = noisy_and_target(&actions, &noise, 0.4);
        let tensor = |values: Vec<f32>| Tensor::<3>::from_data(TensorData::new(values, [1, 2, 2]), &device);
        let mask = Tensor::<3>::from_data(TensorData::new(vec![1.0f32, 0.0], [1, 2, 1]), &device);
        let exact = flow_loss(tensor(target.clone()), tensor(target.clone()), mask.clone()).into_scalar::<f32>();
        assert_eq!(exact, 0.0);
        // An error only past the episode's end costs nothing; one inside costs its mean square.
        let mut wrong_late = target.clone();
        wrong_late[3] += 5.0;
        assert_eq!(flow_loss(tensor(wrong_late), tensor(target.clone()), mask.clone()).into_scalar::<f32>(), 0.0);
        let mut wrong_early = target.clone();
        wrong_early[0] += 2.0;
        let loss = flow_loss(tensor(wrong_early), tensor(target), mask).into_scalar::<f32>();
        assert!((loss - 4.0 / 2.0).abs() < 1e-6, "{loss}");
    }

    #[test]
    fn euler_recovers_the_endpoint_of_a_linear_field() {
        // x_t = t·eps + (1 − t)·a moves at the constant velocity eps − a: Euler is exact.
        let actions = vec![0.5f32, -1.0, 2.0];
        let noise = vec![1.5f32, 0.25, -0.75];
        let velocity: Vec<f32> = noise.iter().zip(&actions).map(|(e, a)| e - a).collect();
        let end = euler(noise.clone(), 10, |_, _| velocity.clone());
        for (x, a) in end.iter().zip(&actions) {
            assert!((x - a).abs() < 1e-5, "{end:?}");
        }
        // A field that depends on x and t (v = x / t, whose flow is x_t = t·x1) ends near 0.
        let end = euler(vec![1.0], 1000, |x, t| vec![x[0] / t]);
        assert!(end[0].abs() < 1e-6, "{end:?}");
        // Each step sees the time it is at: 1, 0.5 for two steps.
        let mut times = Vec::new();
        euler(vec![0.0], 2, |_, t| {
            times.push(t);
            vec![0.0]
        });
        assert_eq!(times, vec![1.0, 0.5]);
    }

    #[test]
    fn time_samples_follow_beta_one_and_a_half_one() {
        let mut rng = Rng::new(3);
        let n = 200_000;
        let samples: Vec<f64> = (0..n).map(|_| f64::from(sample_time(&mut rng))).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let variance = samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / n as f64;
        let (a, b) = TIME_BETA;
        let expected_mean = a / (a + b);
        let expected_variance = a * b / ((a + b).powi(2) * (a + b + 1.0));
        assert!((mean - expected_mean).abs() < 0.003, "mean {mean} vs {expected_mean}");
        assert!((variance - expected_variance).abs() < 0.002, "variance {variance} vs {expected_variance}");
        assert!(samples.iter().all(|s| *s > 0.0 && *s <= 1.0));
    }

    #[test]
    fn time_embeddings_differ_by_time_and_are_bounded() {
        let rows = time_embedding(&[0.0, 0.5, 1.0], 8);
        assert_eq!(rows.len(), 24);
        assert_ne!(rows[0..8], rows[8..16]);
        assert!(rows.iter().all(|v| v.abs() <= 1.0));
        assert_eq!(&rows[0..8], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn presets_validate_and_a_horizon_shorter_than_the_executed_steps_is_refused() {
        for preset in ["cpu", "gpu"] {
            FlowConfig::preset(preset, 2, 8, 8).unwrap().validate().unwrap();
        }
        let mut config = FlowConfig::cpu(2, 8, 8);
        config.flow.n_action_steps = 51;
        assert!(config.validate().unwrap_err().contains("n-action-steps"));
        let mut config = FlowConfig::cpu(2, 8, 8);
        for draws in [0, MAX_NOISE_DRAWS + 1] {
            config.flow.noise_draws = draws;
            assert!(config.validate().unwrap_err().contains("noise-draws"), "{draws}");
        }
        config.flow.noise_draws = MAX_NOISE_DRAWS;
        config.validate().unwrap();
    }

    #[test]
    fn repeated_rows_keep_each_sample_s_copies_together() {
        let device = crate::train::device();
        let values: Vec<f32> = (0..12).map(|v| v as f32).collect();
        let tensor = Tensor::<3>::from_data(TensorData::new(values, [2, 3, 2]), &device);
        let repeated = repeat_rows(tensor.clone(), 3);
        assert_eq!(repeated.dims(), [6, 3, 2]);
        let rows = repeated.into_data().try_to_vec::<f32>().unwrap();
        for (row, copy) in rows.chunks(6).enumerate() {
            let sample = row / 3;
            let expected: Vec<f32> = (sample * 6..sample * 6 + 6).map(|v| v as f32).collect();
            assert_eq!(copy, expected.as_slice(), "row {row}");
        }
        assert_eq!(repeat_rows(tensor.clone(), 1).into_data(), tensor.into_data());
        let pad = Tensor::<2, Bool>::from_data(TensorData::new(vec![true, false, false, true], [2, 2]), &device);
        let pad = repeat_rows(pad, 2).into_data().try_to_vec::<bool>().unwrap();
        assert_eq!(pad, vec![true, false, true, false, false, true, false, true]);
    }
}
