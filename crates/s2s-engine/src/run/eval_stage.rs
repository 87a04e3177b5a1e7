//! The evaluation stage: the iteration's collector on every task's grid; and the grid
//! evaluation every stage uses.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use s2s_policy::{CollectorPolicy, Policy};
use s2s_sim::SimModel;

use super::{Event, RunDir, TaskContext, debug_pause, write_json};
use crate::EngineError;
use crate::collector::EnsembleSettings;
use crate::config::RunConfig;
use crate::evaluation::evaluate;

/// Evaluates `policy` on every task's grid and records eval.json; returns the success rate per
/// task and the seconds it took.
#[expect(clippy::too_many_arguments, reason = "one stage's inputs; a struct would only rename them")]
pub(super) fn eval_stage(
    dir: &RunDir,
    config: &RunConfig,
    iteration: u32,
    tasks: &[TaskContext],
    policy: &CollectorPolicy,
    settings: EnsembleSettings,
    threads: usize,
    events: &mut dyn FnMut(Event),
) -> Result<(Vec<(String, f64)>, f64), EngineError> {
    let sims: Vec<Arc<SimModel>> = tasks.iter().map(|t| t.sim.clone()).collect();
    let started = Instant::now();
    let rates = evaluate_grids(policy, &sims, config, threads, settings, iteration, "eval", &dir.eval(iteration), Some("eval"), events)?;
    Ok((rates, started.elapsed().as_secs_f64()))
}

/// `policy` on every task's grid (`eval-episodes` points each), announced as `stage` of
/// `iteration` with a progress event per episode, written to `path`; returns (task, success
/// rate) pairs. `pause` names the debug pause taken after the first episode (the SIGKILL test).
#[expect(clippy::too_many_arguments, reason = "one evaluation's inputs; a struct would only rename them")]
pub(super) fn evaluate_grids(
    policy: &dyn Policy,
    sims: &[Arc<SimModel>],
    config: &RunConfig,
    threads: usize,
    settings: EnsembleSettings,
    iteration: u32,
    stage: &str,
    path: &Path,
    pause: Option<&str>,
    events: &mut dyn FnMut(Event),
) -> Result<Vec<(String, f64)>, EngineError> {
    let started = Instant::now();
    let total = sims.iter().map(|sim| config.eval_episodes.map_or(sim.task.evaluation_grid().len(), |n| n as usize) as u64).sum();
    events(Event::Stage { iteration, stage, total });
    let mut done = 0;
    let mut rates = Vec::new();
    for sim in sims {
        let result = evaluate(policy, sim, config.envs, threads, settings, config.eval_episodes, |_| {
            done += 1;
            events(Event::Progress { done });
            if let (1, Some(name)) = (done, pause) {
                debug_pause(name);
            }
        })?;
        rates.push((sim.task.name().to_string(), result.success_rate));
    }
    write_json(path, &rates)?;
    let summary = rates.iter().map(|(t, r)| format!("{t} {:.1}%", r * 100.0)).collect::<Vec<_>>().join(", ");
    events(Event::StageDone { iteration, stage, secs: started.elapsed().as_secs_f64(), summary });
    Ok(rates)
}
