//! The in-memory episode: what a robot saw and did, where it came from, how it ended.

use serde::{Deserialize, Serialize};

/// An RGB image, row-major, 3 bytes per pixel, top row first.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn new(width: u32, height: u32, rgb: Vec<u8>) -> Self {
        debug_assert_eq!(rgb.len(), (width * height * 3) as usize);
        Self { width, height, rgb }
    }

    pub fn black(width: u32, height: u32) -> Self {
        Self::new(width, height, vec![0; (width * height * 3) as usize])
    }

    /// Places `images` left to right into one image (all must share a height).
    pub fn side_by_side(images: &[&Image]) -> Image {
        let height = images.first().map_or(0, |image| image.height);
        let width: u32 = images.iter().map(|image| image.width).sum();
        let mut rgb = Vec::with_capacity((width * height * 3) as usize);
        for row in 0..height as usize {
            for image in images {
                let stride = image.width as usize * 3;
                rgb.extend_from_slice(&image.rgb[row * stride..(row + 1) * stride]);
            }
        }
        Image::new(width, height, rgb)
    }
}

/// One control step: the observation and the action taken from it.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// One image per camera, in the order of [`Episode::cameras`].
    pub images: Vec<Image>,
    /// Joint positions (rad) then gripper opening (m).
    pub state: Vec<f32>,
    /// Absolute joint-position targets (rad) then gripper opening target (m).
    pub action: Vec<f32>,
    /// The world's state the simulator knows (`s2s.environment_state`: object pose,
    /// tool-centre-point pose, target position); empty in datasets without that feature.
    pub environment_state: Vec<f32>,
    pub timestamp_secs: f32,
}

/// Who produced an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Origin {
    /// A seed demonstration (scripted expert standing in for a human).
    Seed,
    /// A scripted-expert episode that is not a seed (e.g. a reference dataset).
    Expert,
    /// A rollout of the collector policy.
    Collector,
    /// A rollout of a baseline data generator.
    Baseline,
}

impl Origin {
    pub fn as_str(self) -> &'static str {
        match self {
            Origin::Seed => "seed",
            Origin::Expert => "expert",
            Origin::Collector => "collector",
            Origin::Baseline => "baseline",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        [Origin::Seed, Origin::Expert, Origin::Collector, Origin::Baseline].into_iter().find(|origin| origin.as_str() == text)
    }
}

/// The simulator's state at an episode's start (MuJoCo's `qpos` and `qvel`, in the scene's
/// order): with the recorded actions, enough to replay the episode exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InitialState {
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
}

/// Where an episode came from; stored with it in the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    pub origin: Origin,
    /// The self-evolution iteration that produced it (seeds: none).
    pub iteration: Option<u32>,
    /// Its number among the episodes its stage asked for: the rollout's index within its
    /// iteration and task, a seed's corner, an expert episode's position in its batch. (The
    /// randomness of the episode is derived from the run's seed and this index.)
    pub rollout_index: u64,
    /// The object's start position on the table (m, world frame).
    pub start_xy_m: [f64; 2],
    /// The verifier's score (0-10), when it was verified.
    pub verdict_score: Option<f32>,
    /// Whether the verifier admitted it, when it was verified.
    pub verdict_admitted: Option<bool>,
    /// The simulator's state at its start, when it was recorded in simulation.
    pub initial_state: Option<InitialState>,
}

impl Provenance {
    /// A new, not yet verified episode's provenance.
    pub fn unverified(origin: Origin, iteration: Option<u32>, rollout_index: u64, start_xy_m: [f64; 2]) -> Provenance {
        Provenance { origin, iteration, rollout_index, start_xy_m, verdict_score: None, verdict_admitted: None, initial_state: None }
    }
}

/// How an episode ended, measured by the simulator (privileged information), recorded so that
/// verification and metrics can run offline on a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// Whether the task's success predicate held at some step of the episode.
    pub success: bool,
    /// The object's final position (m, world frame).
    pub final_object_pos_m: [f64; 3],
    /// The target's position (m, world frame).
    pub target_pos_m: [f64; 3],
    /// Whether the object fell from the gripper while carried (lifted, then dropped away from
    /// the target).
    pub dropped: bool,
    /// Number of control steps where the arm touched the table.
    pub table_contact_steps: u32,
    /// The first control step at which the success predicate held, if any.
    pub success_step: Option<u32>,
}

/// One demonstration or rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The task's name (e.g. `cylinder-to-box`).
    pub task: String,
    /// The natural-language instruction.
    pub instruction: String,
    /// Control rate (frames per second).
    pub fps: u32,
    /// Camera names, in the order of [`Frame::images`].
    pub cameras: Vec<String>,
    pub frames: Vec<Frame>,
    pub provenance: Provenance,
    pub outcome: Option<Outcome>,
}

impl Episode {
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The action trajectory as rows of f64.
    pub fn actions(&self) -> Vec<Vec<f64>> {
        self.frames.iter().map(|frame| frame.action.iter().map(|&v| f64::from(v)).collect()).collect()
    }

    pub fn success(&self) -> Option<bool> {
        self.outcome.as_ref().map(|outcome| outcome.success)
    }

    /// How far (m, horizontally) the tool centre point is from the object's centre when the
    /// gripper starts to close on it ([`grasp_offset_xy_m`]).
    pub fn grasp_offset_m(&self) -> Option<f64> {
        self.grasp_offset_xy_m().map(|[x, y]| x.hypot(y))
    }

    /// [`grasp_offset_xy_m`] of this episode's frames.
    pub fn grasp_offset_xy_m(&self) -> Option<[f64; 2]> {
        let frame = self.frames.iter().find(|frame| closing(&frame.action))?;
        offset_in(&frame.environment_state)
    }

    /// [`slide_before_lift_m`] of this episode's frames.
    pub fn slide_before_lift_m(&self) -> Option<f64> {
        slide_before_lift_m(self.frames.iter().map(|frame| frame.environment_state.as_slice()))
    }
}

fn closing(action: &[f32]) -> bool {
    action.last().is_some_and(|&g| g < GRASP_CLOSING_M)
}

/// The frame at which the grasp begins: the first whose gripper command (an action's last value)
/// falls below [`GRASP_CLOSING_M`]; `None` when the gripper never closes.
pub fn grasp_frame(actions: &[Vec<f32>]) -> Option<usize> {
    actions.iter().position(|action| closing(action))
}

/// The tool centre point's position minus the object's (m, world x and y) in one frame's
/// environment state; `None` without both positions.
pub fn offset_in(environment_state: &[f32]) -> Option<[f64; 2]> {
    let object = environment_state.get(OBJECT_POSITION)?;
    let tcp = environment_state.get(TCP_POSITION)?;
    let offset = [f64::from(tcp[0] - object[0]), f64::from(tcp[1] - object[1])];
    offset.iter().all(|v| v.is_finite()).then_some(offset)
}

/// The tool centre point's position minus the object's (m, world x and y) when the gripper
/// starts to close: at the first frame whose gripper command (an action's last value) falls
/// below [`GRASP_CLOSING_M`]. The scripted expert closes on the object's axis (under 0.5 mm);
/// a grasp 1 cm off it shoves or pinches the object (docs/EXPERIMENTS.md, "A grasp that shoves the object").
/// `None` when the gripper never closes, or without the positions in `environment_state`
/// ([`OBJECT_POSITION`], [`TCP_POSITION`]). `actions` and `environment_states` are an
/// episode's rows, frame by frame.
pub fn grasp_offset_xy_m(actions: &[Vec<f32>], environment_states: &[Vec<f32>]) -> Option<[f64; 2]> {
    offset_in(environment_states.get(grasp_frame(actions)?)?)
}

/// How far (m) the object slid across the table before it was first lifted: the horizontal
/// distance from its position at the first frame to its position at the first frame where it
/// stands [`LIFTED_M`] above its start (the last frame where it never does). A clean grasp
/// closes around the object and lifts it where it stood; a grasp off its centre shoves it
/// first. `None` without the object's position in `environment_state` ([`OBJECT_POSITION`])
/// or without frames.
pub fn slide_before_lift_m<'a>(mut environment_states: impl Iterator<Item = &'a [f32]>) -> Option<f64> {
    let position = |state: &[f32]| state.get(OBJECT_POSITION).map(|p| p.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
    let start = position(environment_states.next()?)?;
    let mut at_lift = start.clone();
    for state in environment_states {
        at_lift = position(state)?;
        if at_lift[2] > start[2] + LIFTED_M {
            break;
        }
    }
    let slide = ((at_lift[0] - start[0]).powi(2) + (at_lift[1] - start[1]).powi(2)).sqrt();
    slide.is_finite().then_some(slide)
}

/// Where the object's position (x, y, z in m, world frame) sits in a frame's
/// `environment_state`: its first three values, as the simulator writes them (s2s-sim's
/// `ENVIRONMENT_STATE_NAMES` begin `object_x_m`, `object_y_m`, `object_z_m`).
pub const OBJECT_POSITION: std::ops::Range<usize> = 0..3;

/// The height (m) above its start at which the object counts as lifted.
pub const LIFTED_M: f64 = 0.01;

/// Where the tool centre point's position (x, y, z in m, world frame) sits in a frame's
/// `environment_state` (s2s-sim's `ENVIRONMENT_STATE_NAMES`: `tcp_x_m`, `tcp_y_m`, `tcp_z_m`).
pub const TCP_POSITION: std::ops::Range<usize> = 7..10;

/// The grasp begins at the first frame whose gripper command (an action's last value, the
/// fingers' commanded opening in m) falls below this: half the built-in gripper's 8 cm.
pub const GRASP_CLOSING_M: f32 = 0.04;
