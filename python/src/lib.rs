//! `seed2scale._native`: the Rust simulator behind the Python package. A `Pool` is an
//! [`EnvPool`] of one task (one environment for a Gymnasium `Env`, N for a vector of them); it
//! resets, steps and renders in Rust threads and hands observations back as plain Python values
//! (the package turns the image bytes into numpy arrays without copying them again).
//!
//! `expert_episode` runs the engine's own scripted expert through `run_episodes`, so the Python
//! tests can check that stepping from Python gives the episode the Rust side records.
//!
//! A `Recorder` records episodes that Python drives (a controller, a person at a keyboard) in
//! one environment and writes them with the engine's own dataset writer, as the seeds `s2s run
//! --seeds` starts from; an `Arm` gives such controllers the task arm's kinematics.

use std::path::PathBuf;
use std::sync::Arc;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use s2s_data::{Episode, Frame, LeRobotDataset, Origin, Provenance};
use s2s_sim::env::{ARM_JOINTS, GRIPPER_MAX_OPENING_M};
use s2s_sim::ik::Ik;
use s2s_sim::{ACTION_DIM, CAMERAS, EnvPool, EpisodeRequest, ExpertController, Observation, PoolConfig, SimError, SimModel, Task, run_episodes};

/// Bad input (an unknown task, a malformed scene, a bad action) is a ValueError naming it; a
/// failure while running (the renderer, a worker) a RuntimeError.
fn to_py(error: SimError) -> PyErr {
    match error {
        SimError::UnknownTask { .. }
        | SimError::BadTaskSpec { .. }
        | SimError::BadScene { .. }
        | SimError::BadImageSize { .. }
        | SimError::BadAction(_)
        | SimError::BadState(_) => PyValueError::new_err(error.to_string()),
        _ => PyRuntimeError::new_err(error.to_string()),
    }
}

fn load(task: &str) -> PyResult<Arc<SimModel>> {
    SimModel::load(Task::load(task).map_err(to_py)?).map_err(to_py)
}

/// An observation as a dict: `state` (8 floats), `environment_state` (17), `step`, and
/// `images` (camera name to RGB bytes, row-major HxWx3) when rendering.
fn observation<'py>(py: Python<'py>, observation: &Observation) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("state", observation.state.clone())?;
    dict.set_item("environment_state", observation.privileged.environment_state())?;
    dict.set_item("step", observation.step)?;
    let images = PyDict::new(py);
    for (name, image) in CAMERAS.iter().zip(&observation.images) {
        images.set_item(*name, PyBytes::new(py, &image.rgb))?;
    }
    dict.set_item("images", images)?;
    Ok(dict)
}

/// A pool of environments of one task, stepped in Rust threads.
#[pyclass(unsendable)]
struct Pool {
    pool: EnvPool,
    sim: Arc<SimModel>,
    image_size: Option<u32>,
}

#[pymethods]
impl Pool {
    /// `task`: a built-in name or a path to a task.toml. `image_size` 0 renders nothing.
    #[new]
    #[pyo3(signature = (task, num_envs = 1, image_size = 96, threads = None))]
    fn new(task: &str, num_envs: usize, image_size: u32, threads: Option<usize>) -> PyResult<Self> {
        if !(1..=256).contains(&num_envs) {
            return Err(PyValueError::new_err(format!("num_envs must be 1-256, got {num_envs}")));
        }
        let sim = load(task)?;
        let image_size = (image_size > 0).then_some(image_size);
        if let Some(size) = image_size {
            sim.check_image_size(size, size).map_err(to_py)?;
        }
        let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).clamp(1, num_envs);
        let pool = EnvPool::new(sim.clone(), PoolConfig { envs: num_envs, threads, image_size: image_size.map(|s| (s, s)) }).map_err(to_py)?;
        Ok(Pool { pool, sim, image_size })
    }

    /// Resets each `(env, x, y)`: the object at (x, y) on the table, the robot at home.
    fn reset<'py>(&mut self, py: Python<'py>, starts: Vec<(usize, f64, f64)>) -> PyResult<Bound<'py, PyList>> {
        self.check_envs(starts.iter().map(|s| s.0))?;
        for &(_, x, y) in &starts {
            if !(x.is_finite() && y.is_finite()) {
                return Err(PyValueError::new_err(format!("start ({x}, {y}) is not finite")));
            }
        }
        let observations = self.pool.reset(starts.into_iter().map(|(env, x, y)| (env, [x, y])).collect()).map_err(to_py)?;
        let list = PyList::empty(py);
        for (_, o) in &observations {
            list.append(observation(py, o)?)?;
        }
        Ok(list)
    }

    /// Steps each `(env, action)` one control period; returns, per env in order, its
    /// observation and whether the task's success predicate holds now.
    fn step<'py>(&mut self, py: Python<'py>, actions: Vec<(usize, Vec<f32>)>) -> PyResult<Bound<'py, PyList>> {
        self.check_envs(actions.iter().map(|a| a.0))?;
        let envs: Vec<usize> = actions.iter().map(|a| a.0).collect();
        let observations = self.pool.step(actions).map_err(to_py)?;
        let outcomes = self.pool.outcomes(envs).map_err(to_py)?;
        let list = PyList::empty(py);
        for ((_, o), (_, outcome)) in observations.iter().zip(&outcomes) {
            list.append((observation(py, o)?, outcome.success))?;
        }
        Ok(list)
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.pool.len()
    }
    #[getter]
    fn task(&self) -> String {
        self.sim.task.name().to_string()
    }
    #[getter]
    fn instruction(&self) -> String {
        self.sim.task.spec.instruction.clone()
    }
    #[getter]
    fn control_hz(&self) -> u32 {
        self.sim.control_hz()
    }
    #[getter]
    fn max_steps(&self) -> u32 {
        self.sim.task.spec.max_steps
    }
    #[getter]
    fn image_size(&self) -> u32 {
        self.image_size.unwrap_or(0)
    }
    #[getter]
    fn cameras(&self) -> Vec<String> {
        CAMERAS.iter().map(|c| c.to_string()).collect()
    }
    /// The action's bounds: each arm joint's range (rad), then the gripper opening (m).
    #[getter]
    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let mut low: Vec<f32> = self.sim.arm_range.iter().map(|r| r[0] as f32).collect();
        let mut high: Vec<f32> = self.sim.arm_range.iter().map(|r| r[1] as f32).collect();
        low.push(0.0);
        high.push(GRIPPER_MAX_OPENING_M as f32);
        debug_assert_eq!(low.len(), ARM_JOINTS + 1);
        (low, high)
    }
    /// The start area: (x_min, x_max, y_min, y_max), metres.
    #[getter]
    fn start_area(&self) -> (f64, f64, f64, f64) {
        let a = &self.sim.task.spec.start_area;
        (a.x_min_m, a.x_max_m, a.y_min_m, a.y_max_m)
    }
    /// The evaluation grid's starts, in the order `s2s eval` runs them.
    #[getter]
    fn grid(&self) -> Vec<(f64, f64)> {
        self.sim.task.evaluation_grid().into_iter().map(|p| (p[0], p[1])).collect()
    }
}

impl Pool {
    fn check_envs(&self, envs: impl Iterator<Item = usize>) -> PyResult<()> {
        let mut seen = std::collections::BTreeSet::new();
        for env in envs {
            if env >= self.pool.len() || !seen.insert(env) {
                return Err(PyValueError::new_err(format!("environment {env} is not one of 0-{} (or is listed twice)", self.pool.len() - 1)));
            }
        }
        Ok(())
    }
}

/// The engine's scripted expert from `(x, y)` with `seed`, recorded as the Rust side records
/// episodes: `{"states", "actions", "environment_states", "images" (per frame, camera to bytes;
/// when `image_size` > 0), "success"}`; frame t's state is the observation its action answered.
#[pyfunction]
#[pyo3(signature = (task, x, y, seed = 0, image_size = 0))]
fn expert_episode<'py>(py: Python<'py>, task: &str, x: f64, y: f64, seed: u64, image_size: u32) -> PyResult<Bound<'py, PyDict>> {
    if !(x.is_finite() && y.is_finite()) {
        return Err(PyValueError::new_err(format!("start ({x}, {y}) is not finite")));
    }
    let sim = load(task)?;
    let image_size = (image_size > 0).then_some((image_size, image_size));
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: 1, threads: 1, image_size }).map_err(to_py)?;
    let request = EpisodeRequest { start_xy_m: [x, y], seed, provenance: Provenance::unverified(Origin::Expert, None, 0, [x, y]) };
    let mut controller = ExpertController::new(sim);
    let episode = run_episodes(&mut pool, &mut controller, vec![request], u32::MAX, |_| {}).map_err(to_py)?.remove(0);
    let dict = PyDict::new(py);
    dict.set_item("states", episode.frames.iter().map(|f| f.state.clone()).collect::<Vec<_>>())?;
    dict.set_item("actions", episode.frames.iter().map(|f| f.action.clone()).collect::<Vec<_>>())?;
    dict.set_item("environment_states", episode.frames.iter().map(|f| f.environment_state.clone()).collect::<Vec<_>>())?;
    let images = PyList::empty(py);
    for frame in &episode.frames {
        let views = PyDict::new(py);
        for (name, image) in CAMERAS.iter().zip(&frame.images) {
            views.set_item(*name, PyBytes::new(py, &image.rgb))?;
        }
        images.append(views)?;
    }
    dict.set_item("images", images)?;
    dict.set_item("success", episode.success() == Some(true))?;
    Ok(dict)
}

/// The episode a `Recorder` is recording.
struct Recording {
    provenance: Provenance,
    observation: Observation,
    frames: Vec<Frame>,
}

/// Records episodes driven from Python in one environment of a task (each frame: the cameras,
/// the state, the world state and the action taken from them, as the Rust side records its
/// own), and writes the kept ones as a new LeRobotDataset v3.0: origin `seed`, with the
/// simulator's state at each start (so `s2s replay` repeats them) and its outcome.
#[pyclass(unsendable)]
struct Recorder {
    sim: Arc<SimModel>,
    pool: EnvPool,
    image_size: u32,
    out: PathBuf,
    kept: Vec<Episode>,
    recording: Option<Recording>,
}

fn bad(message: String) -> PyErr {
    PyValueError::new_err(message)
}

#[pymethods]
impl Recorder {
    /// `task`: a built-in name or a path to a task.toml; `out`: where `save()` writes the dataset
    /// (it must not exist yet); `image_size`: the cameras' side in pixels (the run's
    /// `image-size` that will use the seeds).
    #[new]
    #[pyo3(signature = (task, out, image_size = 96))]
    fn new(task: &str, out: PathBuf, image_size: u32) -> PyResult<Self> {
        if out.exists() {
            return Err(bad(format!("{} exists: the recorder writes a new dataset (name another directory)", out.display())));
        }
        let sim = load(task)?;
        sim.check_image_size(image_size, image_size).map_err(to_py)?;
        let pool = EnvPool::new(sim.clone(), PoolConfig { envs: 1, threads: 1, image_size: Some((image_size, image_size)) }).map_err(to_py)?;
        Ok(Recorder { sim, pool, image_size, out, kept: Vec::new(), recording: None })
    }

    /// Starts an episode with the object at `(x, y)` on the table and the robot at home; returns
    /// the first observation.
    fn reset<'py>(&mut self, py: Python<'py>, x: f64, y: f64) -> PyResult<Bound<'py, PyDict>> {
        if self.recording.is_some() {
            return Err(bad("an episode is being recorded: end_episode() first".into()));
        }
        if !(x.is_finite() && y.is_finite()) {
            return Err(bad(format!("start ({x}, {y}) is not finite")));
        }
        let (_, first) = self.pool.reset(vec![(0, [x, y])]).map_err(to_py)?.remove(0);
        let (_, initial) = self.pool.states(vec![0]).map_err(to_py)?.remove(0);
        let mut provenance = Provenance::unverified(Origin::Seed, None, self.kept.len() as u64, [x, y]);
        provenance.initial_state = Some(initial);
        let dict = observation(py, &first)?;
        self.recording = Some(Recording { provenance, observation: first, frames: Vec::new() });
        Ok(dict)
    }

    /// Takes `action` (7 joint targets in rad, then the gripper opening target in m) from the
    /// current observation, records the frame, and steps; returns the next observation and
    /// whether the task's success predicate has held at some step of the episode.
    fn step<'py>(&mut self, py: Python<'py>, action: Vec<f32>) -> PyResult<(Bound<'py, PyDict>, bool)> {
        let max_steps = self.sim.task.spec.max_steps as usize;
        let fps = self.sim.control_hz() as f32;
        let recording = self.recording.as_mut().ok_or_else(|| bad("no episode is being recorded: reset() first".into()))?;
        if action.len() != ACTION_DIM || action.iter().any(|v| !v.is_finite()) {
            return Err(bad(format!("an action is {ACTION_DIM} finite values, got {action:?}")));
        }
        if recording.frames.len() >= max_steps {
            return Err(bad(format!("the task's time limit of {max_steps} steps is reached: end_episode()")));
        }
        let current = &mut recording.observation;
        recording.frames.push(Frame {
            images: std::mem::take(&mut current.images),
            state: current.state.clone(),
            environment_state: current.privileged.environment_state(),
            action: action.clone(),
            timestamp_secs: current.step as f32 / fps,
        });
        let (_, next) = self.pool.step(vec![(0, action)]).map_err(to_py)?.remove(0);
        let (_, outcome) = self.pool.outcomes(vec![0]).map_err(to_py)?.remove(0);
        recording.observation = next;
        Ok((observation(py, &recording.observation)?, outcome.success))
    }

    /// Ends the episode, kept (the default) or discarded; returns its steps and whether the
    /// task's success predicate held at some step.
    #[pyo3(signature = (keep = true))]
    fn end_episode(&mut self, keep: bool) -> PyResult<(usize, bool)> {
        let recording = self.recording.take().ok_or_else(|| bad("no episode is being recorded: reset() first".into()))?;
        let (_, outcome) = self.pool.outcomes(vec![0]).map_err(to_py)?.remove(0);
        let (steps, success) = (recording.frames.len(), outcome.success);
        if keep {
            if steps == 0 {
                return Err(bad("an episode needs at least one step to be kept".into()));
            }
            let spec = &self.sim.task.spec;
            self.kept.push(Episode {
                task: spec.name.clone(),
                instruction: spec.instruction.clone(),
                fps: spec.control_hz,
                cameras: CAMERAS.iter().map(|c| c.to_string()).collect(),
                frames: recording.frames,
                provenance: recording.provenance,
                outcome: Some(outcome),
            });
        }
        Ok((steps, success))
    }

    /// The number of episodes kept so far.
    #[getter]
    fn episodes(&self) -> usize {
        self.kept.len()
    }

    /// Writes the kept episodes as a new dataset at `out` (whole, or nothing: it is written
    /// beside and renamed); returns its path.
    fn save(&mut self) -> PyResult<PathBuf> {
        if self.recording.is_some() {
            return Err(bad("an episode is being recorded: end_episode() first".into()));
        }
        if self.kept.is_empty() {
            return Err(bad("no episode was kept: nothing to save".into()));
        }
        if self.out.exists() {
            return Err(bad(format!("{} exists: the recorder writes a new dataset", self.out.display())));
        }
        let name = self.out.file_name().ok_or_else(|| bad(format!("{} names no directory", self.out.display())))?;
        let staging = self.out.with_file_name(format!(".{}.partial", name.to_string_lossy()));
        if staging.exists() {
            // Not removed: it may be anything; what an interrupted save left is the user's to look at.
            return Err(bad(format!("{} exists (an interrupted save?): remove it, or save elsewhere", staging.display())));
        }
        let written = (|| -> Result<(), String> {
            let features = self.sim.dataset_features(self.image_size, self.image_size);
            let mut dataset = LeRobotDataset::create(&staging, features).map_err(|e| e.to_string())?;
            dataset.append(&self.kept).map_err(|e| e.to_string())?;
            std::fs::rename(&staging, &self.out).map_err(|e| format!("{}: {e}", self.out.display()))
        })();
        if let Err(message) = written {
            if staging.join("meta/info.json").is_file() {
                let _ = std::fs::remove_dir_all(&staging);
            }
            return Err(PyRuntimeError::new_err(message));
        }
        Ok(self.out.clone())
    }
}

/// The task's arm: where its tool centre point is for given joint angles, and joint angles that
/// put it at a position (hand pointing down), for controllers that think in positions.
#[pyclass(unsendable)]
struct Arm {
    ik: Ik,
}

fn joints_of(joints: &[f64]) -> PyResult<[f64; ARM_JOINTS]> {
    if joints.iter().any(|v| !v.is_finite()) {
        return Err(bad(format!("joint angles must be finite, got {joints:?}")));
    }
    joints.try_into().map_err(|_| bad(format!("the arm has {ARM_JOINTS} joints, got {} angles", joints.len())))
}

#[pymethods]
impl Arm {
    #[new]
    fn new(task: &str) -> PyResult<Self> {
        let sim = load(task)?;
        Ok(Arm { ik: Ik::new(sim.model.clone(), sim.arm_chain()) })
    }

    /// The tool centre point's position (m, world frame) at these 7 joint angles (rad).
    fn tcp_position(&mut self, joints: Vec<f64>) -> PyResult<[f64; 3]> {
        Ok(self.ik.tcp_position(&joints_of(&joints)?))
    }

    /// Joint angles near `joints` that put the tool centre point at `target_m`.
    #[pyo3(signature = (joints, target_m, iterations = 100))]
    fn solve(&mut self, joints: Vec<f64>, target_m: [f64; 3], iterations: u32) -> PyResult<Vec<f64>> {
        if target_m.iter().any(|v| !v.is_finite()) || !(1..=10_000).contains(&iterations) {
            return Err(bad(format!("target {target_m:?} must be finite and iterations 1-10000, got {iterations}")));
        }
        Ok(self.ik.solve(&joints_of(&joints)?, target_m, iterations).to_vec())
    }
}

/// What a controller or a dataset writer needs to know of the task: the expert's heights (grasp,
/// carry, release, m), the gripper's widest opening (m), the control rate, the time limit, and
/// the cameras and the names of the state, action and world-state values its datasets hold.
#[pyfunction]
fn task_info<'py>(py: Python<'py>, task: &str) -> PyResult<Bound<'py, PyDict>> {
    let sim = load(task)?;
    let spec = &sim.task.spec;
    let dict = PyDict::new(py);
    dict.set_item("name", spec.name.clone())?;
    dict.set_item("instruction", spec.instruction.clone())?;
    dict.set_item("control_hz", spec.control_hz)?;
    dict.set_item("max_steps", spec.max_steps)?;
    dict.set_item("grasp_height_m", spec.expert.grasp_height_m)?;
    dict.set_item("lift_height_m", spec.expert.lift_height_m)?;
    dict.set_item("release_height_m", spec.expert.release_height_m)?;
    dict.set_item("gripper_open_m", GRIPPER_MAX_OPENING_M)?;
    // The names a dataset of the task gives its vectors (as `s2s run --seeds` checks them).
    let features = sim.dataset_features(16, 16);
    dict.set_item("cameras", features.cameras)?;
    dict.set_item("state_names", features.state_names)?;
    dict.set_item("action_names", features.action_names)?;
    dict.set_item("environment_state_names", features.environment_state_names)?;
    Ok(dict)
}

/// The built-in task names.
#[pyfunction]
fn builtin_tasks() -> Vec<String> {
    s2s_sim::BUILTIN_TASKS.iter().map(|t| t.to_string()).collect()
}

#[pymodule]
fn _native(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_class::<Pool>()?;
    module.add_class::<Recorder>()?;
    module.add_class::<Arm>()?;
    module.add_function(wrap_pyfunction!(task_info, module)?)?;
    module.add_function(wrap_pyfunction!(expert_episode, module)?)?;
    module.add_function(wrap_pyfunction!(builtin_tasks, module)?)?;
    Ok(())
}
