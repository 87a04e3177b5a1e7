//! The compute-matched baseline, after the loop (`compute-matched-baseline = true`): the
//! collector trained from scratch on the seeds alone for as many optimiser steps as the loop's
//! final collector had in total (every iteration's steps with warm start, one training's
//! without), then evaluated on every task's grid. Without it a gain of the loop could be "more
//! training", not "more data".

use std::time::Instant;

use s2s_data::{DatasetFeatures, Origin};
use s2s_policy::{CollectorPolicy, EpisodeCache, TextEncoder, TrainConfig, TrainingSet, train};
use s2s_sim::Rng;
use serde::{Deserialize, Serialize};

use super::{Event, RunDir, TaskContext, read_json};
use crate::EngineError;
use crate::collector::EnsembleSettings;
use crate::config::RunConfig;

/// One task's row: the baseline's grid success and the steps it trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineRow {
    pub task: String,
    pub steps: u64,
    pub success_rate: f64,
}

/// The optimiser steps the loop's final collector had in total: every iteration's with warm
/// start, the last one's without. Read from the checkpoints, since with `train-epochs` they
/// depend on D's size; an iteration whose checkpoint cannot be read counts `train-steps`.
pub(crate) fn matched_steps(dir: &RunDir, config: &RunConfig) -> u64 {
    let steps = |iteration: u32| {
        read_json::<s2s_policy::CheckpointMeta>(&dir.checkpoint(iteration).join("checkpoint.json"))
            .map_or(config.train_steps, |meta| meta.training.steps.min(100_000_000))
    };
    let last = config.iterations.saturating_sub(1);
    if config.warm_start { (0..=last).map(steps).fold(0u64, u64::saturating_add) } else { steps(last) }
}

/// Trains (or, resumed, reuses) the baseline in RUN_DIR/baseline and evaluates it.
#[expect(clippy::too_many_arguments, reason = "the run's parts a stage reads, as the other stages take them")]
pub(super) fn baseline_stage(
    dir: &RunDir,
    config: &RunConfig,
    tasks: &[TaskContext],
    features: &DatasetFeatures,
    text_encoder: &TextEncoder,
    threads: usize,
    settings: EnsembleSettings,
    cache: &mut EpisodeCache,
    events: &mut dyn FnMut(Event),
) -> Result<Vec<BaselineRow>, EngineError> {
    let root = dir.root.join("baseline");
    let checkpoint_dir = root.join("checkpoint");
    let steps = matched_steps(dir, config);
    let stage = "baseline (seeds only, compute-matched)";
    if !checkpoint_dir.join("checkpoint.json").is_file() {
        let started = Instant::now();
        let seeds_only = |meta: &s2s_data::EpisodeMeta| meta.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed);
        let set = TrainingSet::load_cached(&[dir.dataset().as_path()], seeds_only, cache, |_, _| {})?;
        let mut model = config.collector_model(features.cameras.len(), features.state_names.len(), features.action_names.len())?;
        model.text_dim = text_encoder.dim();
        let train_config = TrainConfig {
            steps,
            batch_size: config.batch_size,
            learning_rate: config.learning_rate,
            seed: Rng::derive(&[config.seed, 0xBA5E]),
            ..TrainConfig::default()
        };
        events(Event::Stage { iteration: config.iterations, stage, total: steps });
        let checkpoint = train(&set, &model, text_encoder, &train_config, None, |p| events(Event::Progress { done: p.step + 1 }))?;
        checkpoint.save(&checkpoint_dir)?;
        events(Event::StageDone {
            iteration: config.iterations,
            stage,
            secs: started.elapsed().as_secs_f64(),
            summary: format!("{} episodes, {steps} steps, final loss {:.4}", set.episodes.len(), checkpoint.meta.training.final_loss),
        });
    }
    let eval_path = root.join("eval.json");
    let rates: Vec<(String, f64)> = match read_json(&eval_path) {
        Some(rates) => rates,
        None => {
            let policy = CollectorPolicy::load(&checkpoint_dir)?;
            let sims: Vec<_> = tasks.iter().map(|t| t.sim.clone()).collect();
            let eval_stage = format!("{stage} eval");
            super::eval_stage::evaluate_grids(&policy, &sims, config, threads, settings, config.iterations, &eval_stage, &eval_path, None, events)?
        }
    };
    Ok(rates.into_iter().map(|(task, success_rate)| BaselineRow { task, steps, success_rate }).collect())
}
