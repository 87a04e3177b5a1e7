//! `s2s run` settings: TOML, kebab-case, unknown keys rejected. Every key has a default, so
//! the built-in run needs no file. `examples/run.toml` documents each one.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use s2s_policy::Preset;
use s2s_verify::VerifierKind;

use crate::EngineError;

/// Where a run's seeds come from when they are not the expert's (`seeds`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum SeedSource {
    /// One dataset holding the seeds of every task.
    Dataset(PathBuf),
    /// A dataset per task, keyed by the task as `tasks` names it.
    PerTask(std::collections::BTreeMap<String, PathBuf>),
}

impl SeedSource {
    /// The dataset holding `task`'s seeds, if any.
    pub fn for_task(&self, task: &str) -> Option<&std::path::Path> {
        match self {
            SeedSource::Dataset(path) => Some(path),
            SeedSource::PerTask(map) => map.get(task).map(PathBuf::as_path),
        }
    }
}

/// The resolved settings of one run; saved as RUN_DIR/config.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RunConfig {
    /// Tasks trained jointly (built-in names or paths to task.toml files). Default:
    /// ["cylinder-to-box"].
    #[serde(default = "default_tasks")]
    pub tasks: Vec<String>,
    /// Where the 4 seed demonstrations of each task start: `corners` of the start area or
    /// `centres` of its quadrants (see [`crate::seeds`]).
    #[serde(default)]
    pub seed_starts: crate::seeds::SeedPlacement,
    /// Seed demonstrations to start from in place of the scripted expert's: a LeRobotDataset
    /// v3.0 directory whose episodes are of the run's tasks (matched by instruction), or a table
    /// `task = directory` (tasks it leaves out get the expert's). Paths are relative to the
    /// directory `s2s run` starts in. Default: none (the expert records 4 per task at
    /// `seed-starts`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<SeedSource>,
    /// Collector trainings; rollouts follow each but the last. Default 5.
    #[serde(default = "default_iterations")]
    pub iterations: u32,
    /// Rollouts per task per iteration, from random starts in the start area. Default 64.
    #[serde(default = "default_rollouts")]
    pub rollouts_per_iteration: u32,
    /// Where rollouts start: `uniform` in the start area, or `frontier` (a fraction near the
    /// starts D covers, see [`crate::starts`]). Default `uniform`.
    #[serde(default)]
    pub rollout_starts: crate::starts::StartSampling,
    /// With `frontier`, the fraction of rollouts started near D's starts. Default 0.5.
    #[serde(default = "default_frontier_fraction")]
    pub frontier_fraction: f64,
    /// With `frontier`, how far (mm) from a covered start the object may be moved. Default 40.
    #[serde(default = "default_frontier_radius_mm")]
    pub frontier_radius_mm: f64,
    /// Share of rollouts (0-1) whose reach is shifted by a random offset in the table plane until
    /// the gripper closes (see [`s2s_sim::explore`]): exploration beyond the collector's own
    /// reaches, the offset drawn from the rollout's seed alone. Default 0.75 (a saved config
    /// without the key resumes with 0, what it was made with).
    #[serde(default = "default_explore_fraction")]
    pub explore_fraction: f64,
    /// The offsets are uniform in a disc of this radius (mm). Default 40 (a saved config without the key: 50).
    #[serde(default = "default_explore_radius_mm")]
    pub explore_radius_mm: f64,
    /// Control steps over which the offset fades out once the gripper closes. Default 15.
    #[serde(default = "default_explore_fade_steps")]
    pub explore_fade_steps: u32,
    /// Admission threshold: rollouts scoring at least gamma (0-10) join the dataset. Default 6.
    #[serde(default = "default_gamma")]
    pub gamma: f32,
    /// `oracle` (default), `success-only` (every success scores 10), `none` (admit all), `vlm`
    /// (a vision-language model over OpenAI-compatible HTTP, set up in `[vlm]`).
    #[serde(default = "default_verifier")]
    pub verifier: VerifierKind,
    /// Collector preset, `cpu` (default) or `paper`.
    #[serde(default = "default_preset")]
    pub preset: Preset,
    /// Keys of the preset's collector model changed for this run, kebab-case as
    /// `s2s model info --json` names them (`state-input = false`, `dropout = 0.0`). Default: none.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub collector_model: toml::Table,
    /// Optimiser steps per training. Default 800.
    #[serde(default = "default_train_steps")]
    pub train_steps: u64,
    /// Optimiser steps of iteration 0's training (from scratch on the seeds) where it should
    /// differ from `train-steps`, so the first rollouts come from a collector trained as long as
    /// the seeds alone warrant; later iterations train `train-steps`. Default: `train-steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_train_steps: Option<u64>,
    /// Passes over D(i) each training makes at least: a training runs `train-steps` or
    /// ceil(train-epochs x frames / batch-size) steps, whichever is more. 0 (default): always
    /// `train-steps`.
    #[serde(default)]
    pub train_epochs: f64,
    /// Default 16.
    #[serde(default = "default_batch_size")]
    pub batch_size: usize,
    /// Peak AdamW learning rate. Default 1e-3.
    #[serde(default = "default_learning_rate")]
    pub learning_rate: f64,
    /// Start each training from the previous iteration's weights (true) or from scratch.
    /// Default true.
    #[serde(default = "default_true")]
    pub warm_start: bool,
    /// With warm start, the state and action normalisers: `refit` (default) fits them again on
    /// each iteration's D(i); `keep` keeps those of the checkpoint the training starts from
    /// (fitted on D(0), the seeds), so warm weights see the same input and target scales.
    #[serde(default)]
    pub warm_normalizer: WarmNormalizer,
    /// Admitted successes end as long after their success step as the reference seed does
    /// after its own (the rest of the time limit, the collector idling, is dropped). Every
    /// rollout is kept whole in iterations/iter-i/rollouts either way. Default true.
    #[serde(default = "default_true")]
    pub trim_after_success: bool,
    /// Environments stepped at once (one batched forward for all). Default 8.
    #[serde(default = "default_envs")]
    pub envs: usize,
    /// Camera images, pixels square. Default 96.
    #[serde(default = "default_image_size")]
    pub image_size: u32,
    /// Predict a new chunk every this many steps (overlaps are ensembled). Default 10; 1 is
    /// every step, as the paper.
    #[serde(default = "default_query_every")]
    pub query_every: u32,
    /// Temporal-ensembling decay lambda. Default 0.1.
    #[serde(default = "default_lambda")]
    pub lambda: f64,
    /// Fade each new chunk in over the query interval (see [`s2s_policy::TemporalEnsembler`]).
    #[serde(default = "default_fade_in")]
    pub fade_in: bool,
    /// Every random draw derives from this and (iteration, index). Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Evaluate on this many points of each task's grid, evenly spread (default: all 40).
    #[serde(default)]
    pub eval_episodes: Option<u32>,
    /// A Hugging Face T5 directory for the instruction encoder (default: hashed embedding).
    #[serde(default)]
    pub t5: Option<PathBuf>,
    /// The `vlm` verifier's endpoint, model and client settings (used when verifier = "vlm").
    #[serde(default)]
    pub vlm: s2s_verify::VlmConfig,
    /// After the loop, train the collector on the seeds alone, from scratch, for as many steps as
    /// the loop's final collector had in total, and evaluate it (report.json `baseline`).
    /// Default false (it adds one long training to the run).
    #[serde(default)]
    pub compute_matched_baseline: bool,
    /// Last, evaluate iteration 0's and the final collector, the baseline and both target models on the first N of
    /// each task's held-out starts (report.json `held_out`; 0: none). Default 100.
    #[serde(default = "default_held_out_episodes")]
    pub held_out_episodes: u32,
    /// Evaluate every iteration's collector on the held-out starts, not only iteration 0's and
    /// the final one. Default false (each adds about 2 minutes per task on 2 cores).
    #[serde(default)]
    pub held_out_every_iteration: bool,
    /// The `noisy-oracle` verifier's error rates and seed (used when verifier = "noisy-oracle").
    #[serde(default)]
    pub noisy_oracle: s2s_verify::NoisyOracleConfig,
    /// The oracle's grading (used by `oracle` and `noisy-oracle`): the slide-before-lift term.
    #[serde(default)]
    pub oracle: s2s_verify::OracleConfig,
    /// How the `learned` verifier is trained (used when verifier = "learned"): from the seeds'
    /// videos, and from the rollouts of `labelled-data` marked in `labels` when given.
    #[serde(default)]
    pub learned: s2s_verify::LearnedSettings,
    /// The target model trained after the last iteration, on the seeds alone and on the curated
    /// dataset (the paper's Table I).
    #[serde(default)]
    pub target: TargetSettings,
    /// Keys of the target preset's model changed for this run: its SuperTiny part's, named as
    /// for `[collector-model]` (`norm = "group"`, `coord-channels = true`, `chunk-len`), and its
    /// flow-matching settings (`n-action-steps`, `euler-steps`, `context-layers`, `noise-draws`;
    /// the noise scale is `[target] noise-scale`). Default: none. Always saved (empty or not): a
    /// saved config without the table predates the cpu preset's present trunk.
    #[serde(default)]
    pub target_model: toml::Table,
}

/// `[target]`: the flow-matching target model's training after the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct TargetSettings {
    /// Train and evaluate it (true) or stop after the collector loop. Default true.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// `cpu` (default) or `gpu`.
    #[serde(default = "default_target_preset")]
    pub preset: String,
    /// Optimiser steps of each of the two trainings (same steps and seed). Default 3000 (a saved
    /// config always names its steps).
    #[serde(default = "default_target_steps")]
    pub steps: u64,
    /// Passes over its own data each of the two trainings makes at least: a training runs
    /// `steps` or ceil(epochs x frames / batch-size) steps, whichever is more, so the model
    /// trained on a large curated D is not cut short while the one on the 4 seeds (a few
    /// hundred frames) keeps `steps`. Default 10 ("The other two tasks at the built-in
    /// default" in docs/EXPERIMENTS.md); 0 gives both exactly `steps` (a saved config without
    /// the key).
    #[serde(default = "default_target_epochs")]
    pub epochs: f64,
    /// Default 16.
    #[serde(default = "default_batch_size")]
    pub batch_size: usize,
    /// The standard deviation of the noise each chunk's integration starts from when the two
    /// models are evaluated (and stored in their checkpoints): 1 samples as SmolVLA does, 0 (the
    /// default, chosen on the development grid) is deterministic.
    #[serde(default = "default_noise_scale")]
    pub noise_scale: f32,
    /// The decay of the exponential moving average of the weights each training keeps; the
    /// checkpoints hold the average (see `TrainConfig::ema_decay`). Default 0.999 ("The
    /// built-in default with the target's weight average" in docs/EXPERIMENTS.md); 0 keeps the
    /// last step's weights (a saved config without the key).
    #[serde(default = "default_target_ema_decay")]
    pub ema_decay: f64,
}

impl Default for TargetSettings {
    fn default() -> Self {
        TargetSettings {
            enabled: true,
            preset: default_target_preset(),
            steps: default_target_steps(),
            epochs: default_target_epochs(),
            batch_size: default_batch_size(),
            noise_scale: default_noise_scale(),
            ema_decay: default_target_ema_decay(),
        }
    }
}

fn default_noise_scale() -> f32 {
    s2s_policy::flow::DEFAULT_NOISE_SCALE
}

fn default_target_preset() -> String {
    "cpu".into()
}
fn default_target_steps() -> u64 {
    3000
}
fn default_target_epochs() -> f64 {
    10.0
}

fn default_target_ema_decay() -> f64 {
    0.999
}

impl TargetSettings {
    /// The optimiser steps of a target training on `frames` frames (see `epochs`).
    pub fn steps_for(&self, frames: usize) -> u64 {
        steps_with_epochs(self.steps, self.epochs, frames, self.batch_size)
    }
}

/// A training's optimiser steps: `steps`, or ceil(epochs x frames / batch-size) where that is
/// more (the collector's `train-epochs`, the target's `epochs`, `s2s train target --epochs`);
/// at most 1e8, as `steps` itself.
pub fn steps_with_epochs(steps: u64, epochs: f64, frames: usize, batch_size: usize) -> u64 {
    let passes = (epochs * frames as f64 / batch_size.max(1) as f64).ceil();
    steps.max(passes as u64).min(100_000_000)
}

/// That `value`, a number of passes named `name`, is finite and within 0-10000.
pub fn check_epochs(name: &str, value: f64) -> Result<(), String> {
    if value.is_finite() && (0.0..=10_000.0).contains(&value) { Ok(()) } else { Err(format!("{name} must be within 0-10000, got {value}")) }
}

fn default_tasks() -> Vec<String> {
    vec!["cylinder-to-box".into()]
}
fn default_iterations() -> u32 {
    5
}
fn default_rollouts() -> u32 {
    64
}
fn default_gamma() -> f32 {
    6.0
}
fn default_verifier() -> VerifierKind {
    VerifierKind::Oracle
}
fn default_preset() -> Preset {
    Preset::Cpu
}

/// How a warm-started training sets its normalisers (see [`RunConfig::warm_normalizer`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WarmNormalizer {
    #[default]
    Refit,
    Keep,
}
fn default_held_out_episodes() -> u32 {
    100
}
fn default_frontier_fraction() -> f64 {
    0.5
}
fn default_frontier_radius_mm() -> f64 {
    40.0
}
fn default_explore_fraction() -> f64 {
    0.75
}
fn default_explore_radius_mm() -> f64 {
    40.0
}
fn default_explore_fade_steps() -> u32 {
    15
}
fn default_train_steps() -> u64 {
    800
}
fn default_batch_size() -> usize {
    16
}
fn default_learning_rate() -> f64 {
    1e-3
}
fn default_true() -> bool {
    true
}
fn default_envs() -> usize {
    8
}
fn default_image_size() -> u32 {
    96
}
fn default_query_every() -> u32 {
    crate::collector::EnsembleSettings::default().query_every
}
fn default_lambda() -> f64 {
    0.1
}
fn default_fade_in() -> bool {
    crate::collector::EnsembleSettings::default().fade_in
}

impl Default for RunConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

impl RunConfig {
    pub fn from_toml(text: &str, origin: &str) -> Result<RunConfig, EngineError> {
        let config: RunConfig =
            toml::from_str(text).map_err(|error| EngineError::Config(format!("{origin}: {}", s2s_sim::task::one_line_toml(&error, text))))?;
        config.validate().map_err(|error| match error {
            EngineError::Config(message) => EngineError::Config(format!("{origin}: {message}")),
            other => other,
        })?;
        Ok(config)
    }

    /// A run directory's saved config.toml. One written before a setting existed gets the value
    /// that reproduces what that run did: `rollout-starts = "uniform"`, a target `noise-scale`
    /// of 1 (SmolVLA's sampling), no target `epochs` (both trainings exactly `steps`) and no
    /// weight average (`ema-decay = 0`), an oracle without the slide term and the target's
    /// earlier cpu trunk (batch norm, no coordinate channels), whatever today's defaults are.
    pub fn from_saved_toml(text: &str, origin: &str) -> Result<RunConfig, EngineError> {
        let Ok(mut table) = text.parse::<toml::Table>() else { return RunConfig::from_toml(text, origin) };
        table.entry("rollout-starts").or_insert_with(|| toml::Value::String("uniform".into()));
        table.entry("seed-starts").or_insert_with(|| toml::Value::String("corners".into()));
        table.entry("fade-in").or_insert(toml::Value::Boolean(false));
        table.entry("explore-fraction").or_insert(toml::Value::Float(0.0));
        table.entry("explore-radius-mm").or_insert(toml::Value::Float(50.0));
        if !table.contains_key("oracle") {
            let before = s2s_verify::OracleConfig::without_slide();
            table.insert("oracle".into(), toml::Value::try_from(before).expect("the oracle's settings serialise"));
        }
        if !table.contains_key("target") {
            table.insert("target".into(), toml::Value::Table(toml::Table::new()));
        }
        if let Some(toml::Value::Table(target)) = table.get_mut("target") {
            target.entry("noise-scale").or_insert(toml::Value::Float(1.0));
            target.entry("epochs").or_insert(toml::Value::Float(0.0));
            target.entry("ema-decay").or_insert(toml::Value::Float(0.0));
        }
        if !table.contains_key("target-model") {
            let mut before = toml::Table::new();
            before.insert("norm".into(), toml::Value::String("batch".into()));
            before.insert("coord-channels".into(), toml::Value::Boolean(false));
            table.insert("target-model".into(), toml::Value::Table(before));
        }
        RunConfig::from_toml(&toml::to_string(&table).expect("a parsed table serialises"), origin)
    }

    /// The optimiser steps of iteration `iteration`'s collector training on `frames` frames (see
    /// `first-train-steps` and `train-epochs`).
    pub fn train_steps_for(&self, iteration: u32, frames: usize) -> u64 {
        let steps = match (iteration, self.first_train_steps) {
            (0, Some(first)) => first,
            _ => self.train_steps,
        };
        steps_with_epochs(steps, self.train_epochs, frames, self.batch_size)
    }

    /// The target model for data of these sizes: `[target] preset` with `[target-model]`
    /// written over it, and `[target] noise-scale` (the text encoder's width is set by the
    /// caller).
    pub fn target_model(&self, cameras: usize, state_dim: usize, action_dim: usize) -> Result<s2s_policy::flow::FlowConfig, EngineError> {
        let target = &self.target;
        let mut model = s2s_policy::flow::FlowConfig::preset(&target.preset, cameras, state_dim, action_dim).ok_or_else(|| {
            EngineError::Config(format!("target.preset '{}' is not one of {}", target.preset, s2s_policy::flow::FlowConfig::PRESETS))
        })?;
        model.flow.noise_scale = target.noise_scale;
        let flow_keys = toml::Table::try_from(&model.flow).expect("the flow settings serialise");
        let (mut flow, mut base) = (toml::Table::new(), toml::Table::new());
        for (key, value) in &self.target_model {
            if key == "noise-scale" || s2s_policy::settings::FIXED_MODEL_KEYS.contains(&key.as_str()) {
                return Err(EngineError::Config(format!("target-model.{key}: `[target]`, the data or the text encoder decides it")));
            }
            let part = if flow_keys.contains_key(key) { &mut flow } else { &mut base };
            part.insert(key.clone(), value.clone());
        }
        model.base = s2s_policy::settings::with_settings(&model.base, &base, "target-model").map_err(EngineError::Config)?;
        model.flow = s2s_policy::settings::with_settings(&model.flow, &flow, "target-model").map_err(EngineError::Config)?;
        model.validate().map_err(|error| EngineError::Config(format!("target-model: {error}")))?;
        Ok(model)
    }

    /// How the collector's chunks become actions in this run.
    pub fn ensemble(&self) -> crate::collector::EnsembleSettings {
        crate::collector::EnsembleSettings { query_every: self.query_every, lambda: self.lambda, fade_in: self.fade_in }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// The collector's model for data of these sizes: the preset with `[collector-model]`
    /// written over it (the text encoder's width is set by the caller).
    pub fn collector_model(&self, cameras: usize, state_dim: usize, action_dim: usize) -> Result<s2s_policy::SuperTinyConfig, EngineError> {
        let preset = self.preset.config(cameras, state_dim, action_dim);
        if let Some(key) = self.collector_model.keys().find(|key| s2s_policy::settings::FIXED_MODEL_KEYS.contains(&key.as_str())) {
            return Err(EngineError::Config(format!("collector-model.{key}: the data, the text encoder or `preset` decides it")));
        }
        let model = s2s_policy::settings::with_settings(&preset, &self.collector_model, "collector-model").map_err(EngineError::Config)?;
        model.validate().map_err(|error| EngineError::Config(format!("collector-model: {error}")))?;
        Ok(model)
    }

    /// The rollouts' exploration settings (`explore-*` keys).
    pub fn explore(&self) -> s2s_sim::ExploreSettings {
        s2s_sim::ExploreSettings { fraction: self.explore_fraction, radius_m: self.explore_radius_mm / 1000.0, fade_steps: self.explore_fade_steps }
    }

    /// Rejects impossible values with the key's name.
    pub fn validate(&self) -> Result<(), EngineError> {
        let bad = |message: String| Err(EngineError::Config(message));
        if !(0.0..=10.0).contains(&self.gamma) {
            return bad(format!("gamma must be within 0-10, got {}", self.gamma));
        }
        if self.held_out_episodes > 100_000 {
            return bad(format!("held-out-episodes must be at most 100000, got {}", self.held_out_episodes));
        }
        check_epochs("train-epochs", self.train_epochs).map_err(EngineError::Config)?;
        if !(0.0..=1.0).contains(&self.frontier_fraction) {
            return bad(format!("frontier-fraction must be within 0-1, got {}", self.frontier_fraction));
        }
        if !(self.frontier_radius_mm > 0.0 && self.frontier_radius_mm <= 1000.0) {
            return bad(format!("frontier-radius-mm must be within (0, 1000], got {}", self.frontier_radius_mm));
        }
        self.explore().validate().map_err(EngineError::Config)?;
        if self.tasks.is_empty() {
            return bad("tasks must name at least one task".into());
        }
        if self.iterations == 0 {
            return bad("iterations must be at least 1".into());
        }
        if self.rollouts_per_iteration == 0 && self.iterations > 1 {
            return bad("rollouts-per-iteration must be positive".into());
        }
        if self.train_steps == 0 || self.batch_size == 0 || self.envs == 0 || self.query_every == 0 {
            return bad("train-steps, batch-size, envs and query-every must be positive".into());
        }
        if !(self.learning_rate > 0.0 && self.learning_rate <= 1.0) {
            return bad(format!("learning-rate must be in (0, 1], got {}", self.learning_rate));
        }
        if let Some(first) = self.first_train_steps
            && !(1..=100_000_000).contains(&first)
        {
            return bad(format!("first-train-steps must be within 1-100000000, got {first}"));
        }
        if self.iterations > 1000 || self.rollouts_per_iteration > 1_000_000 || self.train_steps > 100_000_000 {
            return bad("iterations (at most 1000), rollouts-per-iteration (1000000) or train-steps (100000000) is too large".into());
        }
        if self.batch_size > 4096 || self.envs > 256 {
            return bad(format!("batch-size must be 1-4096 and envs 1-256, got {} and {}", self.batch_size, self.envs));
        }
        if !(16..=480).contains(&self.image_size) || !self.image_size.is_multiple_of(2) {
            return bad(format!("image-size must be even and 16-480 (the scenes' offscreen buffer is 640x480), got {}", self.image_size));
        }
        if self.eval_episodes == Some(0) {
            return bad("eval-episodes must be at least 1 (leave it out for the whole grid)".into());
        }
        if self.tasks.iter().any(|t| t.trim().is_empty()) {
            return bad("tasks must not hold an empty name".into());
        }
        if let Some((i, task)) = self.tasks.iter().enumerate().find(|(i, t)| self.tasks[..*i].contains(t)) {
            return bad(format!(
                "tasks lists '{task}' twice (at positions {} and {})",
                self.tasks.iter().position(|t| t == task).unwrap_or(0) + 1,
                i + 1
            ));
        }
        if let Some(SeedSource::PerTask(map)) = &self.seeds
            && let Some(task) = map.keys().find(|task| !self.tasks.contains(task))
        {
            return bad(format!("seeds names task '{task}', which tasks does not list"));
        }
        if self.verifier == VerifierKind::Vlm {
            self.vlm.validate().map_err(EngineError::Config)?;
        }
        self.noisy_oracle.validate().map_err(EngineError::Config)?;
        self.learned.validate().map_err(EngineError::Config)?;
        self.oracle.validate().map_err(EngineError::Config)?;
        let model = self.collector_model(1, 1, 1)?;
        let target = &self.target;
        if !(1..=100_000_000).contains(&target.steps) || !(1..=4096).contains(&target.batch_size) {
            return bad(format!("target.steps must be 1-100000000 and target.batch-size 1-4096, got {} and {}", target.steps, target.batch_size));
        }
        check_epochs("target.epochs", target.epochs).map_err(EngineError::Config)?;
        s2s_policy::flow::check_noise_scale(target.noise_scale).map_err(|error| EngineError::Config(format!("target.{error}")))?;
        if !(target.ema_decay.is_finite() && (0.0..1.0).contains(&target.ema_decay)) {
            return bad(format!("target.ema-decay must be in [0, 1) (0: no average), got {:?}", target.ema_decay));
        }
        self.target_model(1, 1, 1)?;
        self.ensemble().validate(model.chunk_len).map_err(EngineError::Config)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_and_bad_values_are_named() {
        let config = RunConfig::default();
        assert_eq!(config.tasks, ["cylinder-to-box"]);
        assert_eq!(RunConfig::from_toml(&config.to_toml(), "x").unwrap(), config);
        let unknown = RunConfig::from_toml("gama = 5", "run.toml").unwrap_err().to_string();
        assert!(unknown.contains("gama"), "{unknown}");
        let gamma = RunConfig::from_toml("gamma = 11.0", "run.toml").unwrap_err().to_string();
        assert!(gamma.contains("gamma"), "{gamma}");
        assert!(RunConfig::from_toml("rollouts-per-iteration = 0", "run.toml").is_err());
        assert!(RunConfig::from_toml("verifier = \"vibes\"", "run.toml").is_err());
        let vlm = RunConfig::from_toml("verifier = \"vlm\"\n[vlm]\nendpoint = \"http://gpu-box:8000/v1\"\nframes = 6", "run.toml").unwrap();
        assert_eq!((vlm.vlm.endpoint.as_str(), vlm.vlm.frames), ("http://gpu-box:8000/v1", 6));
        assert_eq!(RunConfig::from_toml(&vlm.to_toml(), "x").unwrap(), vlm);
        // A run's own collector model: the preset with its keys written over, saved and read back.
        let no_state = RunConfig::from_toml("[collector-model]\nstate-input = false", "run.toml").unwrap();
        assert_eq!(RunConfig::from_toml(&no_state.to_toml(), "x").unwrap(), no_state);
        let model = no_state.collector_model(2, 8, 8).unwrap();
        assert_eq!(model, s2s_policy::SuperTinyConfig { state_input: false, ..s2s_policy::SuperTinyConfig::cpu(2, 8, 8) });
        assert!(!config.to_toml().contains("collector-model"), "a run without the table saves none");
        // The target model's: SuperTiny keys go to its trunk and expert, flow keys to the flow
        // settings; `[target] noise-scale` is kept.
        let target = RunConfig::from_toml("[target]\nnoise-scale = 0.5\n[target-model]\nnorm = \"batch\"\neuler-steps = 4", "run.toml").unwrap();
        assert_eq!(RunConfig::from_toml(&target.to_toml(), "x").unwrap(), target);
        let mut expected = s2s_policy::flow::FlowConfig::cpu(2, 8, 8);
        expected.base.norm = s2s_policy::NormKind::Batch;
        (expected.flow.euler_steps, expected.flow.noise_scale) = (4, 0.5);
        assert_eq!(target.target_model(2, 8, 8).unwrap(), expected);
        // The preset is the collector's trunk with the target's horizon and expert.
        let preset = config.target_model(2, 8, 8).unwrap();
        assert_eq!(preset.base, s2s_policy::SuperTinyConfig { chunk_len: 50, decoder_layers: 2, ..s2s_policy::SuperTinyConfig::cpu(2, 8, 8) });
        assert!(config.to_toml().contains("[target-model]"), "saved even when empty: its absence marks an older run");
        let typo = RunConfig::from_toml("[vlm]\nendpiont = \"x\"", "run.toml").unwrap_err().to_string();
        assert!(typo.contains("endpiont"), "{typo}");
        assert!(RunConfig::from_toml("verifier = \"vlm\"\n[vlm]\nendpoint = \"gpu-box\"", "run.toml").is_err());
        for (text, key) in [
            ("rollout-starts = \"edges\"", "line 1: unknown variant `edges`, expected `uniform` or `frontier`"),
            ("frontier-fraction = 1.5", "frontier-fraction"),
            ("frontier-radius-mm = 0.0", "frontier-radius-mm"),
            ("explore-fraction = 1.1", "explore-fraction"),
            ("explore-radius-mm = -5.0", "explore-radius-mm"),
            ("explore-fade-steps = 100000", "explore-fade-steps"),
            ("train-epochs = -1.0", "train-epochs"),
            ("train-epochs = nan", "train-epochs"),
            ("[target]\nnoise-scale = -1.0", "noise-scale"),
            ("[target]\nepochs = -2.0", "target.epochs must be within 0-10000, got -2"),
            ("[target]\nepochs = inf", "target.epochs"),
            ("verifier = \"noisy-oracle\"\n[noisy-oracle]\nfalse-negative-rate = 2.0", "noisy-oracle.false-negative-rate"),
            ("[oracle]\nslide-penalty-per-mm = -0.5", "oracle.slide-penalty-per-mm"),
            ("[oracle]\nslide-tolerance-mm = inf", "oracle.slide-tolerance-mm"),
            ("[oracle]\nslide-penalty = 0.5", "unknown field `slide-penalty`"),
            ("[collector-model]\nstate-inputs = false", "collector-model.state-inputs: no such setting (known: "),
            ("[collector-model]\nstate-input = \"no\"", "collector-model.state-input: "),
            ("[collector-model]\ncameras = 3", "collector-model.cameras: the data"),
            ("[collector-model]\nd-model = 0", "collector-model: d-model"),
            ("[target-model]\nnorms = \"group\"", "target-model.norms: no such setting"),
            ("[target-model]\nnoise-scale = 1.0", "target-model.noise-scale: `[target]`"),
            ("[target-model]\ncameras = 1", "target-model.cameras: "),
            ("[target-model]\neuler-steps = 0", "target-model: flow settings out of range"),
            ("[target-model]\nnoise-draws = 0", "target-model: flow settings out of range: noise-draws 0 (1-64)"),
            ("[target]\nema-decay = 1.0", "target.ema-decay must be in [0, 1) (0: no average), got 1"),
            ("[target]\nema-decay = -0.5", "target.ema-decay must be in [0, 1)"),
            ("[target-model]\nn-action-steps = 11\nchunk-len = 10", "n-action-steps 11 (1-10, the horizon)"),
            ("[target]\npreset = \"tiny\"", "target.preset 'tiny' is not one of"),
        ] {
            let error = RunConfig::from_toml(text, "run.toml").unwrap_err().to_string();
            assert!(error.contains(key), "{text}: {error}");
        }
    }

    #[test]
    fn train_epochs_raise_the_steps_as_the_data_grows() {
        let mut config = RunConfig::default();
        assert_eq!(config.train_steps_for(1, 100_000), 800, "0 epochs: always train-steps");
        config.train_epochs = 10.0;
        // The 4 seeds (579 frames): 10 x 579 / 16 = 362 steps, fewer than train-steps.
        assert_eq!(config.train_steps_for(0, 579), 800);
        // 44 episodes (6396 frames): 3997.5, rounded up.
        assert_eq!(config.train_steps_for(1, 6396), 3998);
        config.batch_size = 32;
        assert_eq!(config.train_steps_for(1, 6396), 1999);
        config.train_epochs = 10_000.0;
        assert_eq!(config.train_steps_for(1, usize::MAX), 100_000_000, "capped as train-steps is");
    }

    #[test]
    fn target_epochs_lengthen_only_the_training_on_more_data() {
        let mut target = TargetSettings::default();
        assert_eq!((target.steps, target.epochs), (3000, 10.0));
        // The 4 seeds (579 frames): 362 steps' worth, so `steps`.
        assert_eq!(target.steps_for(579), 3000);
        // A curated D of 64 episodes (8877 frames): 10 x 8877 / 16 = 5548.1, rounded up.
        assert_eq!(target.steps_for(8877), 5549);
        target.epochs = 0.0;
        assert_eq!(target.steps_for(8877), 3000, "0 epochs: always `steps`");
        target.epochs = 10_000.0;
        assert_eq!(target.steps_for(usize::MAX), 100_000_000, "capped as `steps` is");
    }

    #[test]
    fn first_train_steps_apply_to_iteration_zero_only() {
        let config = RunConfig::from_toml("first-train-steps = 4000\n", "test").expect("valid");
        assert_eq!(config.train_steps_for(0, 579), 4000);
        assert_eq!(config.train_steps_for(1, 579), 800);
        assert!(config.to_toml().contains("first-train-steps = 4000"), "saved with the run");
        assert!(!RunConfig::default().to_toml().contains("first-train-steps"), "absent unless set");
        let error = RunConfig::from_toml("first-train-steps = 0\n", "test").expect_err("zero steps");
        assert!(error.to_string().contains("first-train-steps"), "{error}");
    }

    #[test]
    fn a_config_saved_before_a_setting_existed_keeps_what_that_run_did() {
        let mut legacy: toml::Table = RunConfig::default().to_toml().parse().unwrap();
        legacy.remove("rollout-starts");
        legacy.remove("seed-starts");
        legacy.remove("fade-in");
        legacy.remove("explore-fraction");
        legacy.remove("explore-radius-mm");
        legacy.remove("oracle");
        legacy.get_mut("target").and_then(toml::Value::as_table_mut).unwrap().remove("noise-scale");
        legacy.get_mut("target").and_then(toml::Value::as_table_mut).unwrap().remove("epochs");
        legacy.get_mut("target").and_then(toml::Value::as_table_mut).unwrap().remove("ema-decay");
        legacy.remove("target-model");
        let saved = RunConfig::from_saved_toml(&toml::to_string(&legacy).unwrap(), "config.toml").unwrap();
        assert_eq!(saved.rollout_starts, crate::starts::StartSampling::Uniform);
        assert_eq!(saved.seed_starts, crate::seeds::SeedPlacement::Corners);
        assert!(!saved.fade_in);
        assert_eq!((saved.explore_fraction, saved.explore_radius_mm), (0.0, 50.0), "a config saved without the keys explores not at all");
        assert_eq!(saved.target.noise_scale, 1.0);
        assert_eq!(saved.target.epochs, 0.0, "a config saved without the key trains both targets exactly `steps`");
        assert_eq!(saved.target.ema_decay, 0.0, "the last step's weights before the setting existed");
        assert_eq!(saved.oracle, s2s_verify::OracleConfig::without_slide());
        let trunk = saved.target_model(2, 8, 8).unwrap().base;
        assert_eq!((trunk.norm, trunk.coord_channels), (s2s_policy::NormKind::Batch, false), "the target's earlier trunk");
        // A config that names them keeps its values.
        let current = RunConfig::from_saved_toml(&RunConfig::default().to_toml(), "config.toml").unwrap();
        assert_eq!(current, RunConfig::default());
        // Garbage is still named as such.
        assert!(RunConfig::from_saved_toml("gamma = ", "config.toml").unwrap_err().to_string().contains("config.toml"));
    }

    #[test]
    fn the_documented_example_is_the_default() {
        let text = include_str!("../../../examples/run.toml");
        assert_eq!(RunConfig::from_toml(text, "examples/run.toml").unwrap(), RunConfig::default());
    }
}
