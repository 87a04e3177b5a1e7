//! `seed2scale._native`: the Rust simulator behind the Python package. A `Pool` is an
//! [`EnvPool`] of one task (one environment for a Gymnasium `Env`, N for a vector of them); it
//! resets, steps and renders in Rust threads and hands observations back as plain Python values
//! (the package turns the image bytes into numpy arrays without copying them again).
//!
//! `expert_episode` runs the engine's own scripted expert through `run_episodes`, so the Python
//! tests can check that stepping from Python gives the episode the Rust side records.

use std::sync::Arc;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use s2s_data::{Origin, Provenance};
use s2s_sim::env::{ARM_JOINTS, GRIPPER_MAX_OPENING_M};
use s2s_sim::{CAMERAS, EnvPool, EpisodeRequest, ExpertController, Observation, PoolConfig, SimError, SimModel, Task, run_episodes};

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

/// The built-in task names.
#[pyfunction]
fn builtin_tasks() -> Vec<String> {
    s2s_sim::BUILTIN_TASKS.iter().map(|t| t.to_string()).collect()
}

#[pymodule]
fn _native(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_class::<Pool>()?;
    module.add_function(wrap_pyfunction!(expert_episode, module)?)?;
    module.add_function(wrap_pyfunction!(builtin_tasks, module)?)?;
    Ok(())
}
