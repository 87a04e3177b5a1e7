//! Running whole episodes across an [`EnvPool`]: every live environment is observed, the
//! controller acts for all of them at once (one batched policy forward), and they step together.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use s2s_data::{Episode, Frame, Provenance};

use crate::SimError;
use crate::env::{CAMERAS, Observation, SimModel};
use crate::expert::{Expert, GraspOffset};
use crate::pool::EnvPool;

/// One episode to run: where the object starts and the seed of everything random in it. When
/// `provenance.initial_state` is given, the environment is restored to it instead of reset
/// (an exact replay of a recorded start).
#[derive(Debug, Clone)]
pub struct EpisodeRequest {
    pub start_xy_m: [f64; 2],
    pub seed: u64,
    pub provenance: Provenance,
}

/// Decides actions for a batch of environments.
pub trait BatchController {
    /// A new episode starts in `env` with this first observation.
    fn begin(&mut self, env: usize, first: &Observation, seed: u64);
    /// One action per listed environment, or `None` where the controller is done.
    fn act(&mut self, batch: &[(usize, &Observation)]) -> Result<Vec<Option<Vec<f32>>>, SimError>;
}

/// The scripted expert, one per environment.
pub struct ExpertController {
    sim: Arc<SimModel>,
    experts: BTreeMap<usize, Expert>,
    grasp_offset: GraspOffset,
}

impl ExpertController {
    pub fn new(sim: Arc<SimModel>) -> Self {
        ExpertController::with_grasp_offset(sim, GraspOffset::Centred)
    }

    /// Experts that close beside the object (`Expert::with_grasp_offset`).
    pub fn with_grasp_offset(sim: Arc<SimModel>, grasp_offset: GraspOffset) -> Self {
        ExpertController { sim, experts: BTreeMap::new(), grasp_offset }
    }
}

impl BatchController for ExpertController {
    fn begin(&mut self, env: usize, first: &Observation, seed: u64) {
        self.experts.insert(env, Expert::with_grasp_offset(self.sim.clone(), first, seed, self.grasp_offset.for_seed(seed)));
    }

    fn act(&mut self, batch: &[(usize, &Observation)]) -> Result<Vec<Option<Vec<f32>>>, SimError> {
        Ok(batch.iter().map(|(env, observation)| self.experts.get_mut(env).and_then(|expert| expert.act(observation))).collect())
    }
}

struct Live {
    request: EpisodeRequest,
    observation: Observation,
    frames: Vec<Frame>,
}

/// Runs `requests` to completion over the pool (an episode ends when the controller stops or
/// after `max_steps`), calling `on_done` as each finishes; episodes come back in request order.
pub fn run_episodes(
    pool: &mut EnvPool,
    controller: &mut dyn BatchController,
    requests: Vec<EpisodeRequest>,
    max_steps: u32,
    mut on_done: impl FnMut(&Episode),
) -> Result<Vec<Episode>, SimError> {
    let mut done: Vec<Option<Episode>> = (0..requests.len()).map(|_| None).collect();
    for_each_episode(pool, controller, requests, max_steps, |index, episode| {
        on_done(&episode);
        done[index] = Some(episode);
    })?;
    Ok(done.into_iter().map(|episode| episode.expect("every request ran")).collect())
}

/// [`run_episodes`] without keeping anything: each finished episode is handed to `on_done`
/// with its request's index (in the order they finish), so memory holds only live episodes.
pub fn for_each_episode(
    pool: &mut EnvPool,
    controller: &mut dyn BatchController,
    requests: Vec<EpisodeRequest>,
    max_steps: u32,
    mut on_done: impl FnMut(usize, Episode),
) -> Result<(), SimError> {
    let sim = pool.sim().clone();
    let spec = &sim.task.spec;
    let fps = spec.control_hz;
    let mut queue: VecDeque<(usize, EpisodeRequest)> = requests.into_iter().enumerate().collect();
    let mut live: BTreeMap<usize, (usize, Live)> = BTreeMap::new();
    let mut free: Vec<usize> = (0..pool.len()).rev().collect();
    loop {
        // Start queued episodes on free environments.
        let mut starts = Vec::new();
        let mut restores = Vec::new();
        let mut started = Vec::new();
        while let (Some(env), false) = (free.last().copied(), queue.is_empty()) {
            free.pop();
            let (index, request) = queue.pop_front().expect("queue is not empty");
            match &request.provenance.initial_state {
                Some(state) => restores.push((env, state.clone())),
                None => starts.push((env, request.start_xy_m)),
            }
            started.push((env, index, request));
        }
        if !started.is_empty() {
            let envs: Vec<usize> = started.iter().map(|(env, _, _)| *env).collect();
            let mut firsts: BTreeMap<usize, Observation> = BTreeMap::new();
            if !starts.is_empty() {
                firsts.extend(pool.reset(starts)?);
            }
            if !restores.is_empty() {
                firsts.extend(pool.restore(restores)?);
            }
            // Each episode records the simulator's state at its start, for an exact replay.
            let mut initial: BTreeMap<usize, _> = pool.states(envs)?.into_iter().collect();
            for (env, index, mut request) in started {
                request.provenance.initial_state = initial.remove(&env);
                let observation = firsts.remove(&env).expect("the pool answers for every reset env");
                controller.begin(env, &observation, request.seed);
                live.insert(env, (index, Live { request, observation, frames: Vec::new() }));
            }
        }
        if live.is_empty() {
            break;
        }
        let batch: Vec<(usize, &Observation)> = live.iter().map(|(env, (_, l))| (*env, &l.observation)).collect();
        let actions = controller.act(&batch)?;
        let mut to_step = Vec::new();
        let mut finished = Vec::new();
        for ((env, observation), action) in batch.iter().zip(actions) {
            match action {
                Some(action) if observation.step < max_steps => to_step.push((*env, action)),
                _ => finished.push(*env),
            }
        }
        for (env, action) in &to_step {
            let (_, l) = live.get_mut(env).expect("live env");
            let observation = &mut l.observation;
            l.frames.push(Frame {
                images: std::mem::take(&mut observation.images),
                state: observation.state.clone(),
                environment_state: observation.privileged.environment_state(),
                action: action.clone(),
                timestamp_secs: observation.step as f32 / fps as f32,
            });
        }
        if !to_step.is_empty() {
            for (env, observation) in pool.step(to_step)? {
                live.get_mut(&env).expect("live env").1.observation = observation;
            }
        }
        if !finished.is_empty() {
            for (env, outcome) in pool.outcomes(finished)? {
                let (index, l) = live.remove(&env).expect("live env");
                let episode = Episode {
                    task: spec.name.clone(),
                    instruction: spec.instruction.clone(),
                    fps,
                    cameras: CAMERAS.iter().map(|name| name.to_string()).collect(),
                    frames: l.frames,
                    provenance: l.request.provenance,
                    outcome: Some(outcome),
                };
                on_done(index, episode);
                free.push(env);
            }
        }
    }
    Ok(())
}
