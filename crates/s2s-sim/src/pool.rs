//! N environments stepped in parallel over worker threads; each thread owns the MjData of its
//! environments and one renderer, and the model is shared.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use s2s_data::Outcome;

use crate::SimError;
use crate::env::{Cameras, Env, InitialState, Observation, SimModel, check_action};

/// How many environments, over how many threads, rendering at what size.
#[derive(Debug, Clone, Copy)]
pub struct PoolConfig {
    pub envs: usize,
    pub threads: usize,
    /// Image width and height; `None` renders nothing (faster, for success-rate evaluation).
    pub image_size: Option<(u32, u32)>,
}

enum Job {
    Reset(Vec<(usize, [f64; 2])>),
    Step(Vec<(usize, Vec<f32>)>),
    Restore(Vec<(usize, InitialState)>),
    States(Vec<usize>),
    Outcomes(Vec<usize>),
}

enum Reply {
    Observations(Vec<(usize, Observation)>),
    Outcomes(Vec<(usize, Outcome)>),
    States(Vec<(usize, InitialState)>),
}

struct Worker {
    jobs: Option<SyncSender<Job>>,
    replies: Receiver<Result<Reply, SimError>>,
    join: Option<JoinHandle<()>>,
}

/// A pool of environments of one task.
pub struct EnvPool {
    sim: Arc<SimModel>,
    workers: Vec<Worker>,
    envs: usize,
}

impl EnvPool {
    pub fn new(sim: Arc<SimModel>, config: PoolConfig) -> Result<EnvPool, SimError> {
        let envs = config.envs.max(1);
        let threads = config.threads.clamp(1, envs);
        let mut workers = Vec::with_capacity(threads);
        for worker_index in 0..threads {
            let (job_tx, job_rx) = sync_channel::<Job>(1);
            let (reply_tx, reply_rx) = sync_channel::<Result<Reply, SimError>>(1);
            let env_ids: Vec<usize> = (worker_index..envs).step_by(threads).collect();
            let sim = sim.clone();
            let image_size = config.image_size;
            let join = std::thread::Builder::new()
                .name(format!("s2s-env-{worker_index}"))
                .spawn(move || worker_main(sim, env_ids, image_size, job_rx, reply_tx))
                .map_err(|error| SimError::Renderer(format!("cannot start an environment thread: {error}")))?;
            workers.push(Worker { jobs: Some(job_tx), replies: reply_rx, join: Some(join) });
        }
        let mut pool = EnvPool { sim, workers, envs };
        // Each worker answers once when its environments and renderer exist (or failed to).
        for worker in &mut pool.workers {
            match worker.replies.recv() {
                Ok(Ok(_)) => {}
                Ok(Err(error)) => return Err(error),
                Err(_) => return Err(SimError::WorkerStopped(stop_reason(worker))),
            }
        }
        Ok(pool)
    }

    pub fn len(&self) -> usize {
        self.envs
    }

    pub fn is_empty(&self) -> bool {
        self.envs == 0
    }

    pub fn sim(&self) -> &Arc<SimModel> {
        &self.sim
    }

    fn worker_of(&self, env: usize) -> usize {
        env % self.workers.len()
    }

    fn dispatch<T>(&mut self, items: Vec<(usize, T)>, make: impl Fn(Vec<(usize, T)>) -> Job) -> Result<Vec<Reply>, SimError> {
        let mut per_worker: Vec<Vec<(usize, T)>> = (0..self.workers.len()).map(|_| Vec::new()).collect();
        for (env, item) in items {
            if env >= self.envs {
                return Err(SimError::Controller(format!("environment {env} is outside the pool of {}", self.envs)));
            }
            per_worker[self.worker_of(env)].push((env, item));
        }
        let mut busy = Vec::new();
        for (index, items) in per_worker.into_iter().enumerate() {
            if items.is_empty() {
                continue;
            }
            let sent = self.workers[index].jobs.as_ref().is_some_and(|jobs| jobs.send(make(items)).is_ok());
            if !sent {
                return Err(SimError::WorkerStopped(stop_reason(&mut self.workers[index])));
            }
            busy.push(index);
        }
        let mut replies = Vec::with_capacity(busy.len());
        for index in busy {
            let worker = &mut self.workers[index];
            let reply = match worker.replies.recv() {
                Ok(reply) => reply?,
                Err(_) => return Err(SimError::WorkerStopped(stop_reason(worker))),
            };
            replies.push(reply);
        }
        Ok(replies)
    }

    fn observations(replies: Vec<Reply>) -> Vec<(usize, Observation)> {
        let mut all: Vec<(usize, Observation)> = replies
            .into_iter()
            .flat_map(|reply| match reply {
                Reply::Observations(observations) => observations,
                Reply::Outcomes(_) | Reply::States(_) => Vec::new(),
            })
            .collect();
        all.sort_by_key(|(env, _)| *env);
        all
    }

    /// Resets each listed environment with its object at the given start; returns their first
    /// observations, sorted by environment index.
    pub fn reset(&mut self, starts: Vec<(usize, [f64; 2])>) -> Result<Vec<(usize, Observation)>, SimError> {
        let replies = self.dispatch(starts, Job::Reset)?;
        Ok(Self::observations(replies))
    }

    /// Steps each listed environment with its action, in parallel; returns the new
    /// observations, sorted by environment index.
    pub fn step(&mut self, actions: Vec<(usize, Vec<f32>)>) -> Result<Vec<(usize, Observation)>, SimError> {
        // Checked here, before any environment moves, so a bad action stops nothing half-way.
        for (env, action) in &actions {
            check_action(action).map_err(|error| SimError::BadAction(format!("environment {env}: {error}")))?;
        }
        let replies = self.dispatch(actions, Job::Step)?;
        Ok(Self::observations(replies))
    }

    /// Puts each listed environment into a saved state (see [`Env::restore`]); returns their
    /// observations, sorted by environment index.
    pub fn restore(&mut self, states: Vec<(usize, InitialState)>) -> Result<Vec<(usize, Observation)>, SimError> {
        let replies = self.dispatch(states, Job::Restore)?;
        Ok(Self::observations(replies))
    }

    /// The simulator state of each listed environment (after a reset: its episode's start).
    pub fn states(&mut self, envs: Vec<usize>) -> Result<Vec<(usize, InitialState)>, SimError> {
        let items = envs.into_iter().map(|env| (env, ())).collect();
        let replies = self.dispatch(items, |items: Vec<(usize, ())>| Job::States(items.into_iter().map(|(env, ())| env).collect()))?;
        let mut all: Vec<(usize, InitialState)> = replies
            .into_iter()
            .flat_map(|reply| match reply {
                Reply::States(states) => states,
                Reply::Observations(_) | Reply::Outcomes(_) => Vec::new(),
            })
            .collect();
        all.sort_by_key(|(env, _)| *env);
        Ok(all)
    }

    /// The outcome of each listed environment's episode so far.
    pub fn outcomes(&mut self, envs: Vec<usize>) -> Result<Vec<(usize, Outcome)>, SimError> {
        let items = envs.into_iter().map(|env| (env, ())).collect();
        let replies = self.dispatch(items, |items: Vec<(usize, ())>| Job::Outcomes(items.into_iter().map(|(env, ())| env).collect()))?;
        let mut all: Vec<(usize, Outcome)> = replies
            .into_iter()
            .flat_map(|reply| match reply {
                Reply::Outcomes(outcomes) => outcomes,
                Reply::Observations(_) | Reply::States(_) => Vec::new(),
            })
            .collect();
        all.sort_by_key(|(env, _)| *env);
        Ok(all)
    }
}

impl Drop for EnvPool {
    fn drop(&mut self) {
        for worker in &mut self.workers {
            worker.jobs.take();
        }
        for worker in &mut self.workers {
            if let Some(join) = worker.join.take() {
                let _ = join.join();
            }
        }
    }
}

fn worker_main(
    sim: Arc<SimModel>,
    env_ids: Vec<usize>,
    image_size: Option<(u32, u32)>,
    jobs: Receiver<Job>,
    replies: SyncSender<Result<Reply, SimError>>,
) {
    let mut cameras = match image_size.map(|(width, height)| Cameras::new(&sim, width, height)).transpose() {
        Ok(cameras) => cameras,
        Err(error) => {
            let _ = replies.send(Err(error));
            return;
        }
    };
    let threads = env_ids.get(1).map_or(1, |second| second - env_ids[0]).max(1);
    let first = env_ids.first().copied().unwrap_or(0);
    let mut envs: Vec<Env> = env_ids.iter().map(|_| Env::new(sim.clone())).collect();
    let local = |env: usize| (env - first) / threads;
    if replies.send(Ok(Reply::Observations(Vec::new()))).is_err() {
        return;
    }
    while let Ok(job) = jobs.recv() {
        let reply = match job {
            Job::Reset(starts) => starts
                .into_iter()
                .map(|(env, start)| {
                    let target = &mut envs[local(env)];
                    target.reset(start);
                    target.observe(cameras.as_mut()).map(|observation| (env, observation))
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Reply::Observations),
            Job::Step(actions) => actions
                .into_iter()
                .map(|(env, action)| {
                    let target = &mut envs[local(env)];
                    target.step(&action)?;
                    target.observe(cameras.as_mut()).map(|observation| (env, observation))
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Reply::Observations),
            Job::Restore(states) => states
                .into_iter()
                .map(|(env, state)| {
                    let target = &mut envs[local(env)];
                    target.restore(&state)?;
                    target.observe(cameras.as_mut()).map(|observation| (env, observation))
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Reply::Observations),
            Job::States(ids) => Ok(Reply::States(ids.into_iter().map(|env| (env, envs[local(env)].save_state())).collect())),
            Job::Outcomes(ids) => Ok(Reply::Outcomes(ids.into_iter().map(|env| (env, envs[local(env)].outcome())).collect())),
        };
        if replies.send(reply).is_err() {
            return;
        }
    }
}

/// Why a worker thread is gone: its panic message when it panicked.
fn stop_reason(worker: &mut Worker) -> String {
    worker.jobs.take();
    match worker.join.take().map(JoinHandle::join) {
        Some(Err(payload)) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "no message".into());
            format!("it panicked: {message}")
        }
        Some(Ok(())) => "it exited".into(),
        None => "it had stopped before".into(),
    }
}
