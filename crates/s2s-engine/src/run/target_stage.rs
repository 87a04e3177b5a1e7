//! The target stage, after the last iteration: the flow-matching target model trained twice
//! with the same steps and seed, on the seeds alone and on the curated dataset, and both
//! evaluated on every task's grid (the paper's Table I).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use s2s_data::{DatasetFeatures, Origin};
use s2s_policy::{EpisodeCache, FlowCheckpoint, TargetPolicy, TextEncoder, TrainConfig, TrainingSet, train_target};
use s2s_sim::{Rng, SimModel};
use serde::{Deserialize, Serialize};

use super::background::Background;
use super::{Event, RunDir, TaskContext, debug_pause, read_json};
use crate::EngineError;
use crate::collector::EnsembleSettings;
use crate::config::RunConfig;

/// One task's Table I row: the target's grid success trained on each dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetRow {
    pub task: String,
    pub seeds_only: f64,
    pub curated: f64,
    /// The optimiser steps each training made (`[target] epochs` makes them depend on the
    /// data); 0 in a report written before they were recorded.
    #[serde(default)]
    pub seeds_only_steps: u64,
    #[serde(default)]
    pub curated_steps: u64,
}

/// Whether an episode of D belongs to a training's data.
type Keep = fn(&s2s_data::EpisodeMeta) -> bool;

/// The two trainings: their directory name under RUN_DIR/target and their data.
static VARIANTS: [(&str, Keep); 2] =
    [("seeds-only", |meta| meta.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed)), ("curated", |_| true)];

/// Trains (or, resumed, reuses) both target models and evaluates them; returns the rows.
#[expect(clippy::too_many_arguments, reason = "the run's parts a stage reads, as the other stages take them")]
pub(super) fn target_stage(
    dir: &RunDir,
    config: &RunConfig,
    tasks: &[TaskContext],
    features: &DatasetFeatures,
    text_encoder: &TextEncoder,
    threads: usize,
    cache: &mut EpisodeCache,
    background: &mut Background,
    events: &mut dyn FnMut(Event),
) -> Result<Vec<TargetRow>, EngineError> {
    let sims: Vec<Arc<SimModel>> = tasks.iter().map(|t| t.sim.clone()).collect();
    let dataset = dir.dataset();
    let mut rates: Vec<Vec<(String, f64)>> = Vec::new();
    let mut steps = Vec::new();
    for (name, _) in &VARIANTS {
        // A training started in the background ends here (its checkpoint is then reused).
        background.finish(name, events)?;
        let variant = variant(dir, name, &dataset).expect("a variant's own name");
        rates.push(train_and_evaluate_target(&variant, config, &sims, features, text_encoder, threads, cache, events)?);
        steps.push(
            read_json::<s2s_policy::CheckpointMeta>(&variant.root.join("checkpoint").join("checkpoint.json"))
                .map_or(0, |meta| meta.training.steps.min(100_000_000)),
        );
    }
    Ok(rates[0]
        .iter()
        .map(|(task, seeds_only)| TargetRow {
            task: task.clone(),
            seeds_only: *seeds_only,
            curated: rates[1].iter().find(|(t, _)| t == task).map_or(0.0, |(_, r)| *r),
            seeds_only_steps: steps[0],
            curated_steps: steps[1],
        })
        .collect())
}

/// One training of the target model: where it goes and on what data.
pub(crate) struct TargetVariant<'a> {
    /// Holds `checkpoint/` and `eval.json`.
    pub root: PathBuf,
    /// For progress lines (`target NAME`).
    pub name: &'a str,
    pub datasets: Vec<&'a Path>,
    pub keep: &'a dyn Fn(&s2s_data::EpisodeMeta) -> bool,
}

/// The variant `name` of a run's target trainings, or None.
pub(super) fn variant<'a>(dir: &RunDir, name: &str, dataset: &'a Path) -> Option<TargetVariant<'a>> {
    let (name, keep) = VARIANTS.iter().find(|(n, _)| *n == name)?;
    Some(TargetVariant { root: dir.root.join("target").join(name), name, datasets: vec![dataset], keep })
}

/// Trains the target model of `config.target` on a variant's data (the same seed for every
/// variant: the data is the only difference) and evaluates it on every task's grid; a rerun
/// reuses the checkpoint and the rates already written. Returns (task, success rate) pairs.
/// The run calls it in its own process, or a background worker ([`super::background`]) does:
/// the same computation.
#[expect(clippy::too_many_arguments, reason = "the run's parts a stage reads, as the other stages take them")]
pub(crate) fn train_and_evaluate_target(
    variant: &TargetVariant,
    config: &RunConfig,
    sims: &[Arc<SimModel>],
    features: &DatasetFeatures,
    text_encoder: &TextEncoder,
    threads: usize,
    cache: &mut EpisodeCache,
    events: &mut dyn FnMut(Event),
) -> Result<Vec<(String, f64)>, EngineError> {
    let settings = &config.target;
    let checkpoint_dir = variant.root.join("checkpoint");
    let stage = format!("target {}", variant.name);
    if checkpoint_dir.join("checkpoint.json").is_file() {
        // Reused only if it is what the config asks for (a hand-edited config.toml may not be).
        FlowCheckpoint::check(&checkpoint_dir, &settings.preset)?;
    } else {
        let started = Instant::now();
        let set = TrainingSet::load_cached(&variant.datasets, variant.keep, cache, |_, _| {})?;
        let mut model = config.target_model(features.cameras.len(), features.state_names.len(), features.action_names.len())?;
        model.base.text_dim = text_encoder.dim();
        let steps = settings.steps_for(set.frames());
        let train_config = TrainConfig {
            steps,
            batch_size: settings.batch_size,
            learning_rate: config.learning_rate,
            seed: Rng::derive(&[config.seed, 0x7A26E7]),
            ema_decay: settings.ema_decay,
            ..TrainConfig::default()
        };
        events(Event::Stage { iteration: config.iterations, stage: &stage, total: steps });
        let checkpoint: FlowCheckpoint = train_target(&set, &model, text_encoder, &train_config, |p| {
            events(Event::Progress { done: p.step + 1 });
            if variant.name == "curated" && p.step + 1 == steps / 2 {
                debug_pause("target");
            }
        })?;
        checkpoint.save(&checkpoint_dir)?;
        events(Event::StageDone {
            iteration: config.iterations,
            stage: &stage,
            secs: started.elapsed().as_secs_f64(),
            summary: format!("{} episodes, {steps} steps, final loss {:.4}", set.episodes.len(), checkpoint.meta.training.final_loss),
        });
    }
    let eval_path = variant.root.join("eval.json");
    if let Some(rates) = read_json(&eval_path) {
        return Ok(rates);
    }
    let mut policy = TargetPolicy::load(&checkpoint_dir)?;
    // The config's noise scale, also for a checkpoint trained before the setting existed.
    policy.set_noise_scale(settings.noise_scale)?;
    // Receding horizon: the ensembling settings do not apply to the target.
    let eval_stage = format!("{stage} eval");
    super::eval_stage::evaluate_grids(
        &policy,
        sims,
        config,
        threads,
        EnsembleSettings::default(),
        config.iterations,
        &eval_stage,
        &eval_path,
        None,
        events,
    )
}
