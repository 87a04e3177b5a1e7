//! The held-out evaluation, last (`held-out-episodes`, default 100): iteration 0's collector
//! (the seeds alone), every later one with `held-out-every-iteration`, the final collector, the
//! compute-matched baseline and both target models, each on the first N of every task's
//! held-out starts, which no rollout, training or choice of settings used. The grid figures
//! stay the development set's.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use s2s_policy::{CollectorPolicy, Policy, TargetPolicy};
use s2s_sim::SimModel;
use serde::{Deserialize, Serialize};

use super::{Event, RunDir, TaskContext, read_json, write_json};
use crate::EngineError;
use crate::collector::EnsembleSettings;
use crate::config::RunConfig;
use crate::evaluation::{EvalSet, evaluate_on};

/// One model's held-out result on one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldOutRow {
    /// `collector` (the loop's final one), `collector iteration i`, `baseline`, `target seeds-only` or `target curated`.
    pub model: String,
    pub task: String,
    pub successes: u64,
    pub episodes: u64,
}

/// The held-out model name of iteration `i`'s collector: `collector` for the final one,
/// `collector iteration i` for the others.
pub fn collector_model(i: u32, last: u32) -> String {
    if i == last { "collector".to_string() } else { format!("collector iteration {i}") }
}

/// The iteration of a held-out row's collector, `None` for another model.
pub fn collector_iteration(model: &str, last: u32) -> Option<u32> {
    if model == "collector" {
        return Some(last);
    }
    model.strip_prefix("collector iteration ")?.parse().ok()
}

/// Evaluates (or, resumed, reads) every model the run has on the held-out starts; with
/// `targets` false, every model but the target models (which may still train or be evaluated
/// in the background).
pub(super) fn held_out_stage(
    dir: &RunDir,
    config: &RunConfig,
    tasks: &[TaskContext],
    threads: usize,
    settings: EnsembleSettings,
    targets: bool,
    events: &mut dyn FnMut(Event),
) -> Result<Vec<HeldOutRow>, EngineError> {
    let n = config.held_out_episodes;
    if n == 0 {
        return Ok(Vec::new());
    }
    let last = config.iterations.saturating_sub(1);
    // The collectors: iteration 0's (trained on the seeds alone), every one between with
    // `held-out-every-iteration`, and the final one.
    let mut models: Vec<(String, PathBuf)> =
        (0..last).filter(|&i| i == 0 || config.held_out_every_iteration).map(|i| (collector_model(i, last), dir.checkpoint(i))).collect();
    models.push((collector_model(last, last), dir.checkpoint(last)));
    for (name, root) in [
        ("baseline", dir.root.join("baseline")),
        ("target seeds-only", dir.root.join("target/seeds-only")),
        ("target curated", dir.root.join("target/curated")),
    ] {
        if root.join("checkpoint/checkpoint.json").is_file() && (targets || !name.starts_with("target")) {
            models.push((name.to_string(), root.join("checkpoint")));
        }
    }
    let sims: Vec<Arc<SimModel>> = tasks.iter().map(|t| t.sim.clone()).collect();
    let mut rows = Vec::new();
    for (model, checkpoint) in models {
        rows.extend(held_out_model(&model, &checkpoint, config, &sims, threads, settings, events)?);
    }
    Ok(rows)
}

/// The file a model's held-out result is kept in, beside its checkpoint directory. Results on
/// the stream the held-out set had before it was re-keyed stay in `held-out.json`, unread.
pub(crate) const HELD_OUT_FILE: &str = "held-out-sealed.json";

/// Where a model's held-out result is kept: beside its checkpoint directory.
pub(crate) fn held_out_path(checkpoint: &Path) -> PathBuf {
    checkpoint.parent().map_or_else(|| PathBuf::from(HELD_OUT_FILE), |p| p.join(HELD_OUT_FILE))
}

/// Evaluates (or, done before, reads) the model `model` of `checkpoint` on the held-out starts
/// of every task, and records the rows beside the checkpoint.
pub(crate) fn held_out_model(
    model: &str,
    checkpoint: &Path,
    config: &RunConfig,
    sims: &[Arc<SimModel>],
    threads: usize,
    settings: EnsembleSettings,
    events: &mut dyn FnMut(Event),
) -> Result<Vec<HeldOutRow>, EngineError> {
    let n = config.held_out_episodes;
    let path = held_out_path(checkpoint);
    if let Some(saved) = read_json::<Vec<HeldOutRow>>(&path) {
        return Ok(saved);
    }
    let started = Instant::now();
    let policy: Box<dyn Policy> = if model.starts_with("target") {
        let mut target = TargetPolicy::load(checkpoint)?;
        target.set_noise_scale(config.target.noise_scale)?;
        Box::new(target)
    } else {
        Box::new(CollectorPolicy::load(checkpoint)?)
    };
    let stage = format!("held-out {model}");
    events(Event::Stage { iteration: config.iterations, stage: &stage, total: u64::from(n) * sims.len() as u64 });
    let mut done = 0;
    let mut these = Vec::new();
    for sim in sims {
        let result = evaluate_on(policy.as_ref(), sim, config.envs, threads, settings, EvalSet::HeldOut(n), |_| {
            done += 1;
            events(Event::Progress { done });
        })?;
        let successes = result.episodes.iter().filter(|e| e.success).count() as u64;
        these.push(HeldOutRow { model: model.to_string(), task: sim.task.name().to_string(), successes, episodes: u64::from(n) });
    }
    write_json(&path, &these)?;
    let summary = these.iter().map(|r| format!("{} {}/{}", r.task, r.successes, r.episodes)).collect::<Vec<_>>().join(", ");
    events(Event::StageDone { iteration: config.iterations, stage: &stage, secs: started.elapsed().as_secs_f64(), summary });
    Ok(these)
}
