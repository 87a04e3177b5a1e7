//! A policy's success on a task's fixed evaluation grid (the development set) or on its
//! held-out starts.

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

/// Success of `policy` on a set of starts.
pub struct EvalResult {
    /// In the set's order.
    pub episodes: Vec<EvalEpisode>,
    pub success_rate: f64,
    pub secs: f64,
    pub forwards: u64,
    pub queried_envs: u64,
}

/// Which starts an evaluation runs from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvalSet {
    /// The task's grid (the development set), or with `Some(n)` an evenly spread subset of n.
    Grid(Option<u32>),
    /// The first n starts of the task's held-out (reporting) stream
    /// ([`s2s_sim::Task::held_out_starts`]): only ever reported.
    HeldOut(u32),
    /// The first n starts of the task's validation stream ([`s2s_sim::Task::validation_starts`]):
    /// for decisions.
    Validation(u32),
}

impl EvalSet {
    pub fn name(self) -> &'static str {
        match self {
            EvalSet::Grid(_) => "grid",
            EvalSet::HeldOut(_) => "held-out",
            EvalSet::Validation(_) => "validation",
        }
    }

    /// The number of starts, `grid_len` for the whole grid.
    pub fn len(self, grid_len: usize) -> usize {
        match self {
            EvalSet::Grid(None) => grid_len,
            EvalSet::Grid(Some(n)) => (n as usize).clamp(1, grid_len),
            EvalSet::HeldOut(n) | EvalSet::Validation(n) => n as usize,
        }
    }

    /// The episodes to run: start and the seed of the episode's randomness.
    fn requests(self, sim: &SimModel) -> Vec<EpisodeRequest> {
        let request = |index: usize, start: [f64; 2], seed: u64| EpisodeRequest {
            start_xy_m: start,
            seed,
            provenance: Provenance::unverified(Origin::Collector, None, index as u64, start),
        };
        // A stream's episodes draw their randomness from the stream's own key.
        let streamed = |starts: Vec<[f64; 2]>, salt: u64| -> Vec<EpisodeRequest> {
            starts.into_iter().enumerate().map(|(index, start)| request(index, start, Rng::derive(&[salt, index as u64]))).collect()
        };
        match self {
            EvalSet::Grid(limit) => {
                let grid = sim.task.evaluation_grid();
                // An evenly spread subset when limited (the same points every time).
                let keep = EvalSet::Grid(limit).len(grid.len());
                grid.iter()
                    .enumerate()
                    .filter(|(index, _)| keep == grid.len() || (index * keep) % grid.len() < keep)
                    .map(|(index, start)| request(index, *start, Rng::derive(&[0xE7A1, index as u64])))
                    .collect()
            }
            EvalSet::HeldOut(n) => streamed(sim.task.held_out_starts(n as usize), s2s_sim::task::HELD_OUT_STREAM),
            EvalSet::Validation(n) => streamed(sim.task.validation_starts(n as usize), s2s_sim::task::VALIDATION_STREAM),
        }
    }
}

/// The Wilson score interval (95 %) of `successes` out of `n`, as fractions.
pub fn wilson_95(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (z, n_f) = (1.959_964f64, n as f64);
    let p = successes as f64 / n_f;
    let denominator = 1.0 + z * z / n_f;
    let centre = (p + z * z / (2.0 * n_f)) / denominator;
    let half = z * (p * (1.0 - p) / n_f + z * z / (4.0 * n_f * n_f)).sqrt() / denominator;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Success of `policy` on the task's evaluation grid (all of it, or `limit` evenly spread points).
pub fn evaluate(
    policy: &dyn Policy,
    sim: &Arc<SimModel>,
    envs: usize,
    threads: usize,
    settings: EnsembleSettings,
    limit: Option<u32>,
    on_done: impl FnMut(&s2s_data::Episode),
) -> anyhow::Result<EvalResult> {
    evaluate_on(policy, sim, envs, threads, settings, EvalSet::Grid(limit), on_done)
}

/// Success of `policy` on `set`'s starts.
pub fn evaluate_on(
    policy: &dyn Policy,
    sim: &Arc<SimModel>,
    envs: usize,
    threads: usize,
    settings: EnsembleSettings,
    set: EvalSet,
    mut on_done: impl FnMut(&s2s_data::Episode),
) -> anyhow::Result<EvalResult> {
    crate::collector::check_policy_fits(policy, sim)?;
    let size = policy.image_size();
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs, threads, image_size: Some(size) })?;
    let requests = set.requests(sim);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_intervals_match_the_formula_at_known_points() {
        let close = |(lo, hi): (f64, f64), (a, b): (f64, f64)| (lo - a).abs() < 1e-4 && (hi - b).abs() < 1e-4;
        assert!(close(wilson_95(15, 40), (0.2422, 0.5297)), "{:?}", wilson_95(15, 40));
        assert!(close(wilson_95(0, 40), (0.0, 0.0876)), "{:?}", wilson_95(0, 40));
        assert!(close(wilson_95(40, 40), (0.9124, 1.0)), "{:?}", wilson_95(40, 40));
        assert_eq!(wilson_95(0, 0), (0.0, 1.0));
    }

    #[test]
    fn held_out_starts_are_their_own_stream_inside_the_area_and_off_the_grid() {
        let task = s2s_sim::Task::load("cylinder-to-box").unwrap();
        let starts = task.held_out_starts(100);
        assert_eq!(starts.len(), 100);
        // Deterministic, and a prefix of a longer draw (the first n of one stream).
        assert_eq!(task.held_out_starts(100), starts);
        assert_eq!(task.held_out_starts(10), starts[..10]);
        let area = &task.spec.start_area;
        assert!(starts.iter().all(|[x, y]| (area.x_min_m..=area.x_max_m).contains(x) && (area.y_min_m..=area.y_max_m).contains(y)));
        let grid = task.evaluation_grid();
        assert!(starts.iter().all(|s| !grid.contains(s)));
        // Spread over the area: every quarter of it holds some.
        let (mx, my) = ((area.x_min_m + area.x_max_m) / 2.0, (area.y_min_m + area.y_max_m) / 2.0);
        for (east, north) in [(false, false), (false, true), (true, false), (true, true)] {
            let count = starts.iter().filter(|[x, y]| (*x > mx) == east && (*y > my) == north).count();
            assert!(count >= 15, "quarter ({east}, {north}) holds {count} of 100");
        }
        // Another task draws other starts.
        let other = s2s_sim::Task::load("chip-to-basket").unwrap();
        assert_ne!(other.held_out_starts(5), task.held_out_starts(5));
    }

    #[test]
    fn validation_and_held_out_are_separate_streams_and_the_held_out_one_is_not_the_one_read_before() {
        let task = s2s_sim::Task::load("cylinder-to-box").unwrap();
        let (held_out, validation) = (task.held_out_starts(200), task.validation_starts(200));
        assert_eq!(task.validation_starts(200), validation);
        assert!(held_out.iter().all(|s| !validation.contains(s)));
        // The stream earlier settings were chosen on (salt 0x4E1D_0075) is not the reporting set.
        let name_hash = "cylinder-to-box".bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
        let mut rng = Rng::new(Rng::derive(&[0x4E1D_0075, name_hash]));
        let area = &task.spec.start_area;
        let old: Vec<[f64; 2]> = (0..200).map(|_| area.lerp(rng.uniform(), rng.uniform())).collect();
        assert!(held_out.iter().all(|s| !old.contains(s)) && validation.iter().all(|s| !old.contains(s)));
        let sim = SimModel::load(task).unwrap();
        let (h, v) = (EvalSet::HeldOut(3).requests(&sim), EvalSet::Validation(3).requests(&sim));
        assert_eq!(h.iter().map(|r| r.start_xy_m).collect::<Vec<_>>(), held_out[..3]);
        assert_eq!(v.iter().map(|r| r.start_xy_m).collect::<Vec<_>>(), validation[..3]);
        assert!(h.iter().zip(&v).all(|(a, b)| a.seed != b.seed), "each stream draws its episodes' randomness from its own key");
        assert_eq!((EvalSet::Validation(7).len(40), EvalSet::Grid(None).len(40), EvalSet::Grid(Some(10)).len(40)), (7, 40, 10));
    }
}
