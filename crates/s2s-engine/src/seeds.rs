//! The 4 seed demonstrations of a task (the paper's D_seed), by the scripted expert.
//!
//! Where the 4 seeds start is the seed protocol ([`SeedPlacement`]): at the start area's corners,
//! or at the centres of its four quadrants. A person recording 4 demonstrations spreads them over
//! the workspace; which spread serves the loop better is measured in docs/EXPERIMENTS.md ("Where the seeds
//! start").

use std::sync::Arc;

use s2s_data::{Episode, Origin, Provenance};
use s2s_sim::task::StartArea;
use s2s_sim::{EnvPool, EpisodeRequest, ExpertController, PoolConfig, Rng, SimError, SimModel, run_episodes};
use serde::{Deserialize, Serialize};

/// Where the 4 seeds start (run config `seed-starts`, `s2s seeds --at`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeedPlacement {
    /// The corners of the start area: the widest spread, but the middle is far from every seed.
    Corners,
    /// The centres of the start area's four quadrants: every start is within half the corner
    /// placement's largest distance of a seed. The default: on the development
    /// grid, over three run seeds, its seeds-only collector and target model made 27/120 and
    /// 20/120 where the corners' made 4/40 and 1/40 (docs/EXPERIMENTS.md, "Where the seeds start").
    #[default]
    Centres,
}

impl SeedPlacement {
    /// The 4 starts, in the order (low x, low y), (high x, low y), (low x, high y), (high x, high y).
    pub fn starts(self, area: &StartArea) -> [[f64; 2]; 4] {
        match self {
            SeedPlacement::Corners => area.corners(),
            SeedPlacement::Centres => [area.lerp(0.25, 0.25), area.lerp(0.75, 0.25), area.lerp(0.25, 0.75), area.lerp(0.75, 0.75)],
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            SeedPlacement::Corners => "corners",
            SeedPlacement::Centres => "centres",
        }
    }
}

impl std::str::FromStr for SeedPlacement {
    type Err = String;

    fn from_str(text: &str) -> Result<SeedPlacement, String> {
        match text {
            "corners" => Ok(SeedPlacement::Corners),
            "centres" => Ok(SeedPlacement::Centres),
            other => Err(format!("unknown seed placement {other:?}: expected \"corners\" or \"centres\"")),
        }
    }
}

/// The 4 seed demonstrations of a task at `placement`, by the scripted expert, with both cameras.
pub fn record_seeds(sim: &Arc<SimModel>, placement: SeedPlacement, image_size: u32, seed: u64, threads: usize) -> Result<Vec<Episode>, SimError> {
    let requests = placement
        .starts(&sim.task.spec.start_area)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centres_halve_the_farthest_distance_to_a_seed() {
        let area = StartArea { x_min_m: 0.4, x_max_m: 0.62, y_min_m: -0.25, y_max_m: -0.03, rest_z_m: 0.04 };
        let farthest = |placement: SeedPlacement| {
            let seeds = placement.starts(&area);
            let mut worst: f64 = 0.0;
            for i in 0..=100 {
                for j in 0..=100 {
                    let p = area.lerp(i as f64 / 100.0, j as f64 / 100.0);
                    let nearest = seeds.iter().map(|s| ((s[0] - p[0]).powi(2) + (s[1] - p[1]).powi(2)).sqrt()).fold(f64::INFINITY, f64::min);
                    worst = worst.max(nearest);
                }
            }
            worst
        };
        let corners = farthest(SeedPlacement::Corners);
        let centres = farthest(SeedPlacement::Centres);
        assert!((corners - 0.22 * std::f64::consts::SQRT_2 / 2.0).abs() < 1e-9, "{corners}");
        assert!((centres - corners / 2.0).abs() < 1e-9, "{centres}");
        // Every seed lies inside the area.
        for s in SeedPlacement::Centres.starts(&area) {
            assert!((area.x_min_m..=area.x_max_m).contains(&s[0]) && (area.y_min_m..=area.y_max_m).contains(&s[1]));
        }
    }
}
