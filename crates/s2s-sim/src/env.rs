//! One simulated environment: a task's scene, its state, its cameras and its outcome.

use std::sync::Arc;

use mujoco_rs::prelude::*;
pub use s2s_data::InitialState;
use s2s_data::{Image, Outcome};

use crate::SimError;
pub use crate::render::Cameras;
use crate::task::Task;

pub use crate::robot::{ACTION_DIM, ARM_JOINTS, CAMERAS, GRIPPER_MAX_OPENING_M, STATE_DIM};
/// A start pose with the hand above the table, pointing down (refined by IK at load time).
const HOME_GUESS_QPOS: [f64; ARM_JOINTS] = [0.0, -0.2, 0.0, -2.3, 0.0, 2.1, 0.785];
/// Smallest camera image side.
/// Largest magnitude of a restored state's values: no joint of a tabletop scene sits 1000 rad or
/// 1000 m from its origin, nor moves that fast.
pub const MAX_STATE_MAGNITUDE: f64 = 1e3;
pub const MIN_IMAGE_SIDE: u32 = 16;
pub use crate::robot::ROBOT_TYPE;
/// Where the home pose puts the tool centre point (m, world frame).
pub const HOME_TCP_M: [f64; 3] = [0.45, 0.0, 0.32];

/// A task's model with the ids everything else needs, shared by all environments.
pub struct SimModel {
    pub task: Task,
    pub model: Arc<MjModel>,
    pub arm_qpos_adr: [usize; ARM_JOINTS],
    pub arm_dof_adr: [usize; ARM_JOINTS],
    pub arm_range: [[f64; 2]; ARM_JOINTS],
    pub finger_qpos_adr: [usize; 2],
    pub arm_actuators: [usize; ARM_JOINTS],
    pub finger_actuators: [usize; 2],
    pub object_qpos_adr: usize,
    pub object_dof_adr: usize,
    /// The body the object's free joint moves (its geoms are the object's).
    pub object_body: usize,
    pub target_site: usize,
    pub tcp_site: usize,
    pub upright_body: Option<usize>,
    pub table_geom: usize,
    /// Geoms of the robot's bodies (for table-contact counting).
    pub robot_body_root: usize,
    pub camera_ids: [usize; 2],
    pub substeps: u32,
    pub home_qpos: [f64; ARM_JOINTS],
}

impl SimModel {
    pub fn load(task: Task) -> Result<Arc<SimModel>, SimError> {
        let model = task.load_model()?;
        let scene = task.spec.scene.display().to_string();
        let missing =
            |kind: &str, name: &str| SimError::BadScene { path: scene.clone().into(), message: format!("the scene has no {kind} named '{name}'") };
        let id = |kind: MjtObjBase, label: &str, name: &str| model.name_to_id(kind, name).ok_or_else(|| missing(label, name));
        let joint = |name: &str| id(MjtObjBase::mjOBJ_JOINT, "joint", name);
        let mut arm_qpos_adr = [0; ARM_JOINTS];
        let mut arm_dof_adr = [0; ARM_JOINTS];
        let mut arm_range = [[0.0; 2]; ARM_JOINTS];
        let mut arm_actuators = [0; ARM_JOINTS];
        for i in 0..ARM_JOINTS {
            let j = joint(&format!("joint{}", i + 1))?;
            arm_qpos_adr[i] = model.jnt_qposadr()[j] as usize;
            arm_dof_adr[i] = model.jnt_dofadr()[j] as usize;
            arm_range[i] = model.jnt_range()[j];
            arm_actuators[i] = id(MjtObjBase::mjOBJ_ACTUATOR, "actuator", &format!("act{}", i + 1))?;
        }
        let finger_l = joint("finger_left")?;
        let finger_r = joint("finger_right")?;
        let object_joint = joint("object")?;
        let control_hz = f64::from(task.spec.control_hz);
        let timestep = model.ffi().opt.timestep;
        let spec_path = match &task.source {
            crate::task::TaskSource::File(path) => path.clone(),
            crate::task::TaskSource::Builtin(name) => format!("<built-in>/tasks/{name}/task.toml").into(),
        };
        let bad_spec = move |message: String| SimError::BadTaskSpec { path: spec_path.clone(), message };
        if !(timestep.is_finite() && timestep > 0.0) {
            return Err(bad_spec(format!("the scene's timestep {timestep} is not positive")));
        }
        let physics_hz = 1.0 / timestep;
        if control_hz > physics_hz {
            return Err(bad_spec(format!("control-hz {control_hz} is faster than the scene's physics ({physics_hz:.0} Hz, <option timestep>)")));
        }
        let substeps = (physics_hz / control_hz).round().max(1.0) as u32;
        let upright_body = match &task.spec.success.upright_body {
            Some(name) => Some(id(MjtObjBase::mjOBJ_BODY, "body", name)?),
            None => None,
        };
        let sim = SimModel {
            arm_qpos_adr,
            arm_dof_adr,
            arm_range,
            finger_qpos_adr: [model.jnt_qposadr()[finger_l] as usize, model.jnt_qposadr()[finger_r] as usize],
            arm_actuators,
            finger_actuators: [
                id(MjtObjBase::mjOBJ_ACTUATOR, "actuator", "act_finger_left")?,
                id(MjtObjBase::mjOBJ_ACTUATOR, "actuator", "act_finger_right")?,
            ],
            object_qpos_adr: model.jnt_qposadr()[object_joint] as usize,
            object_dof_adr: model.jnt_dofadr()[object_joint] as usize,
            object_body: model.jnt_bodyid()[object_joint] as usize,
            target_site: id(MjtObjBase::mjOBJ_SITE, "site", "target")?,
            tcp_site: id(MjtObjBase::mjOBJ_SITE, "site", "tcp")?,
            upright_body,
            table_geom: id(MjtObjBase::mjOBJ_GEOM, "geom", "table")?,
            robot_body_root: id(MjtObjBase::mjOBJ_BODY, "body", "link0")?,
            camera_ids: [id(MjtObjBase::mjOBJ_CAMERA, "camera", CAMERAS[0])?, id(MjtObjBase::mjOBJ_CAMERA, "camera", CAMERAS[1])?],
            substeps,
            home_qpos: HOME_GUESS_QPOS,
            task,
            model: Arc::new(model),
        };
        // Every start must be within the arm's reach (in the table plane, from its base).
        let base = sim.base_position();
        for corner in sim.task.spec.start_area.corners() {
            let reach = ((corner[0] - base[0]).powi(2) + (corner[1] - base[1]).powi(2)).sqrt();
            if !(crate::task::MIN_REACH_M..=crate::task::MAX_REACH_M).contains(&reach) {
                return Err(bad_spec(format!(
                    "start-area corner ({:.3}, {:.3}) is {reach:.3} m from the arm's base; starts must be {}-{} m away",
                    corner[0],
                    corner[1],
                    crate::task::MIN_REACH_M,
                    crate::task::MAX_REACH_M
                )));
            }
        }
        let home_qpos = crate::ik::Ik::new(sim.model.clone(), sim.arm_chain()).solve(&sim.home_qpos, HOME_TCP_M, 200);
        Ok(Arc::new(SimModel { home_qpos, ..sim }))
    }

    /// What inverse kinematics needs of the arm (joints, limits, the TCP site, the home posture).
    pub fn arm_chain(&self) -> crate::ik::ArmChain {
        crate::ik::ArmChain {
            qpos_adr: self.arm_qpos_adr,
            dof_adr: self.arm_dof_adr,
            range: self.arm_range,
            tcp_site: self.tcp_site,
            posture: self.home_qpos,
        }
    }

    /// The LeRobot features of episodes recorded in this task at `width` x `height`.
    pub fn dataset_features(&self, width: u32, height: u32) -> s2s_data::DatasetFeatures {
        let mut names: Vec<String> = (1..=ARM_JOINTS).map(|i| format!("joint{i}")).collect();
        names.push("gripper_opening_m".into());
        s2s_data::DatasetFeatures {
            fps: self.control_hz(),
            robot_type: ROBOT_TYPE.into(),
            cameras: CAMERAS.iter().map(|c| c.to_string()).collect(),
            image_height: height,
            image_width: width,
            state_names: names.clone(),
            action_names: names,
            environment_state_names: ENVIRONMENT_STATE_NAMES.iter().map(|n| n.to_string()).collect(),
            world_state: Default::default(),
        }
    }

    pub fn control_hz(&self) -> u32 {
        self.task.spec.control_hz
    }

    /// The arm base's position in the world (its body chain's offsets; parents are unrotated in
    /// the scenes the task format allows).
    pub fn base_position(&self) -> [f64; 3] {
        let mut position = [0.0; 3];
        let mut body = self.robot_body_root;
        while body != 0 {
            let offset = self.model.body_pos()[body];
            for axis in 0..3 {
                position[axis] += offset[axis];
            }
            body = self.model.body_parentid()[body] as usize;
        }
        position
    }

    /// Whether cameras can render (and video can store) `width` x `height`: even sides (H.264
    /// yuv420p), at least 16 pixels, within the scene's offscreen buffer.
    pub fn check_image_size(&self, width: u32, height: u32) -> Result<(), SimError> {
        let global = &self.model.vis().global;
        let (max_width, max_height) = (global.offwidth.max(0) as u32, global.offheight.max(0) as u32);
        if width < MIN_IMAGE_SIDE
            || height < MIN_IMAGE_SIDE
            || !width.is_multiple_of(2)
            || !height.is_multiple_of(2)
            || width > max_width
            || height > max_height
        {
            return Err(SimError::BadImageSize { width, height, max_width, max_height });
        }
        Ok(())
    }

    fn is_robot_geom(&self, geom: usize) -> bool {
        let body = self.model.geom_bodyid()[geom] as usize;
        self.model.body_rootid()[body] as usize == self.robot_body_root
    }

    fn is_object_geom(&self, geom: usize) -> bool {
        self.model.geom_bodyid()[geom] as usize == self.object_body
    }

    /// The size of a saved simulator state ([`InitialState`]): nq and nv.
    pub fn state_sizes(&self) -> (usize, usize) {
        (self.model.ffi().nq as usize, self.model.ffi().nv as usize)
    }
}

/// What the policy and the expert see at one control step. `privileged` is the simulator's
/// ground truth, used by the scripted expert and recorded into outcomes, never by policies.
#[derive(Debug, Clone)]
pub struct Observation {
    pub step: u32,
    pub images: Vec<Image>,
    pub state: Vec<f32>,
    pub privileged: Privileged,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Privileged {
    pub object_pos_m: [f64; 3],
    /// The object's orientation, a unit quaternion (w, x, y, z).
    pub object_quat: [f64; 4],
    pub target_pos_m: [f64; 3],
    pub tcp_pos_m: [f64; 3],
    /// The tool centre point's orientation, a unit quaternion (w, x, y, z).
    pub tcp_quat: [f64; 4],
    pub arm_qpos: [f64; ARM_JOINTS],
}

/// Names of the values of `s2s.environment_state`, in order.
pub const ENVIRONMENT_STATE_NAMES: [&str; 17] = [
    "object_x_m",
    "object_y_m",
    "object_z_m",
    "object_qw",
    "object_qx",
    "object_qy",
    "object_qz",
    "tcp_x_m",
    "tcp_y_m",
    "tcp_z_m",
    "tcp_qw",
    "tcp_qx",
    "tcp_qy",
    "tcp_qz",
    "target_x_m",
    "target_y_m",
    "target_z_m",
];

impl Privileged {
    /// The world state recorded with every frame (`s2s.environment_state`): the object's
    /// pose, the tool centre point's pose and the target's position, as [`ENVIRONMENT_STATE_NAMES`].
    pub fn environment_state(&self) -> Vec<f32> {
        let mut values = Vec::with_capacity(ENVIRONMENT_STATE_NAMES.len());
        values.extend(self.object_pos_m.iter().chain(&self.object_quat));
        values.extend(self.tcp_pos_m.iter().chain(&self.tcp_quat));
        values.extend(self.target_pos_m.iter());
        values.into_iter().map(|&v| v as f32).collect()
    }
}

/// The unit quaternion (w, x, y, z) of a row-major rotation matrix.
pub fn quat_of_matrix(m: &[f64; 9]) -> [f64; 4] {
    let trace = m[0] + m[4] + m[8];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [0.25 * s, (m[7] - m[5]) / s, (m[2] - m[6]) / s, (m[3] - m[1]) / s]
    } else if m[0] > m[4] && m[0] > m[8] {
        let s = (1.0 + m[0] - m[4] - m[8]).sqrt() * 2.0;
        [(m[7] - m[5]) / s, 0.25 * s, (m[1] + m[3]) / s, (m[2] + m[6]) / s]
    } else if m[4] > m[8] {
        let s = (1.0 + m[4] - m[0] - m[8]).sqrt() * 2.0;
        [(m[2] - m[6]) / s, (m[1] + m[3]) / s, 0.25 * s, (m[5] + m[7]) / s]
    } else {
        let s = (1.0 + m[8] - m[0] - m[4]).sqrt() * 2.0;
        [(m[3] - m[1]) / s, (m[2] + m[6]) / s, (m[5] + m[7]) / s, 0.25 * s]
    };
    // One sign for each rotation: w >= 0.
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| sign * v / norm)
}

/// Tracks, step by step, what the outcome needs (speeds, drops, contacts).
#[derive(Debug, Clone, Default)]
struct OutcomeTracker {
    lifted: bool,
    dropped: bool,
    table_contact_steps: u32,
    /// Consecutive control steps (ending now) where the object was slow.
    slow_steps: u32,
    /// The first step where the success predicate held (the episode is a success from then on).
    first_success: Option<u32>,
    /// Whether some part of the robot touches the object now.
    object_touched: bool,
}

/// One environment: its own MjData on the shared model.
pub struct Env {
    sim: Arc<SimModel>,
    data: MjData<Arc<MjModel>>,
    step: u32,
    tracker: OutcomeTracker,
}

impl Env {
    pub fn new(sim: Arc<SimModel>) -> Env {
        let data = MjData::new(sim.model.clone());
        let mut env = Env { sim, data, step: 0, tracker: OutcomeTracker::default() };
        // `reset` derives everything from the model; nothing can fail for a loaded SimModel.
        env.reset([0.5, 0.0]);
        env
    }

    pub fn sim(&self) -> &Arc<SimModel> {
        &self.sim
    }

    /// Puts the robot at home with the gripper open and the object at `start_xy_m`, at rest.
    pub fn reset(&mut self, start_xy_m: [f64; 2]) {
        let sim = &*self.sim;
        self.data.reset();
        let rest_z = sim.task.spec.start_area.rest_z_m;
        {
            let qpos = self.data.qpos_mut();
            for i in 0..ARM_JOINTS {
                qpos[sim.arm_qpos_adr[i]] = sim.home_qpos[i];
            }
            for adr in sim.finger_qpos_adr {
                qpos[adr] = GRIPPER_MAX_OPENING_M / 2.0;
            }
            let o = sim.object_qpos_adr;
            qpos[o..o + 7].copy_from_slice(&[start_xy_m[0], start_xy_m[1], rest_z, 1.0, 0.0, 0.0, 0.0]);
        }
        let mut home_action = [0.0f32; ACTION_DIM];
        for i in 0..ARM_JOINTS {
            home_action[i] = sim.home_qpos[i] as f32;
        }
        home_action[ARM_JOINTS] = GRIPPER_MAX_OPENING_M as f32;
        self.apply_action(&home_action);
        self.data.forward();
        self.step = 0;
        self.tracker = OutcomeTracker::default();
    }

    fn apply_action(&mut self, action: &[f32]) {
        let sim = &*self.sim;
        let ctrl = self.data.ctrl_mut();
        for i in 0..ARM_JOINTS {
            let [low, high] = sim.arm_range[i];
            ctrl[sim.arm_actuators[i]] = f64::from(action[i]).clamp(low, high);
        }
        let half_opening = (f64::from(action[ARM_JOINTS]) / 2.0).clamp(0.0, GRIPPER_MAX_OPENING_M / 2.0);
        for actuator in sim.finger_actuators {
            ctrl[actuator] = half_opening;
        }
    }

    /// Applies `action` (absolute joint targets + gripper opening) for one control period; an
    /// action of the wrong length or with a value that is not finite is refused, nothing done.
    pub fn step(&mut self, action: &[f32]) -> Result<(), SimError> {
        check_action(action)?;
        self.apply_action(action);
        for _ in 0..self.sim.substeps {
            self.data.step();
        }
        self.step += 1;
        self.track();
        Ok(())
    }

    fn track(&mut self) {
        let sim = &*self.sim;
        let spec = &sim.task.spec;
        let object = self.object_pos();
        let target = self.target_pos();
        let rest_z = spec.start_area.rest_z_m;
        let xy_dist = ((object[0] - target[0]).powi(2) + (object[1] - target[1]).powi(2)).sqrt();
        if object[2] > rest_z + 0.05 {
            self.tracker.lifted = true;
        }
        if self.tracker.lifted && object[2] < rest_z + 0.01 && xy_dist > spec.success.xy_radius_m {
            self.tracker.dropped = true;
        }
        let touching_table = self.data.contact().iter().any(|contact| {
            let (g1, g2) = (contact.geom1 as usize, contact.geom2 as usize);
            (g1 == sim.table_geom && sim.is_robot_geom(g2)) || (g2 == sim.table_geom && sim.is_robot_geom(g1))
        });
        if touching_table {
            self.tracker.table_contact_steps += 1;
        }
        self.tracker.object_touched = self.data.contact().iter().any(|contact| {
            let (g1, g2) = (contact.geom1 as usize, contact.geom2 as usize);
            (sim.is_object_geom(g1) && sim.is_robot_geom(g2)) || (sim.is_object_geom(g2) && sim.is_robot_geom(g1))
        });
        let qvel = self.data.qvel();
        let d = sim.object_dof_adr;
        let linear = norm3(&qvel[d..d + 3]);
        let angular = norm3(&qvel[d + 3..d + 6]);
        let slow = linear < spec.success.max_linear_speed_m_per_s && angular < spec.success.max_angular_speed_rad_per_s;
        self.tracker.slow_steps = if slow { self.tracker.slow_steps + 1 } else { 0 };
        if self.tracker.first_success.is_none() && self.success_now() {
            self.tracker.first_success = Some(self.step);
        }
    }

    /// The success predicate on the current state (see [`crate::task::SuccessSpec`]): placed,
    /// released, at rest, and upright where the task names a body.
    pub fn success_now(&self) -> bool {
        let spec = &self.sim.task.spec.success;
        let object = self.object_pos();
        let target = self.target_pos();
        let xy_dist = ((object[0] - target[0]).powi(2) + (object[1] - target[1]).powi(2)).sqrt();
        let dz = object[2] - target[2];
        let placed = xy_dist < spec.xy_radius_m && dz > spec.dz_min_m && dz < spec.dz_max_m;
        let stable_steps = (spec.stable_secs * f64::from(self.sim.control_hz())).ceil() as u32;
        let at_rest = self.tracker.slow_steps >= stable_steps.max(1);
        let released = !self.tracker.object_touched && self.gripper_opening() >= spec.min_gripper_opening_m;
        let upright = self.sim.upright_body.is_none_or(|body| {
            // The body's z axis in world coordinates is the last column of xmat.
            let xmat = self.data.xmat()[body];
            xmat[8] > 20f64.to_radians().cos()
        });
        placed && released && at_rest && upright
    }

    pub fn step_index(&self) -> u32 {
        self.step
    }

    pub fn object_pos(&self) -> [f64; 3] {
        let q = &self.data.qpos()[self.sim.object_qpos_adr..];
        [q[0], q[1], q[2]]
    }

    pub fn target_pos(&self) -> [f64; 3] {
        self.data.site_xpos()[self.sim.target_site]
    }

    /// The fingertips' separation (m).
    pub fn gripper_opening(&self) -> f64 {
        let qpos = self.data.qpos();
        self.sim.finger_qpos_adr.iter().map(|&adr| qpos[adr]).sum()
    }

    /// The simulator's full state (for [`Env::restore`]).
    pub fn save_state(&self) -> InitialState {
        InitialState { qpos: self.data.qpos().to_vec(), qvel: self.data.qvel().to_vec() }
    }

    /// Puts the simulator into a saved start state (an episode's recorded `InitialState`): the
    /// episode then replays exactly from its recorded actions. The controls hold the arm where
    /// it is and the gripper at its opening, as after [`Env::reset`]. Every value must be finite
    /// and within [`MAX_STATE_MAGNITUDE`].
    pub fn restore(&mut self, state: &InitialState) -> Result<(), SimError> {
        let (nq, nv) = self.sim.state_sizes();
        if state.qpos.len() != nq || state.qvel.len() != nv || state.qpos.iter().chain(&state.qvel).any(|v| !v.is_finite()) {
            return Err(SimError::BadState(format!(
                "an initial state needs {nq} qpos and {nv} qvel values, all finite; got {} and {}",
                state.qpos.len(),
                state.qvel.len()
            )));
        }
        // Finite is not enough: MuJoCo meets a qpos of 1e308 with a warning and resets the state,
        // and the episode would then be judged from a start it never had.
        if let Some(value) = state.qpos.iter().chain(&state.qvel).find(|v| v.abs() > MAX_STATE_MAGNITUDE) {
            return Err(SimError::BadState(format!(
                "an initial state holds {value:e}; joint positions (rad, m) and velocities must be within +-{MAX_STATE_MAGNITUDE}"
            )));
        }
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(&state.qpos);
        self.data.qvel_mut().copy_from_slice(&state.qvel);
        let sim = &*self.sim;
        let mut hold = [0.0f32; ACTION_DIM];
        for i in 0..ARM_JOINTS {
            hold[i] = state.qpos[sim.arm_qpos_adr[i]] as f32;
        }
        hold[ARM_JOINTS] = sim.finger_qpos_adr.iter().map(|&adr| state.qpos[adr]).sum::<f64>() as f32;
        self.apply_action(&hold);
        self.data.forward();
        self.step = 0;
        self.tracker = OutcomeTracker::default();
        Ok(())
    }

    pub fn state(&self) -> Vec<f32> {
        let qpos = self.data.qpos();
        let mut state: Vec<f32> = self.sim.arm_qpos_adr.iter().map(|&adr| qpos[adr] as f32).collect();
        let opening: f64 = self.sim.finger_qpos_adr.iter().map(|&adr| qpos[adr]).sum();
        state.push(opening as f32);
        state
    }

    pub fn privileged(&self) -> Privileged {
        let qpos = self.data.qpos();
        let mut arm_qpos = [0.0; ARM_JOINTS];
        for i in 0..ARM_JOINTS {
            arm_qpos[i] = qpos[self.sim.arm_qpos_adr[i]];
        }
        let o = self.sim.object_qpos_adr;
        Privileged {
            object_pos_m: self.object_pos(),
            object_quat: [qpos[o + 3], qpos[o + 4], qpos[o + 5], qpos[o + 6]],
            target_pos_m: self.target_pos(),
            tcp_pos_m: self.data.site_xpos()[self.sim.tcp_site],
            tcp_quat: quat_of_matrix(&self.data.site_xmat()[self.sim.tcp_site]),
            arm_qpos,
        }
    }

    /// The current observation, rendering through `cameras` when given (else no images).
    pub fn observe(&mut self, cameras: Option<&mut Cameras>) -> Result<Observation, SimError> {
        let images = match cameras {
            Some(cameras) => cameras.render(&mut self.data)?,
            None => Vec::new(),
        };
        Ok(Observation { step: self.step, images, state: self.state(), privileged: self.privileged() })
    }

    /// How the episode stands now (final when called after the last step). It is a success once
    /// the predicate has held at some step, whatever followed (as benchmarks that end an episode
    /// at its success count it): a policy that places and releases the object and then drifts
    /// above the box, where no demonstration shows it what to do, still did the task.
    pub fn outcome(&self) -> Outcome {
        let success = self.tracker.first_success.is_some();
        Outcome {
            success,
            final_object_pos_m: self.object_pos(),
            target_pos_m: self.target_pos(),
            dropped: self.tracker.dropped,
            table_contact_steps: self.tracker.table_contact_steps,
            success_step: self.tracker.first_success,
        }
    }
}

/// Whether `action` is one this robot takes: [`ACTION_DIM`] finite values.
pub fn check_action(action: &[f32]) -> Result<(), SimError> {
    if action.len() != ACTION_DIM {
        return Err(SimError::BadAction(format!(
            "an action has {} values; this robot takes {ACTION_DIM} ({ARM_JOINTS} joint targets in rad, then the gripper opening in m)",
            action.len()
        )));
    }
    if let Some(i) = action.iter().position(|v| !v.is_finite()) {
        return Err(SimError::BadAction(format!("action value {i} is {}, not a finite number", action[i])));
    }
    Ok(())
}

fn norm3(v: &[f64]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_object_position_is_where_the_data_crate_reads_it() {
        assert_eq!(ENVIRONMENT_STATE_NAMES[s2s_data::OBJECT_POSITION], ["object_x_m", "object_y_m", "object_z_m"]);
        assert_eq!(ENVIRONMENT_STATE_NAMES[s2s_data::TCP_POSITION], ["tcp_x_m", "tcp_y_m", "tcp_z_m"]);
        assert!((f64::from(s2s_data::GRASP_CLOSING_M) - GRIPPER_MAX_OPENING_M / 2.0).abs() < 1e-6);
    }
}
