//! A collector's success on a task's fixed evaluation grid.

use std::sync::Arc;
use std::time::Instant;

use s2s_data::{Origin, Provenance};
use s2s_policy::Policy;
use s2s_sim::{EnvPool, EpisodeRequest, PoolConfig, Rng, SimModel, for_each_episode};

use crate::collector::{EnsembleSettings, PolicyController};

/// How one evaluation episode ended (its frames are not kept: `evaluate`'s callback sees them).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalEpisode {
    pub start_xy_m: [f64; 2],
    pub success: bool,
    pub steps: usize,
}

/// Success of `policy` on the task's evaluation grid.
pub struct EvalResult {
    /// In grid order.
    pub episodes: Vec<EvalEpisode>,
    pub success_rate: f64,
    pub secs: f64,
    pub forwards: u64,
    pub queried_envs: u64,
}

pub fn evaluate(
    policy: &dyn Policy,
    sim: &Arc<SimModel>,
    envs: usize,
    threads: usize,
    settings: EnsembleSettings,
    limit: Option<u32>,
    mut on_done: impl FnMut(&s2s_data::Episode),
) -> anyhow::Result<EvalResult> {
    crate::collector::check_policy_fits(policy, sim)?;
    let size = policy.image_size();
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs, threads, image_size: Some(size) })?;
    let grid = sim.task.evaluation_grid();
    // An evenly spread subset when limited (the same points every time).
    let keep = limit.map_or(grid.len(), |n| (n as usize).clamp(1, grid.len()));
    let requests: Vec<EpisodeRequest> = grid
        .iter()
        .enumerate()
        .filter(|(index, _)| keep == grid.len() || (index * keep) % grid.len() < keep)
        .map(|(index, start)| EpisodeRequest {
            start_xy_m: *start,
            seed: Rng::derive(&[0xE7A1, index as u64]),
            provenance: Provenance::unverified(Origin::Collector, None, index as u64, *start),
        })
        .collect();
    let mut controller = PolicyController::new(policy, &sim.task.spec.instruction, settings);
    let started = Instant::now();
    let mut episodes: Vec<Option<EvalEpisode>> = vec![None; requests.len()];
    for_each_episode(&mut pool, &mut controller, requests, sim.task.spec.max_steps, |index, episode| {
        on_done(&episode);
        episodes[index] =
            Some(EvalEpisode { start_xy_m: episode.provenance.start_xy_m, success: episode.success() == Some(true), steps: episode.len() });
    })?;
    let episodes: Vec<EvalEpisode> = episodes.into_iter().map(|e| e.expect("every request ran")).collect();
    let secs = started.elapsed().as_secs_f64();
    let successes = episodes.iter().filter(|e| e.success).count();
    Ok(EvalResult {
        success_rate: successes as f64 / episodes.len().max(1) as f64,
        episodes,
        secs,
        forwards: controller.forwards,
        queried_envs: controller.queried_envs,
    })
}
