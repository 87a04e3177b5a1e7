//! A MimicGen-style baseline (Mandlekar et al., CoRL 2023) on the same seeds the loop starts
//! from, built on the per-frame world state every seed records:
//!
//! 1. Each source demonstration is split into object-centric subtask segments at the gripper's
//!    events: a **grasp** segment, from the start until the gripper has closed, relative to the
//!    object; a **place** segment, from then to the end (carry, release, retreat), relative to the
//!    target.
//! 2. For a new start, a source is drawn at random (MimicGen's default selection) and each
//!    segment's commanded tool-centre-point positions are moved by `T_new · T_src⁻¹` of its
//!    reference frame (the object's pose at the segment's first frame; the target's).
//! 3. An interpolation segment joins the robot's current pose to the first segment and the first
//!    segment to the second; the result runs through the arm's IK with Gaussian noise on every
//!    commanded position, and a trial is kept only if the task succeeds.
//!
//! Differences from MimicGen, all from this engine's arm: the recorded actions are joint targets,
//! so the commanded poses are recovered by forward kinematics; the IK holds the hand pointing
//! down with the fingers along world y, so a transform's rotation moves positions but the hand's
//! own yaw is not turned (the built-in tasks start every object upright with the same yaw, so
//! their transforms are translations). MimicGen's action noise of 0.05 is in robosuite's
//! normalised delta actions, where 1 is 5 cm: the default here, 2.5 mm per commanded position, is
//! that noise in metres.

use std::collections::BTreeMap;
use std::ops::Range;
use std::sync::Arc;

use s2s_data::{Episode, Origin, Provenance};
use s2s_sim::env::{ARM_JOINTS, GRIPPER_MAX_OPENING_M};
use s2s_sim::ik::Ik;
use s2s_sim::{BatchController, EnvPool, EpisodeRequest, Observation, PoolConfig, Rng, SimError, SimModel, run_episodes};
use serde::Serialize;

use crate::EngineError;

/// A rigid transform: a rotation (unit quaternion w, x, y, z) then a translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub rotation: [f64; 4],
}

impl Pose {
    pub const IDENTITY: Pose = Pose { position: [0.0; 3], rotation: [1.0, 0.0, 0.0, 0.0] };

    pub fn new(position: [f64; 3], rotation: [f64; 4]) -> Pose {
        let norm = rotation.iter().map(|v| v * v).sum::<f64>().sqrt();
        let rotation = if norm > 1e-12 && norm.is_finite() { rotation.map(|v| v / norm) } else { Pose::IDENTITY.rotation };
        Pose { position, rotation }
    }

    pub fn translation(position: [f64; 3]) -> Pose {
        Pose { position, ..Pose::IDENTITY }
    }

    /// `self · other`: `other` first, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        let rotated = rotate(self.rotation, other.position);
        Pose {
            position: [rotated[0] + self.position[0], rotated[1] + self.position[1], rotated[2] + self.position[2]],
            rotation: quat_mul(self.rotation, other.rotation),
        }
    }

    pub fn inverse(&self) -> Pose {
        let conjugate = [self.rotation[0], -self.rotation[1], -self.rotation[2], -self.rotation[3]];
        let back = rotate(conjugate, self.position);
        Pose { position: [-back[0], -back[1], -back[2]], rotation: conjugate }
    }

    /// The point `p` moved by this transform.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let rotated = rotate(self.rotation, p);
        [rotated[0] + self.position[0], rotated[1] + self.position[1], rotated[2] + self.position[2]]
    }
}

fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let conjugate = [q[0], -q[1], -q[2], -q[3]];
    let r = quat_mul(quat_mul(q, [0.0, v[0], v[1], v[2]]), conjugate);
    [r[1], r[2], r[3]]
}

/// A demonstration's two object-centric subtask segments (frame ranges) and the gripper events
/// that bound them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segments {
    /// Relative to the object: from the start until the gripper has closed (inclusive).
    pub grasp: Range<usize>,
    /// Relative to the target: the rest (carry, release, retreat).
    pub place: Range<usize>,
    /// The first frame the gripper command falls below half open.
    pub close_event: usize,
    /// The first frame after the grasp the command rises above half open again.
    pub release_event: usize,
}

/// Finds the grasp and release in a gripper command sequence (opening, metres, open at
/// `open_m`). The grasp segment ends when the closing has finished: the first frame after the
/// close event within 5 % of the full opening of the closed level.
pub fn segment(gripper: &[f64], open_m: f64) -> Result<Segments, String> {
    let half = open_m / 2.0;
    let close_event = gripper.iter().position(|&g| g < half).ok_or("the gripper never closes (no grasp to segment at)")?;
    if close_event == 0 {
        return Err("the gripper is closed from the first frame (no approach before the grasp)".into());
    }
    let release_event =
        (close_event..gripper.len()).find(|&t| gripper[t] > half).ok_or("the gripper never opens again after the grasp (no release)")?;
    let closed = gripper[close_event..release_event].iter().copied().fold(f64::INFINITY, f64::min);
    let grasp_end = (close_event..release_event).find(|&t| gripper[t] <= closed + 0.05 * open_m).unwrap_or(close_event);
    Ok(Segments { grasp: 0..grasp_end + 1, place: grasp_end + 1..gripper.len(), close_event, release_event })
}

/// A seed prepared as a MimicGen source: its commanded path, its segments and the poses they are
/// relative to.
#[derive(Debug, Clone)]
pub struct Source {
    /// The episode's index in the seed dataset.
    pub episode_index: u64,
    /// The commanded tool-centre-point position of every frame (forward kinematics of the
    /// action's joint targets).
    pub tcp: Vec<[f64; 3]>,
    /// The commanded gripper opening of every frame.
    pub gripper: Vec<f64>,
    pub segments: Segments,
    /// The object's pose at the grasp segment's first frame.
    pub object: Pose,
    /// The target's pose at the place segment's first frame.
    pub target: Pose,
}

/// Where the object's pose, the target's position and the TCP position sit in
/// `s2s.environment_state` ([`s2s_sim::ENVIRONMENT_STATE_NAMES`]).
const OBJECT_POSE: Range<usize> = 0..7;
const TARGET_POSITION: Range<usize> = 14..17;

impl Source {
    /// Prepares `episode` (frames with world state and joint-target actions) as a source.
    pub fn prepare(episode: &Episode, episode_index: u64, ik: &mut Ik) -> Result<Source, EngineError> {
        let bad = |what: String| EngineError::BadInput(format!("seed episode {episode_index}: {what}"));
        let expected_state = s2s_sim::ENVIRONMENT_STATE_NAMES.len();
        if episode.frames.is_empty() {
            return Err(bad("has no frames".into()));
        }
        let mut tcp = Vec::with_capacity(episode.frames.len());
        let mut gripper = Vec::with_capacity(episode.frames.len());
        for (t, frame) in episode.frames.iter().enumerate() {
            if frame.environment_state.len() != expected_state {
                return Err(bad(if frame.environment_state.is_empty() {
                    "has no world state (s2s.environment_state: the object's pose per frame), which MimicGen needs to place its segments; \
                     record the seeds with `s2s seeds`"
                        .into()
                } else {
                    format!("frame {t} has {} environment-state values, not {expected_state}", frame.environment_state.len())
                }));
            }
            if frame.action.len() != ARM_JOINTS + 1 || frame.action.iter().chain(&frame.environment_state).any(|v| !v.is_finite()) {
                return Err(bad(format!("frame {t} has an action of {} values or a value that is not finite", frame.action.len())));
            }
            let mut q = [0.0; ARM_JOINTS];
            for (joint, value) in q.iter_mut().zip(&frame.action) {
                *joint = f64::from(*value);
            }
            tcp.push(ik.tcp_position(&q));
            gripper.push(f64::from(frame.action[ARM_JOINTS]));
        }
        let segments = segment(&gripper, GRIPPER_MAX_OPENING_M).map_err(bad)?;
        let state =
            |t: usize, range: Range<usize>| -> Vec<f64> { episode.frames[t].environment_state[range].iter().map(|&v| f64::from(v)).collect() };
        let object = state(segments.grasp.start, OBJECT_POSE);
        let target = state(segments.place.start, TARGET_POSITION);
        Ok(Source {
            episode_index,
            tcp,
            gripper,
            object: Pose::new([object[0], object[1], object[2]], [object[3], object[4], object[5], object[6]]),
            target: Pose::translation([target[0], target[1], target[2]]),
            segments,
        })
    }

    /// The commanded (TCP position, gripper opening) of every step of a trial that starts with
    /// the hand at `current` (gripper `current_gripper`) and the object and target at the given
    /// poses: interpolation, the moved grasp segment, interpolation, the moved place segment.
    pub fn plan(&self, current: [f64; 3], current_gripper: f64, object: &Pose, target: &Pose, interpolation_steps: usize) -> Vec<([f64; 3], f64)> {
        let to_object = object.compose(&self.object.inverse());
        let to_target = target.compose(&self.target.inverse());
        let moved = |range: Range<usize>, transform: &Pose| -> Vec<([f64; 3], f64)> {
            range.map(|t| (transform.apply(self.tcp[t]), self.gripper[t])).collect()
        };
        let grasp = moved(self.segments.grasp.clone(), &to_object);
        let place = moved(self.segments.place.clone(), &to_target);
        let mut plan = Vec::with_capacity(grasp.len() + place.len() + 2 * interpolation_steps);
        let mut from = (current, current_gripper);
        for part in [grasp, place] {
            if let Some(&(to, _)) = part.first() {
                plan.extend(interpolate(from.0, to, from.1, interpolation_steps));
            }
            if let Some(&last) = part.last() {
                from = last;
            }
            plan.extend(part);
        }
        plan
    }
}

/// `steps` positions strictly between `from` and `to`, evenly spaced, the gripper held.
fn interpolate(from: [f64; 3], to: [f64; 3], gripper: f64, steps: usize) -> impl Iterator<Item = ([f64; 3], f64)> {
    (1..=steps).map(move |k| {
        let s = k as f64 / (steps + 1) as f64;
        ([from[0] + s * (to[0] - from[0]), from[1] + s * (to[1] - from[1]), from[2] + s * (to[2] - from[2])], gripper)
    })
}

/// How trials are generated.
#[derive(Debug, Clone)]
pub struct MimicGenSettings {
    /// Successful trials wanted.
    pub episodes: usize,
    /// Trials at most.
    pub max_attempts: usize,
    pub seed: u64,
    /// Steps of each interpolation segment (MimicGen: 5).
    pub interpolation_steps: usize,
    /// Standard deviation of the Gaussian noise on every commanded position (m).
    pub action_noise_m: f64,
    pub envs: usize,
    pub threads: usize,
    /// Camera images, pixels (square).
    pub image_size: u32,
}

impl MimicGenSettings {
    pub fn validate(&self) -> Result<(), EngineError> {
        let bad = |message: String| Err(EngineError::BadInput(message));
        if self.episodes == 0 || self.episodes > 100_000 {
            return bad(format!("episodes must be 1-100000, got {}", self.episodes));
        }
        if self.max_attempts < self.episodes || self.max_attempts > 1_000_000 {
            return bad(format!("max-attempts must be at least episodes ({}) and at most 1000000, got {}", self.episodes, self.max_attempts));
        }
        if self.interpolation_steps > 1000 {
            return bad(format!("interpolation-steps must be 0-1000, got {}", self.interpolation_steps));
        }
        if !(self.action_noise_m.is_finite() && (0.0..=0.05).contains(&self.action_noise_m)) {
            return bad(format!("action-noise-m must be within 0-0.05, got {:e}", self.action_noise_m));
        }
        if !(1..=256).contains(&self.envs) {
            return bad(format!("envs must be 1-256, got {}", self.envs));
        }
        Ok(())
    }
}

/// One source's share of the trials.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct SourceStats {
    pub episode_index: u64,
    pub attempts: u64,
    pub generated: u64,
}

/// What `s2s mimicgen` reports. `attempts` counts the trials up to the last one kept (or all of
/// them when fewer than asked succeeded), so the rate does not depend on batching.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct MimicGenReport {
    pub attempts: u64,
    pub generated: u64,
    /// MimicGen's data generation rate: `generated / attempts`.
    pub generation_rate: f64,
    pub per_source: Vec<SourceStats>,
    pub interpolation_steps: usize,
    pub action_noise_m: f64,
    pub seed: u64,
}

/// A trial's plan being executed.
struct Trial {
    steps: Vec<([f64; 3], f64)>,
    next: usize,
    q: [f64; ARM_JOINTS],
    rng: Rng,
}

/// Executes MimicGen trials: the source is the request seed's draw, the plan is made from the
/// first observation (its ground-truth object and target poses, as MimicGen reads them).
struct MimicGenController {
    ik: Ik,
    sources: Vec<Source>,
    interpolation_steps: usize,
    action_noise_m: f64,
    trials: BTreeMap<usize, Trial>,
    /// The source each trial (by request seed) used.
    chosen: BTreeMap<u64, usize>,
}

impl BatchController for MimicGenController {
    fn begin(&mut self, env: usize, first: &Observation, seed: u64) {
        let mut rng = Rng::new(seed);
        let source_index = ((rng.uniform() * self.sources.len() as f64) as usize).min(self.sources.len() - 1);
        self.chosen.insert(seed, source_index);
        let source = &self.sources[source_index];
        let truth = &first.privileged;
        let object = Pose::new(truth.object_pos_m, truth.object_quat);
        let target = Pose::translation(truth.target_pos_m);
        let current_gripper = f64::from(first.state[ARM_JOINTS]);
        let steps = source.plan(truth.tcp_pos_m, current_gripper, &object, &target, self.interpolation_steps);
        self.trials.insert(env, Trial { steps, next: 0, q: truth.arm_qpos, rng });
    }

    fn act(&mut self, batch: &[(usize, &Observation)]) -> Result<Vec<Option<Vec<f32>>>, SimError> {
        Ok(batch
            .iter()
            .map(|(env, _)| {
                let trial = self.trials.get_mut(env)?;
                let &(mut position, gripper) = trial.steps.get(trial.next)?;
                trial.next += 1;
                for value in &mut position {
                    *value += self.action_noise_m * trial.rng.normal();
                }
                trial.q = self.ik.solve(&trial.q, position, 30);
                let mut action: Vec<f32> = trial.q.iter().map(|&q| q as f32).collect();
                action.push(gripper as f32);
                Some(action)
            })
            .collect())
    }
}

/// Runs MimicGen trials over an environment pool.
pub struct Generator {
    pool: EnvPool,
    controller: MimicGenController,
}

impl Generator {
    pub fn new(sim: &Arc<SimModel>, sources: Vec<Source>, settings: &MimicGenSettings) -> Result<Generator, EngineError> {
        settings.validate()?;
        if sources.is_empty() {
            return Err(EngineError::BadInput(format!("no successful seed of task '{}' to generate from", sim.task.name())));
        }
        let image_size = Some((settings.image_size, settings.image_size));
        let pool = EnvPool::new(sim.clone(), PoolConfig { envs: settings.envs, threads: settings.threads, image_size })?;
        let controller = MimicGenController {
            ik: Ik::new(sim.model.clone(), sim.arm_chain()),
            sources,
            interpolation_steps: settings.interpolation_steps,
            action_noise_m: settings.action_noise_m,
            trials: BTreeMap::new(),
            chosen: BTreeMap::new(),
        };
        Ok(Generator { pool, controller })
    }

    pub fn sources(&self) -> &[Source] {
        &self.controller.sources
    }

    /// Runs one trial per request (its seed draws the source and the noise); returns each
    /// episode, in request order, with the index of the source it used. `on_done` is told of
    /// each finished trial's success.
    pub fn run(&mut self, requests: Vec<EpisodeRequest>, mut on_done: impl FnMut(bool)) -> Result<Vec<(Episode, usize)>, EngineError> {
        let seeds: Vec<u64> = requests.iter().map(|r| r.seed).collect();
        // A trial ends with its plan (the source's length plus two interpolations).
        let episodes = run_episodes(&mut self.pool, &mut self.controller, requests, u32::MAX, |episode| on_done(episode.success() == Some(true)))?;
        self.controller.trials.clear();
        let chosen = seeds.iter().map(|seed| self.controller.chosen.remove(seed).unwrap_or(0)).collect::<Vec<_>>();
        self.controller.chosen.clear();
        Ok(episodes.into_iter().zip(chosen).collect())
    }
}

/// Prepares `seeds` (episodes of `sim`'s task with their dataset indices, read with their
/// frames) as sources; the first that cannot be one is the error.
pub fn prepare_sources(sim: &SimModel, seeds: &[(u64, Episode)]) -> Result<Vec<Source>, EngineError> {
    let mut ik = Ik::new(sim.model.clone(), sim.arm_chain());
    seeds.iter().map(|(index, episode)| Source::prepare(episode, *index, &mut ik)).collect()
}

/// Generates up to `settings.episodes` successful trials from `sources`, handing the kept ones
/// (in trial order) to `keep` a batch at a time, so a caller can append as it goes. `on_trial`
/// is told of each finished trial's success.
pub fn generate(
    sim: &Arc<SimModel>,
    sources: Vec<Source>,
    settings: &MimicGenSettings,
    mut keep: impl FnMut(&[Episode]) -> Result<(), EngineError>,
    mut on_trial: impl FnMut(bool),
) -> Result<MimicGenReport, EngineError> {
    let mut generator = Generator::new(sim, sources, settings)?;
    let mut report = MimicGenReport {
        per_source: generator.sources().iter().map(|s| SourceStats { episode_index: s.episode_index, ..SourceStats::default() }).collect(),
        interpolation_steps: settings.interpolation_steps,
        action_noise_m: settings.action_noise_m,
        seed: settings.seed,
        ..MimicGenReport::default()
    };
    let start_area = &sim.task.spec.start_area;
    let mut attempt = 0usize;
    while attempt < settings.max_attempts && (report.generated as usize) < settings.episodes {
        let round = (2 * settings.envs).min(settings.max_attempts - attempt);
        let requests: Vec<EpisodeRequest> = (attempt..attempt + round)
            .map(|index| {
                // Starts from the loop's rollout distribution: uniform over the start area.
                let seed = Rng::derive(&[settings.seed, 0x3161_C6E5, index as u64]);
                let mut rng = Rng::new(Rng::derive(&[seed, 0x57A2]));
                let start_xy_m = start_area.lerp(rng.uniform(), rng.uniform());
                EpisodeRequest { start_xy_m, seed, provenance: Provenance::unverified(Origin::Baseline, None, index as u64, start_xy_m) }
            })
            .collect();
        let mut kept = Vec::new();
        for (episode, source) in generator.run(requests, &mut on_trial)? {
            if report.generated as usize == settings.episodes {
                break;
            }
            attempt += 1;
            report.attempts += 1;
            let stats = &mut report.per_source[source];
            stats.attempts += 1;
            if episode.success() == Some(true) {
                stats.generated += 1;
                report.generated += 1;
                kept.push(episode);
            }
        }
        keep(&kept)?;
    }
    report.generation_rate = if report.attempts > 0 { report.generated as f64 / report.attempts as f64 } else { 0.0 };
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn a_pose_and_its_inverse_round_trip() {
        let half = std::f64::consts::FRAC_PI_4;
        // 90 degrees about z, then about an oblique axis, with a translation.
        let yaw = Pose::new([0.3, -0.2, 0.1], [half.cos(), 0.0, 0.0, half.sin()]);
        let oblique = Pose::new([-0.05, 0.4, 0.2], [0.9, 0.2, -0.3, 0.1]);
        for pose in [yaw, oblique, yaw.compose(&oblique)] {
            for p in [[0.0, 0.0, 0.0], [0.1, -0.7, 0.25], [1.0, 2.0, -3.0]] {
                assert!(close(pose.inverse().apply(pose.apply(p)), p));
                assert!(close(pose.apply(pose.inverse().apply(p)), p));
            }
            let identity = pose.compose(&pose.inverse());
            assert!(close(identity.position, [0.0; 3]));
            assert!((identity.rotation[0].abs() - 1.0).abs() < 1e-9);
        }
        // The yaw turns x into y.
        assert!(close(yaw.apply([1.0, 0.0, 0.0]), [0.3, 0.8, 0.1]));
        // T_new · T_src⁻¹ takes the source object's pose onto the new one.
        let source = Pose::new([0.5, -0.1, 0.04], [1.0, 0.0, 0.0, 0.0]);
        let new = Pose::new([0.42, -0.22, 0.04], [half.cos(), 0.0, 0.0, half.sin()]);
        let transform = new.compose(&source.inverse());
        assert!(close(transform.apply(source.position), new.position));
        // A point 1 cm beside the source object ends 1 cm beside the new one, turned with it.
        assert!(close(transform.apply([0.51, -0.1, 0.04]), [0.42, -0.21, 0.04]));
    }

    #[test]
    fn segmentation_finds_the_grasp_and_the_release() {
        // Open for 10 frames, closing over frames 10-14, closed (on an object) until 30, opening
        // over 30-33, open to the end.
        let open = 0.08;
        let mut gripper = vec![open; 10];
        gripper.extend([0.064, 0.048, 0.032, 0.016, 0.0]);
        gripper.extend(vec![0.0; 15]);
        gripper.extend([0.02, 0.04, 0.06, 0.08]);
        gripper.extend(vec![open; 6]);
        let segments = segment(&gripper, open).unwrap();
        assert_eq!(segments.close_event, 12, "0.032 is the first command under half open");
        assert_eq!(segments.grasp, 0..15, "the grasp segment ends when the closing has finished (frame 14)");
        assert_eq!(segments.place, 15..gripper.len());
        assert_eq!(segments.release_event, 32, "0.06 is the first command over half open after the grasp");
        // A closing that ends partly open (a command held at 0.03) ends the grasp there too.
        let partial = [vec![open; 5], vec![0.05, 0.035, 0.03, 0.03, 0.03], vec![open; 3]].concat();
        assert_eq!(segment(&partial, open).unwrap().grasp, 0..8);
        assert!(segment(&[open; 20], open).unwrap_err().contains("never closes"));
        assert!(segment(&[open, 0.0, 0.0], open).unwrap_err().contains("never opens"));
        assert!(segment(&[0.0, open], open).unwrap_err().contains("first frame"));
    }

    #[test]
    fn a_plan_moves_each_segment_with_its_reference_and_interpolates_between() {
        let source = Source {
            episode_index: 0,
            tcp: vec![[0.5, 0.0, 0.3], [0.5, 0.0, 0.1], [0.5, 0.0, 0.05], [0.5, 0.2, 0.2], [0.6, 0.3, 0.1]],
            gripper: vec![0.08, 0.08, 0.0, 0.0, 0.08],
            segments: Segments { grasp: 0..3, place: 3..5, close_event: 2, release_event: 4 },
            object: Pose::translation([0.5, 0.0, 0.04]),
            target: Pose::translation([0.6, 0.3, 0.0]),
        };
        let object = Pose::translation([0.4, -0.1, 0.04]);
        let target = Pose::translation([0.6, 0.3, 0.0]);
        let plan = source.plan([0.45, 0.0, 0.32], 0.08, &object, &target, 1);
        assert_eq!(plan.len(), 5 + 2);
        // Interpolation halfway from the hand to the moved first pose.
        assert!(close(plan[0].0, [0.425, -0.05, 0.31]));
        // The grasp segment moved by the object's shift.
        assert!(close(plan[1].0, [0.4, -0.1, 0.3]));
        assert!(close(plan[3].0, [0.4, -0.1, 0.05]));
        assert_eq!(plan[3].1, 0.0);
        // Then halfway to the place segment, gripper held closed; the place segment unmoved.
        assert!(close(plan[4].0, [0.45, 0.05, 0.125]));
        assert_eq!(plan[4].1, 0.0);
        assert!(close(plan[5].0, [0.5, 0.2, 0.2]));
        assert!(close(plan[6].0, [0.6, 0.3, 0.1]));
        assert_eq!(plan[6].1, 0.08);
    }
}
