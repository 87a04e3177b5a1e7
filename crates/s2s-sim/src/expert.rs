//! The scripted expert, standing in for a human teleoperator: task waypoints, minimum-jerk
//! segments between them, damped-least-squares IK to joint targets, and a small hand tremor so
//! its demonstrations are realistically imperfect.

use std::sync::Arc;

use crate::env::{ACTION_DIM, ARM_JOINTS, GRIPPER_MAX_OPENING_M, Observation, SimModel};
use crate::ik::Ik;
use s2s_data::Rng;

/// Correlation time of the tremor (an Ornstein-Uhlenbeck process), seconds.
const TREMOR_CORRELATION_SECS: f64 = 0.25;
/// Height of the approach point above the grasp point.
const APPROACH_CLEARANCE_M: f64 = 0.1;
/// Stream of a grasp offset's random direction ([`GraspOffset::Random`]).
const GRASP_OFFSET_STREAM: u64 = 0x6A5B;

/// Where an [`crate::ExpertController`]'s experts close the gripper.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum GraspOffset {
    /// On the object's axis (the plain expert).
    #[default]
    Centred,
    /// This far (m) beside the axis, in a direction drawn from the episode's seed.
    Random(f64),
    /// At the offset (m, world x and y) given for the episode's seed; centred for other seeds.
    /// Replays the grasp points of recorded episodes (a collector's) with the expert's motion.
    PerSeed(std::collections::BTreeMap<u64, [f64; 2]>),
}

impl GraspOffset {
    /// The offset of the episode with this seed.
    pub fn for_seed(&self, seed: u64) -> [f64; 2] {
        match self {
            GraspOffset::Centred => [0.0, 0.0],
            GraspOffset::Random(distance_m) => {
                let angle = std::f64::consts::TAU * Rng::new(Rng::derive(&[seed, GRASP_OFFSET_STREAM])).uniform();
                [distance_m * angle.cos(), distance_m * angle.sin()]
            }
            GraspOffset::PerSeed(offsets) => offsets.get(&seed).copied().unwrap_or([0.0, 0.0]),
        }
    }
}

/// One leg of the script: move the TCP to `tcp_end_m` and the gripper to `gripper_end_m`.
#[derive(Debug, Clone, Copy)]
struct Segment {
    steps: u32,
    tcp_end_m: [f64; 3],
    gripper_end_m: f64,
    /// Tremor is scaled down near contact-critical moments (grasp, release).
    tremor_scale: f64,
}

/// A scripted expert for one episode. It is open loop: the whole path is planned from the first
/// observation's ground truth (object, target and hand positions) and then followed; later
/// observations are not consulted (a push or slip is not corrected).
pub struct Expert {
    sim: Arc<SimModel>,
    ik: Ik,
    rng: Rng,
    segments: Vec<Segment>,
    segment_index: usize,
    step_in_segment: u32,
    segment_start_tcp: [f64; 3],
    segment_start_gripper: f64,
    q_command: [f64; ARM_JOINTS],
    tremor: [f64; 3],
}

/// Minimum-jerk blend: 10 s^3 - 15 s^4 + 6 s^5.
pub fn minimum_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

impl Expert {
    /// Plans an episode from the first observation; `seed` drives timing jitter and tremor.
    pub fn new(sim: Arc<SimModel>, first: &Observation, seed: u64) -> Expert {
        Expert::with_grasp_offset(sim, first, seed, [0.0, 0.0])
    }

    /// An imprecise expert: it descends and closes at the object's centre plus `offset_xy_m`
    /// (world frame), and lifts from there; timing and tremor are those of `new` with the same
    /// seed. It stands for demonstrations whose grasps are off centre, such as a collector's
    /// lucky successes. `[0, 0]` is `new`.
    pub fn with_grasp_offset(sim: Arc<SimModel>, first: &Observation, seed: u64, offset_xy_m: [f64; 2]) -> Expert {
        let mut rng = Rng::new(seed);
        let spec = sim.task.spec.expert.clone();
        let hz = f64::from(sim.control_hz());
        let object = first.privileged.object_pos_m;
        let target = first.privileged.target_pos_m;
        let start = first.privileged.tcp_pos_m;
        let open = GRIPPER_MAX_OPENING_M;
        let closed = 0.0;
        // A human takes a varying time for each leg; durations jitter by -10%..+15%.
        let steps = |secs: f64, rng: &mut Rng| ((secs * rng.range(0.9, 1.15)) * hz).round().max(1.0) as u32;
        let (grasp_x, grasp_y) = (object[0] + offset_xy_m[0], object[1] + offset_xy_m[1]);
        let grasp = [grasp_x, grasp_y, spec.grasp_height_m];
        let above_object = [grasp_x, grasp_y, spec.grasp_height_m + APPROACH_CLEARANCE_M];
        let lifted = [grasp_x, grasp_y, spec.lift_height_m];
        let above_target = [target[0], target[1], spec.lift_height_m];
        let release = [target[0], target[1], target[2] + spec.release_height_m];
        let reach_secs = 0.9 + distance(&start, &above_object) / 0.3;
        let carry_secs = 0.8 + distance(&lifted, &above_target) / 0.3;
        let segments = vec![
            Segment { steps: steps(reach_secs, &mut rng), tcp_end_m: above_object, gripper_end_m: open, tremor_scale: 1.0 },
            Segment { steps: steps(1.0, &mut rng), tcp_end_m: grasp, gripper_end_m: open, tremor_scale: 0.3 },
            Segment { steps: steps(0.6, &mut rng), tcp_end_m: grasp, gripper_end_m: closed, tremor_scale: 0.0 },
            Segment { steps: steps(0.9, &mut rng), tcp_end_m: lifted, gripper_end_m: closed, tremor_scale: 0.5 },
            Segment { steps: steps(carry_secs, &mut rng), tcp_end_m: above_target, gripper_end_m: closed, tremor_scale: 1.0 },
            Segment { steps: steps(0.9, &mut rng), tcp_end_m: release, gripper_end_m: closed, tremor_scale: 0.3 },
            Segment { steps: steps(0.5, &mut rng), tcp_end_m: release, gripper_end_m: open, tremor_scale: 0.0 },
            Segment { steps: steps(0.8, &mut rng), tcp_end_m: above_target, gripper_end_m: open, tremor_scale: 1.0 },
            // Hold still so the object settles (stability checks need it).
            Segment { steps: steps(1.2, &mut rng), tcp_end_m: above_target, gripper_end_m: open, tremor_scale: 0.3 },
        ];
        let ik = Ik::new(sim.model.clone(), sim.arm_chain());
        Expert {
            segment_start_tcp: start,
            segment_start_gripper: f64::from(first.state[ARM_JOINTS]),
            q_command: first.privileged.arm_qpos,
            sim,
            ik,
            rng,
            segments,
            segment_index: 0,
            step_in_segment: 0,
            tremor: [0.0; 3],
        }
    }

    /// Total planned steps.
    pub fn planned_steps(&self) -> u32 {
        self.segments.iter().map(|segment| segment.steps).sum()
    }

    /// The next action, or `None` when the script has ended. (Open loop: the observation is
    /// part of the controller interface but the script does not read it.)
    pub fn act(&mut self, _observation: &Observation) -> Option<Vec<f32>> {
        let segment = *self.segments.get(self.segment_index)?;
        self.step_in_segment += 1;
        let s = minimum_jerk(f64::from(self.step_in_segment) / f64::from(segment.steps));
        let mut tcp = [0.0; 3];
        for axis in 0..3 {
            tcp[axis] = self.segment_start_tcp[axis] + s * (segment.tcp_end_m[axis] - self.segment_start_tcp[axis]);
        }
        let gripper = self.segment_start_gripper + s * (segment.gripper_end_m - self.segment_start_gripper);
        // Ornstein-Uhlenbeck tremor with stationary standard deviation `tremor_m`.
        let dt = 1.0 / f64::from(self.sim.control_hz());
        let decay = (-dt / TREMOR_CORRELATION_SECS).exp();
        let sigma = self.sim.task.spec.expert.tremor_m;
        for axis in 0..3 {
            self.tremor[axis] = decay * self.tremor[axis] + sigma * (1.0 - decay * decay).sqrt() * self.rng.normal();
            tcp[axis] += segment.tremor_scale * self.tremor[axis];
        }
        self.q_command = self.ik.solve(&self.q_command, tcp, 30);
        if self.step_in_segment >= segment.steps {
            self.segment_index += 1;
            self.step_in_segment = 0;
            self.segment_start_tcp = segment.tcp_end_m;
            self.segment_start_gripper = segment.gripper_end_m;
        }
        let mut action = Vec::with_capacity(ACTION_DIM);
        action.extend(self.q_command.iter().map(|&q| q as f32));
        action.push(gripper as f32);
        Some(action)
    }
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::minimum_jerk;

    #[test]
    fn minimum_jerk_is_smooth_and_monotone() {
        assert_eq!(minimum_jerk(0.0), 0.0);
        assert_eq!(minimum_jerk(1.0), 1.0);
        assert!((minimum_jerk(0.5) - 0.5).abs() < 1e-12);
        let mut last = 0.0;
        for i in 1..=100 {
            let value = minimum_jerk(f64::from(i) / 100.0);
            assert!(value >= last);
            last = value;
        }
        // Zero velocity at both ends: the first and last small steps move very little.
        assert!(minimum_jerk(0.01) < 1e-4);
        assert!(1.0 - minimum_jerk(0.99) < 1e-4);
    }
}
