//! N environments stepped in parallel over workers; each worker owns the MjData of its
//! environments and one renderer. Workers are threads sharing the model, or processes of this
//! program (each loads the task itself, checked against the parent's model).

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

#[derive(Debug)]
pub(crate) enum Job {
    Reset(Vec<(usize, [f64; 2])>),
    Step(Vec<(usize, Vec<f32>)>),
    Restore(Vec<(usize, InitialState)>),
    States(Vec<usize>),
    Outcomes(Vec<usize>),
}

#[derive(Debug)]
pub(crate) enum Reply {
    Observations(Vec<(usize, Observation)>),
    Outcomes(Vec<(usize, Outcome)>),
    States(Vec<(usize, InitialState)>),
}

/// Where a pool's environments run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isolation {
    /// Worker threads of this process. Their frames are drawn one at a time (every draw is
    /// under one process-wide lock, see `render.rs`), so the pool's rate is capped by drawing.
    Threads,
    /// Worker processes of this program (see [`crate::serve_env_worker_if_asked`]), one per
    /// worker, each with its own llvmpipe screen, so frames are drawn in parallel without
    /// sharing one Mesa between threads. The same observations, bit for bit.
    Processes,
}

impl Isolation {
    /// `threads` or `processes`, as benchmarks print it.
    pub fn name(self) -> &'static str {
        match self {
            Isolation::Threads => "threads",
            Isolation::Processes => "processes",
        }
    }
}

/// Whether [`EnvPool::new`] uses processes: where the program can serve them, where frames are
/// rendered (without them threads draw nothing under the lock) and where there is more than one
/// worker, unless `S2S_ENV_PROCESSES=0`.
fn default_isolation(config: &PoolConfig) -> Isolation {
    let allowed = std::env::var("S2S_ENV_PROCESSES").map_or(true, |value| value != "0");
    let threads = config.threads.clamp(1, config.envs.max(1));
    if allowed && config.image_size.is_some() && threads > 1 && crate::process::worker_program().is_some() {
        Isolation::Processes
    } else {
        Isolation::Threads
    }
}

struct ThreadWorker {
    jobs: Option<SyncSender<Job>>,
    replies: Receiver<Result<Reply, SimError>>,
    join: Option<JoinHandle<()>>,
}

enum Worker {
    Thread(ThreadWorker),
    Process(crate::process::ProcessWorker),
}

impl Worker {
    fn send(&mut self, job: Job) -> Result<(), SimError> {
        match self {
            Worker::Thread(worker) => {
                if worker.jobs.as_ref().is_some_and(|jobs| jobs.send(job).is_ok()) {
                    Ok(())
                } else {
                    Err(SimError::WorkerStopped(stop_reason(worker)))
                }
            }
            Worker::Process(worker) => worker.send(&job),
        }
    }

    fn recv(&mut self) -> Result<Reply, SimError> {
        match self {
            Worker::Thread(worker) => match worker.replies.recv() {
                Ok(reply) => reply,
                Err(_) => Err(SimError::WorkerStopped(stop_reason(worker))),
            },
            Worker::Process(worker) => worker.recv(),
        }
    }
}

/// A pool of environments of one task.
pub struct EnvPool {
    sim: Arc<SimModel>,
    workers: Vec<Worker>,
    envs: usize,
    isolation: Isolation,
}

impl EnvPool {
    /// A pool in worker processes where that is possible and pays (see [`Isolation`]), else in
    /// worker threads.
    pub fn new(sim: Arc<SimModel>, config: PoolConfig) -> Result<EnvPool, SimError> {
        let isolation = default_isolation(&config);
        EnvPool::with_isolation(sim, config, isolation)
    }

    /// A pool whose environments run where `isolation` says.
    pub fn with_isolation(sim: Arc<SimModel>, config: PoolConfig, isolation: Isolation) -> Result<EnvPool, SimError> {
        let envs = config.envs.max(1);
        let threads = config.threads.clamp(1, envs);
        let env_ids = |worker_index: usize| -> Vec<usize> { (worker_index..envs).step_by(threads).collect() };
        let mut pool = EnvPool { sim: sim.clone(), workers: Vec::with_capacity(threads), envs, isolation };
        match isolation {
            Isolation::Threads => {
                for worker_index in 0..threads {
                    let (job_tx, job_rx) = sync_channel::<Job>(1);
                    let (reply_tx, reply_rx) = sync_channel::<Result<Reply, SimError>>(1);
                    let ids = env_ids(worker_index);
                    let sim = sim.clone();
                    let image_size = config.image_size;
                    let join = std::thread::Builder::new()
                        .name(format!("s2s-env-{worker_index}"))
                        .spawn(move || worker_main(sim, ids, image_size, job_rx, reply_tx))
                        .map_err(|error| SimError::Renderer(format!("cannot start an environment thread: {error}")))?;
                    pool.workers.push(Worker::Thread(ThreadWorker { jobs: Some(job_tx), replies: reply_rx, join: Some(join) }));
                }
            }
            Isolation::Processes => {
                // Checked here, so a bad size is the same error as in threads, before any process starts.
                if let Some((width, height)) = config.image_size {
                    sim.check_image_size(width, height)?;
                }
                let fingerprint = crate::process::fingerprint(&sim)?;
                for worker_index in 0..threads {
                    let worker = crate::process::ProcessWorker::spawn(&sim, fingerprint, &env_ids(worker_index), config.image_size)?;
                    pool.workers.push(Worker::Process(worker));
                }
            }
        }
        // Each worker answers once when its environments and renderer exist (or failed to).
        for worker in &mut pool.workers {
            worker.recv()?;
        }
        Ok(pool)
    }

    /// Where its environments run.
    pub fn isolation(&self) -> Isolation {
        self.isolation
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
        // Every worker that was sent a job has its reply taken, also after another worker's
        // error (in sending or answering), so that none is left queued to answer the next job.
        let mut busy = Vec::new();
        let mut failed = None;
        for (index, items) in per_worker.into_iter().enumerate() {
            if items.is_empty() || failed.is_some() {
                continue;
            }
            match self.workers[index].send(make(items)) {
                Ok(()) => busy.push(index),
                Err(error) => failed = Some(error),
            }
        }
        let replies: Vec<Result<Reply, SimError>> = busy.into_iter().map(|index| self.workers[index].recv()).collect();
        match failed {
            Some(error) => Err(error),
            None => replies.into_iter().collect(),
        }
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
        // Closing every channel first lets all workers end at once.
        for worker in &mut self.workers {
            match worker {
                Worker::Thread(worker) => drop(worker.jobs.take()),
                Worker::Process(worker) => worker.close(),
            }
        }
        for worker in &mut self.workers {
            match worker {
                Worker::Thread(worker) => {
                    // A reply nobody took would keep the thread waiting to hand it over.
                    while worker.replies.recv().is_ok() {}
                    if let Some(join) = worker.join.take() {
                        let _ = join.join();
                    }
                }
                Worker::Process(worker) => worker.wait(),
            }
        }
    }
}

/// One worker's environments and renderer, wherever the worker runs.
pub(crate) struct WorkerEnvs {
    envs: Vec<Env>,
    cameras: Option<Cameras>,
    first: usize,
    stride: usize,
}

impl WorkerEnvs {
    /// The environments `env_ids` (an arithmetic sequence, as [`EnvPool`] deals them out).
    pub(crate) fn new(sim: &Arc<SimModel>, env_ids: &[usize], image_size: Option<(u32, u32)>) -> Result<WorkerEnvs, SimError> {
        let cameras = image_size.map(|(width, height)| Cameras::new(sim, width, height)).transpose()?;
        let stride = env_ids.get(1).map_or(1, |second| second - env_ids[0]).max(1);
        let first = env_ids.first().copied().unwrap_or(0);
        Ok(WorkerEnvs { envs: env_ids.iter().map(|_| Env::new(sim.clone())).collect(), cameras, first, stride })
    }

    fn env(&mut self, env: usize) -> Result<&mut Env, SimError> {
        let local = env.checked_sub(self.first).filter(|offset| offset % self.stride == 0).map(|offset| offset / self.stride);
        match local {
            Some(local) if local < self.envs.len() => Ok(&mut self.envs[local]),
            _ => Err(SimError::Controller(format!("environment {env} is not one of this worker's"))),
        }
    }

    fn observe(&mut self, env: usize) -> Result<(usize, Observation), SimError> {
        let mut cameras = self.cameras.take();
        let observation = self.env(env).and_then(|target| target.observe(cameras.as_mut()));
        self.cameras = cameras;
        observation.map(|observation| (env, observation))
    }

    pub(crate) fn run(&mut self, job: Job) -> Result<Reply, SimError> {
        match job {
            Job::Reset(starts) => starts
                .into_iter()
                .map(|(env, start)| {
                    self.env(env)?.reset(start);
                    self.observe(env)
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Reply::Observations),
            Job::Step(actions) => actions
                .into_iter()
                .map(|(env, action)| {
                    self.env(env)?.step(&action)?;
                    self.observe(env)
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Reply::Observations),
            Job::Restore(states) => states
                .into_iter()
                .map(|(env, state)| {
                    self.env(env)?.restore(&state)?;
                    self.observe(env)
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Reply::Observations),
            Job::States(ids) => ids.into_iter().map(|env| Ok((env, self.env(env)?.save_state()))).collect::<Result<_, _>>().map(Reply::States),
            Job::Outcomes(ids) => ids.into_iter().map(|env| Ok((env, self.env(env)?.outcome()))).collect::<Result<_, _>>().map(Reply::Outcomes),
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
    let mut envs = match WorkerEnvs::new(&sim, &env_ids, image_size) {
        Ok(envs) => envs,
        Err(error) => {
            let _ = replies.send(Err(error));
            return;
        }
    };
    if replies.send(Ok(Reply::Observations(Vec::new()))).is_err() {
        return;
    }
    while let Ok(job) = jobs.recv() {
        if replies.send(envs.run(job)).is_err() {
            return;
        }
    }
}

/// Why a worker thread is gone: its panic message when it panicked.
fn stop_reason(worker: &mut ThreadWorker) -> String {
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
