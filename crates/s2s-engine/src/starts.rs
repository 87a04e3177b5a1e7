//! Where rollouts start.
//!
//! `uniform` draws every start uniformly in the task's start area. `frontier` draws a fraction
//! of them near the starts the dataset already covers: it picks one of D's episodes, favouring
//! those with few neighbours (the edge of what the collector can do), and moves the object a
//! random distance within a radius from that episode's start, so that a collector that succeeds
//! near a covered start gets the chance to push outwards. Measured on the built-in default
//! (docs/EXPERIMENTS.md, "Before: corners seeds", "Frontier starts"): it admits about three times as many rollouts, but from the same
//! corners, and the collector is no better; `uniform` is the default.

use s2s_sim::Rng;
use s2s_sim::task::StartArea;
use serde::{Deserialize, Serialize};

/// How rollout starts are drawn (run config `rollout-starts`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartSampling {
    /// Uniform in the start area.
    #[default]
    Uniform,
    /// A fraction near D's starts, the rest uniform.
    Frontier,
}

/// Draws rollout starts for one task and iteration.
pub struct StartSampler {
    area: StartArea,
    sampling: StartSampling,
    /// Starts D covers, and the cumulative weights of picking each.
    anchors: Vec<[f64; 2]>,
    cumulative: Vec<f64>,
    fraction: f64,
    radius_m: f64,
}

impl StartSampler {
    /// `anchors`: the starts of the dataset's episodes (for `frontier`; without any, every start
    /// is uniform; one that is not finite, read from a damaged dataset, is left out). Each anchor
    /// weighs 1 / (1 + its neighbours within `radius_m`).
    pub fn new(area: StartArea, sampling: StartSampling, anchors: Vec<[f64; 2]>, fraction: f64, radius_m: f64) -> StartSampler {
        let anchors: Vec<[f64; 2]> = anchors.into_iter().filter(|a| a.iter().all(|v| v.is_finite())).collect();
        let mut total = 0.0;
        let cumulative = anchors
            .iter()
            .map(|a| {
                let neighbours = anchors.iter().filter(|b| distance(a, b) < radius_m).count() - 1;
                total += 1.0 / (1.0 + neighbours as f64);
                total
            })
            .collect();
        StartSampler { area, sampling, anchors, cumulative, fraction, radius_m }
    }

    /// One start, from `rng` alone (a rollout's start depends only on its own seed). Uniform
    /// sampling takes exactly two draws, as runs before `frontier` existed did.
    pub fn draw(&self, rng: &mut Rng) -> [f64; 2] {
        if self.sampling == StartSampling::Uniform || self.anchors.is_empty() || rng.uniform() >= self.fraction {
            return self.area.lerp(rng.uniform(), rng.uniform());
        }
        let total = self.cumulative.last().copied().unwrap_or(0.0);
        let pick = rng.uniform() * total;
        let anchor = self.anchors[self.cumulative.iter().position(|&c| pick < c).unwrap_or(self.anchors.len() - 1)];
        let a = &self.area;
        for _ in 0..16 {
            // Uniform in the disc around the anchor; tried again when it falls outside the area.
            let angle = rng.uniform() * std::f64::consts::TAU;
            let r = self.radius_m * rng.uniform().sqrt();
            let point = [anchor[0] + r * angle.cos(), anchor[1] + r * angle.sin()];
            if (a.x_min_m..=a.x_max_m).contains(&point[0]) && (a.y_min_m..=a.y_max_m).contains(&point[1]) {
                return point;
            }
        }
        [anchor[0].clamp(a.x_min_m, a.x_max_m), anchor[1].clamp(a.y_min_m, a.y_max_m)]
    }
}

fn distance(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area() -> StartArea {
        StartArea { x_min_m: 0.4, x_max_m: 0.62, y_min_m: -0.25, y_max_m: -0.03, rest_z_m: 0.04 }
    }

    #[test]
    fn uniform_starts_are_the_two_draw_sequence_of_earlier_runs() {
        let sampler = StartSampler::new(area(), StartSampling::Uniform, vec![[0.4, -0.25]], 0.5, 0.04);
        for seed in 0..50 {
            let (mut a, mut b) = (Rng::new(seed), Rng::new(seed));
            assert_eq!(sampler.draw(&mut a), area().lerp(b.uniform(), b.uniform()));
        }
    }

    #[test]
    fn frontier_starts_stay_in_the_area_near_an_anchor_in_the_asked_fraction() {
        let anchors = vec![[0.4, -0.25], [0.62, -0.03]];
        let sampler = StartSampler::new(area(), StartSampling::Frontier, anchors.clone(), 0.5, 0.04);
        let n = 4000;
        let mut near = 0;
        for seed in 0..n {
            let p = sampler.draw(&mut Rng::new(seed));
            let a = area();
            assert!((a.x_min_m..=a.x_max_m).contains(&p[0]) && (a.y_min_m..=a.y_max_m).contains(&p[1]), "{p:?}");
            if anchors.iter().any(|b| distance(&p, b) <= 0.04) {
                near += 1;
            }
        }
        // Half are drawn near an anchor, plus the uniform ones that happen to land there
        // (2 quarter discs of radius 4 cm in a 22 x 22 cm area: 5 % of them).
        let expected = 0.5 + 0.5 * 2.0 * std::f64::consts::PI * 0.04f64.powi(2) / 4.0 / 0.22f64.powi(2);
        let fraction = f64::from(near) / n as f64;
        assert!((fraction - expected).abs() < 0.03, "{fraction} vs {expected}");
    }

    #[test]
    fn an_isolated_anchor_is_picked_more_often_than_a_crowded_one() {
        // Five anchors within a centimetre of each other and one alone.
        let mut anchors: Vec<[f64; 2]> = (0..5).map(|i| [0.45 + 0.002 * f64::from(i), -0.2]).collect();
        anchors.push([0.58, -0.06]);
        let sampler = StartSampler::new(area(), StartSampling::Frontier, anchors, 1.0, 0.03);
        let (mut crowded, mut alone) = (0, 0);
        for seed in 0..3000 {
            let p = sampler.draw(&mut Rng::new(seed));
            if distance(&p, &[0.58, -0.06]) <= 0.03 {
                alone += 1;
            } else if distance(&p, &[0.454, -0.2]) <= 0.035 {
                crowded += 1;
            }
        }
        // Weights: 1/5 for each of the five (4 neighbours each), 1 for the one alone.
        assert!((f64::from(alone) / 3000.0 - 0.5).abs() < 0.04, "alone {alone}, crowded {crowded}");
        assert_eq!(alone + crowded, 3000);
    }

    #[test]
    fn without_anchors_frontier_is_uniform() {
        // A non-finite start (a damaged dataset) is no anchor.
        let sampler = StartSampler::new(area(), StartSampling::Frontier, vec![[f64::NAN, 0.0]], 1.0, 0.04);
        let (mut a, mut b) = (Rng::new(9), Rng::new(9));
        assert_eq!(sampler.draw(&mut a), area().lerp(b.uniform(), b.uniform()));
    }
}
