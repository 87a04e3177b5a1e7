//! Exploration for the collector's rollouts: a seeded fraction of episodes has its reach shifted
//! by a constant offset in the table plane until the gripper closes, then faded out.
//!
//! Why: a collector trained on 4 seeds replays the nearest seed's reach (docs/EXPERIMENTS.md, "Why the
//! collector falls"), so its successes lie near the seeds and teach it nothing new. A rollout
//! whose reach was moved by a random offset and still succeeded is a demonstration of reaching
//! somewhere the collector would not have gone. The offset uses no knowledge of where the
//! object is: it is drawn from the episode's seed alone, and the verifier decides as always.

use std::collections::BTreeMap;
use std::sync::Arc;

use s2s_data::{GRASP_CLOSING_M, Rng};

use crate::SimError;
use crate::env::{ARM_JOINTS, Observation, SimModel};
use crate::ik::Ik;
use crate::rollout::BatchController;

/// The salt of the offsets' stream (drawn from an episode's seed).
const OFFSET_SALT: u64 = 0xE4_9105_E0FF;
/// Inverse-kinematics iterations per shifted action, from the commanded joints (a warm start a
/// few millimetres away converges in a few).
const IK_ITERATIONS: u32 = 8;

/// How much and how often to explore.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExploreSettings {
    /// Share of episodes whose reach is shifted, 0-1 (0: none, the default).
    pub fraction: f64,
    /// The offset is uniform in a disc of this radius on the table plane (metres).
    pub radius_m: f64,
    /// Steps over which the offset fades to zero once the gripper is commanded closed.
    pub fade_steps: u32,
}

impl Default for ExploreSettings {
    fn default() -> Self {
        ExploreSettings { fraction: 0.0, radius_m: 0.05, fade_steps: 15 }
    }
}

impl ExploreSettings {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.fraction.is_finite() && (0.0..=1.0).contains(&self.fraction)) {
            return Err(format!("explore-fraction must be within 0-1, got {}", self.fraction));
        }
        if !(self.radius_m.is_finite() && (0.0..=0.2).contains(&self.radius_m)) {
            return Err(format!("explore-radius-mm must be within 0-200, got {}", self.radius_m * 1000.0));
        }
        if self.fade_steps > 1000 {
            return Err(format!("explore-fade-steps must be at most 1000, got {}", self.fade_steps));
        }
        Ok(())
    }

    pub fn is_active(&self) -> bool {
        self.fraction > 0.0 && self.radius_m > 0.0
    }

    /// The offset (x, y, metres) of the episode with this seed, or `None` when it is not one of
    /// the explored ones. A pure function of the seed, so a resumed stage and the verdict log
    /// agree with what ran.
    pub fn offset_for_seed(&self, seed: u64) -> Option<[f64; 2]> {
        if !self.is_active() {
            return None;
        }
        let mut rng = Rng::new(Rng::derive(&[seed, OFFSET_SALT]));
        if rng.uniform() >= self.fraction {
            return None;
        }
        // Uniform in the disc: radius sqrt(u) * R.
        let radius = self.radius_m * rng.uniform().sqrt();
        let angle = 2.0 * std::f64::consts::PI * rng.uniform();
        Some([radius * angle.cos(), radius * angle.sin()])
    }
}

struct Shift {
    offset: [f64; 2],
    /// The step the gripper was first commanded closed at.
    closed_at: Option<u32>,
}

impl Shift {
    /// How much of the offset applies at `step` (1 until the gripper closes, then a linear fade).
    fn weight(&mut self, step: u32, gripper_command: f32, fade_steps: u32) -> f64 {
        if self.closed_at.is_none() && gripper_command < GRASP_CLOSING_M {
            self.closed_at = Some(step);
        }
        match self.closed_at {
            None => 1.0,
            Some(_) if fade_steps == 0 => 0.0,
            Some(closed) => (1.0 - f64::from(step.saturating_sub(closed)) / f64::from(fade_steps)).max(0.0),
        }
    }
}

/// Wraps a controller: explored episodes get their arm targets moved so that the tool centre
/// point they command lies `offset` further in x and y (inverse kinematics from the commanded
/// joints, hand kept pointing down); the gripper command is left alone. The executed, recorded
/// action is the shifted one.
pub struct ExploringController<'a> {
    inner: &'a mut dyn BatchController,
    settings: ExploreSettings,
    ik: Ik,
    shifts: BTreeMap<usize, Shift>,
}

impl<'a> ExploringController<'a> {
    pub fn new(inner: &'a mut dyn BatchController, sim: &Arc<SimModel>, settings: ExploreSettings) -> Self {
        ExploringController { inner, settings, ik: Ik::new(sim.model.clone(), sim.arm_chain()), shifts: BTreeMap::new() }
    }

    fn shift_action(&mut self, action: &mut [f32], offset: [f64; 2], weight: f64) {
        let mut q = [0.0; ARM_JOINTS];
        for (joint, value) in q.iter_mut().zip(action.iter()) {
            *joint = f64::from(*value);
        }
        let tcp = self.ik.tcp_position(&q);
        let target = [tcp[0] + weight * offset[0], tcp[1] + weight * offset[1], tcp[2]];
        let shifted = self.ik.solve(&q, target, IK_ITERATIONS);
        for (value, joint) in action.iter_mut().zip(shifted) {
            *value = joint as f32;
        }
    }
}

impl BatchController for ExploringController<'_> {
    fn begin(&mut self, env: usize, first: &Observation, seed: u64) {
        match self.settings.offset_for_seed(seed) {
            Some(offset) => self.shifts.insert(env, Shift { offset, closed_at: None }),
            None => self.shifts.remove(&env),
        };
        self.inner.begin(env, first, seed);
    }

    fn act(&mut self, batch: &[(usize, &Observation)]) -> Result<Vec<Option<Vec<f32>>>, SimError> {
        let mut actions = self.inner.act(batch)?;
        for ((env, observation), action) in batch.iter().zip(actions.iter_mut()) {
            let (Some(action), Some(shift)) = (action.as_mut(), self.shifts.get_mut(env)) else { continue };
            if action.len() <= ARM_JOINTS || action.iter().any(|value| !value.is_finite()) {
                continue; // the environment refuses it, naming the problem
            }
            let weight = shift.weight(observation.step, action[ARM_JOINTS], self.settings.fade_steps);
            if weight > 0.0 {
                let offset = shift.offset;
                self.shift_action(action, offset, weight);
            }
        }
        Ok(actions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_are_seeded_inside_the_disc_and_explore_the_asked_share() {
        let settings = ExploreSettings { fraction: 0.5, radius_m: 0.05, fade_steps: 15 };
        let offsets: Vec<Option<[f64; 2]>> = (0..2000).map(|seed| settings.offset_for_seed(seed)).collect();
        let explored = offsets.iter().flatten().count();
        assert!((900..1100).contains(&explored), "{explored} of 2000 explored at fraction 0.5");
        for offset in offsets.iter().flatten() {
            assert!(offset[0].hypot(offset[1]) <= 0.05 + 1e-12);
        }
        // Uniform in the disc: about a quarter of the offsets lie within half the radius.
        let inner = offsets.iter().flatten().filter(|o| o[0].hypot(o[1]) < 0.025).count() as f64 / explored as f64;
        assert!((0.2..0.3).contains(&inner), "share within half the radius {inner}");
        assert_eq!(offsets[7], settings.offset_for_seed(7), "a pure function of the seed");
        assert_eq!(ExploreSettings::default().offset_for_seed(7), None, "off by default");
    }

    #[test]
    fn the_offset_holds_until_the_gripper_closes_then_fades() {
        let mut shift = Shift { offset: [0.01, 0.0], closed_at: None };
        assert_eq!(shift.weight(0, 0.08, 10), 1.0);
        assert_eq!(shift.weight(30, 0.07, 10), 1.0);
        assert_eq!(shift.weight(40, 0.0, 10), 1.0, "the step it closes at still has the full offset");
        assert!((shift.weight(45, 0.0, 10) - 0.5).abs() < 1e-12);
        assert!((shift.weight(47, 0.08, 10) - 0.3).abs() < 1e-12, "reopening does not restart the fade");
        assert_eq!(shift.weight(60, 0.08, 10), 0.0);
    }

    #[test]
    fn validation_names_the_setting() {
        let bad = ExploreSettings { fraction: 1.5, ..ExploreSettings::default() };
        assert!(bad.validate().unwrap_err().contains("explore-fraction"));
        let bad = ExploreSettings { radius_m: f64::NAN, ..ExploreSettings::default() };
        assert!(bad.validate().unwrap_err().contains("explore-radius-mm"));
        assert!(ExploreSettings::default().validate().is_ok());
    }
}
