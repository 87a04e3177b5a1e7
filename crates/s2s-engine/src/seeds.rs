//! The 4 corner seed demonstrations of a task (the paper's D_seed), by the scripted expert.

use std::sync::Arc;

use s2s_data::{Episode, Origin, Provenance};
use s2s_sim::{EnvPool, EpisodeRequest, ExpertController, PoolConfig, Rng, SimError, SimModel, run_episodes};

/// The 4 corner seed demonstrations of a task, by the scripted expert, with both cameras.
pub fn record_seeds(sim: &Arc<SimModel>, image_size: u32, seed: u64, threads: usize) -> Result<Vec<Episode>, SimError> {
    let corners = sim.task.spec.start_area.corners();
    let requests = corners
        .iter()
        .enumerate()
        .map(|(index, start)| EpisodeRequest {
            start_xy_m: *start,
            seed: Rng::derive(&[seed, 0x5EED, index as u64]),
            provenance: Provenance::unverified(Origin::Seed, None, index as u64, *start),
        })
        .collect();
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: threads, threads, image_size: Some((image_size, image_size)) })?;
    let mut controller = ExpertController::new(sim.clone());
    run_episodes(&mut pool, &mut controller, requests, u32::MAX, |_| {})
}
