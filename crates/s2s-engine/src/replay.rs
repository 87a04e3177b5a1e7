//! Replay: each episode's recorded start restored, its recorded actions executed open loop, and
//! the simulator's verdict at the end. Unperturbed, on data this simulator recorded, every
//! recorded success must succeed again (anything else is a determinism bug); with the object's
//! start shifted by a few millimetres it measures how robust the recorded motions are (the
//! paper's Table II replay column).

use std::collections::BTreeMap;
use std::sync::Arc;

use s2s_data::{Episode, LeRobotDataset};
use s2s_sim::{BatchController, EnvPool, EpisodeRequest, Observation, PoolConfig, Rng, SimError, SimModel, for_each_episode};
use serde::Serialize;

use crate::EngineError;

/// What `s2s replay` reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct ReplayReport {
    /// Episodes in the dataset.
    pub episodes: u64,
    /// Those with a recorded initial state (the others cannot be replayed).
    pub replayable: u64,
    pub not_replayable: u64,
    /// Replayed episodes that succeed at the end.
    pub successes: u64,
    /// `successes / replayable`.
    pub success_rate: f64,
    /// Episodes whose recorded outcome was a success, and of those, how many failed in replay.
    pub recorded_successes: u64,
    pub lost_successes: u64,
    /// The object's start shift (mm) and the seed of its directions.
    pub perturb_mm: f64,
    pub seed: u64,
}

/// How a replay runs: the start shift (mm) and the seed of its directions, and the pool.
#[derive(Debug, Clone, Copy)]
pub struct ReplaySettings {
    pub perturb_mm: f64,
    pub seed: u64,
    pub envs: usize,
    pub threads: usize,
}

/// Plays each episode's recorded actions, in order, then stops.
struct ReplayController {
    actions: Vec<Vec<Vec<f32>>>,
    playing: BTreeMap<usize, (usize, usize)>,
}

impl BatchController for ReplayController {
    fn begin(&mut self, env: usize, _first: &Observation, seed: u64) {
        // The request's seed is the episode's position in `actions`.
        self.playing.insert(env, (seed as usize, 0));
    }

    fn act(&mut self, batch: &[(usize, &Observation)]) -> Result<Vec<Option<Vec<f32>>>, SimError> {
        Ok(batch
            .iter()
            .map(|(env, _)| {
                let (episode, step) = self.playing.get_mut(env)?;
                let action = self.actions.get(*episode)?.get(*step)?.clone();
                *step += 1;
                Some(action)
            })
            .collect())
    }
}

/// Replays every episode of `dataset` that `keep` selects, in the task `sim_for` gives it (by
/// the episode's task name).
/// `perturb_mm` shifts the object's start in the table plane by that distance, in a direction
/// drawn from `seed` and the episode's index.
pub fn replay(
    dataset: &LeRobotDataset,
    keep: &dyn Fn(&s2s_data::EpisodeMeta) -> bool,
    sim_for: &dyn Fn(&Episode) -> Result<Arc<SimModel>, EngineError>,
    settings: ReplaySettings,
    mut progress: impl FnMut(),
) -> Result<ReplayReport, EngineError> {
    let ReplaySettings { perturb_mm, seed, envs, threads } = settings;
    if !(perturb_mm.is_finite() && (0.0..=100.0).contains(&perturb_mm)) {
        return Err(EngineError::Config(format!("perturb-mm must be within 0-100, got {perturb_mm:e}")));
    }
    let selected: Vec<&s2s_data::EpisodeMeta> = dataset.episodes().iter().filter(|meta| keep(meta)).collect();
    let mut report = ReplayReport { episodes: selected.len() as u64, perturb_mm, seed, ..ReplayReport::default() };
    // Group the replayable episodes by task, so each task gets one pool.
    let mut by_task: BTreeMap<String, (Arc<SimModel>, Vec<Episode>)> = BTreeMap::new();
    for meta in selected {
        let episode = dataset.read_episode(meta.episode_index, false)?;
        if episode.provenance.initial_state.is_none() {
            report.not_replayable += 1;
            progress();
            continue;
        }
        let sim = sim_for(&episode)?;
        let (nq, nv) = sim.state_sizes();
        let state = episode.provenance.initial_state.as_ref().expect("checked above");
        if state.qpos.len() != nq || state.qvel.len() != nv {
            return Err(EngineError::Config(format!(
                "episode {} holds a start state of {}/{} values; the scene of '{}' has {nq}/{nv} (is it the task it was recorded in?)",
                meta.episode_index,
                state.qpos.len(),
                state.qvel.len(),
                sim.task.name()
            )));
        }
        by_task.entry(sim.task.name().to_string()).or_insert_with(|| (sim.clone(), Vec::new())).1.push(episode);
    }
    for (sim, episodes) in by_task.values() {
        let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: envs.clamp(1, episodes.len().max(1)), threads, image_size: None })?;
        let requests: Vec<EpisodeRequest> = episodes
            .iter()
            .enumerate()
            .map(|(position, episode)| {
                let mut provenance = episode.provenance.clone();
                if perturb_mm > 0.0
                    && let Some(state) = provenance.initial_state.as_mut()
                {
                    let mut rng = Rng::new(Rng::derive(&[seed, 0x9E91A7, position as u64]));
                    let angle = rng.range(0.0, std::f64::consts::TAU);
                    state.qpos[sim.object_qpos_adr] += perturb_mm * 1e-3 * angle.cos();
                    state.qpos[sim.object_qpos_adr + 1] += perturb_mm * 1e-3 * angle.sin();
                }
                EpisodeRequest { start_xy_m: episode.provenance.start_xy_m, seed: position as u64, provenance }
            })
            .collect();
        let mut controller = ReplayController {
            actions: episodes.iter().map(|e| e.frames.iter().map(|f| f.action.clone()).collect()).collect(),
            playing: BTreeMap::new(),
        };
        let mut results: Vec<Option<bool>> = vec![None; episodes.len()];
        for_each_episode(&mut pool, &mut controller, requests, u32::MAX, |position, replayed| {
            results[position] = replayed.success();
            progress();
        })?;
        for (episode, replayed) in episodes.iter().zip(results) {
            let replayed = replayed == Some(true);
            let recorded = episode.success() == Some(true);
            report.replayable += 1;
            report.successes += u64::from(replayed);
            report.recorded_successes += u64::from(recorded);
            report.lost_successes += u64::from(recorded && !replayed);
        }
    }
    report.success_rate = if report.replayable > 0 { report.successes as f64 / report.replayable as f64 } else { 0.0 };
    Ok(report)
}
