//! The evaluation stage: the iteration's collector on every task's grid.

use std::time::Instant;

use s2s_policy::CollectorPolicy;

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
    let started = Instant::now();
    let total = tasks.iter().map(|t| config.eval_episodes.map_or(t.sim.task.evaluation_grid().len(), |n| n as usize) as u64).sum();
    events(Event::Stage { iteration, stage: "eval", total });
    let mut done = 0;
    let mut rates = Vec::new();
    for task in tasks {
        let result = evaluate(policy, &task.sim, config.envs, threads, settings, config.eval_episodes, |_| {
            done += 1;
            events(Event::Progress { done });
            if done == 1 {
                debug_pause("eval");
            }
        })?;
        rates.push((task.sim.task.name().to_string(), result.success_rate));
    }
    write_json(&dir.eval(iteration), &rates)?;
    let secs = started.elapsed().as_secs_f64();
    let summary = rates.iter().map(|(t, r)| format!("{t} {:.1}%", r * 100.0)).collect::<Vec<_>>().join(", ");
    events(Event::StageDone { iteration, stage: "eval", secs, summary });
    Ok((rates, secs))
}
