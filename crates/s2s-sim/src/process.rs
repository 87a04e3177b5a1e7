//! Environment workers in processes of their own (see [`crate::pool::Isolation`]).
//!
//! llvmpipe gives every context of a process one screen, and this crate draws every frame of a
//! process under one lock (`render.rs`: the `swrast_dri.so` segfault), so threads cannot draw
//! at the same time. A worker process has its own Mesa: its frames are drawn beside the other
//! workers'. The parent starts this very program with `S2S_ENV_WORKER=1`; its `main` calls
//! [`serve_env_worker_if_asked`] first, which then serves the pool over a Unix socket on the
//! child's standard input and exits. The child loads the task itself (from its built-in name or
//! its file) and refuses to serve unless its model and spec match the parent's
//! ([`fingerprint`]), so a scene edited on disk meanwhile cannot make a worker simulate another
//! scene. The child's standard output goes to the parent's standard error (MuJoCo prints its
//! warnings to standard output).

use std::io::{Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::os::unix::net::UnixStream;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, OnceLock};

use s2s_data::{Image, InitialState, Outcome};

use crate::SimError;
use crate::env::{ARM_JOINTS, CAMERAS, Observation, Privileged, STATE_DIM, SimModel};
use crate::pool::{Job, Reply, WorkerEnvs};
use crate::task::{Task, TaskSource};
use crate::wire::{Dec, Enc, Garbled, MAX_MESSAGE, read_message, write_message};

/// Set to `1` in a worker process's environment.
const WORKER_ENV: &str = "S2S_ENV_WORKER";
/// Set in a worker's environment to its pool's process id (to find a pool's workers).
const WORKER_OF_ENV: &str = "S2S_ENV_WORKER_OF";
/// The most environments one worker is asked to hold.
const MAX_WORKER_ENVS: usize = 4096;
/// The first bytes of the parent's first message.
const MAGIC: &[u8] = b"s2s-env-worker 1";

static WORKER_PROGRAM: OnceLock<PathBuf> = OnceLock::new();

/// The program that serves worker processes, once [`serve_env_worker_if_asked`] ran in `main`.
pub(crate) fn worker_program() -> Option<&'static PathBuf> {
    WORKER_PROGRAM.get()
}

/// Call first in `main` of a program that runs [`crate::EnvPool`]s. In a worker process (one
/// this function's program started for a pool) it serves the pool and exits; elsewhere it
/// records that this program can serve workers, so pools that render use processes (unless
/// `S2S_ENV_PROCESSES=0`).
pub fn serve_env_worker_if_asked() {
    if std::env::var_os(WORKER_ENV).is_some_and(|value| value == "1") {
        let code = match serve() {
            Ok(()) => 0,
            Err(message) => {
                eprintln!("error: environment process {}: {message}", std::process::id());
                2
            }
        };
        std::process::exit(code);
    }
    if let Some(program) = this_program() {
        let _ = WORKER_PROGRAM.set(program);
    }
}

/// The path that starts this very program again, even if its file is replaced meanwhile (a
/// rebuild during a run): `/proc/self/exe` where it exists.
pub fn this_program() -> Option<PathBuf> {
    let this = std::path::Path::new("/proc/self/exe");
    if this.exists() { Some(this.to_path_buf()) } else { std::env::current_exe().ok() }
}

/// A hash of the compiled model (MuJoCo's binary format) and of the task's spec: what a worker
/// must share with its pool.
pub(crate) fn fingerprint(sim: &SimModel) -> Result<u64, SimError> {
    let mut buffer = vec![0u8; sim.model.size()];
    sim.model.save_to_buffer(&mut buffer).map_err(|error| SimError::Process(format!("cannot serialise the model: {error:?}")))?;
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    let derived = format!("{:?} {:?} {:?}", sim.task.spec, sim.home_qpos, sim.substeps);
    for byte in buffer.iter().chain(derived.as_bytes()) {
        hash = (hash ^ u64::from(*byte)).wrapping_mul(0x0100_0000_01b3);
    }
    Ok(hash)
}

/// The parent's side of one worker process.
pub(crate) struct ProcessWorker {
    child: Child,
    stream: Option<UnixStream>,
    stopped: bool,
    /// What every observation must look like: no images, or both cameras at this size.
    image_size: Option<(u32, u32)>,
    /// The environments of the job sent last, in order, which its reply must list.
    pending: Vec<usize>,
}

impl ProcessWorker {
    /// Starts a worker for `env_ids` (an arithmetic sequence) and sends it what to load; its
    /// first reply says it is ready.
    pub(crate) fn spawn(sim: &SimModel, fingerprint: u64, env_ids: &[usize], image_size: Option<(u32, u32)>) -> Result<ProcessWorker, SimError> {
        let program = worker_program().ok_or_else(|| {
            SimError::Process("this program cannot start environment processes (its main does not call serve_env_worker_if_asked)".into())
        })?;
        // Everything that can fail without a process comes first.
        let mut hello = Enc::default();
        hello.0.extend_from_slice(MAGIC);
        match &sim.task.source {
            TaskSource::Builtin(name) => {
                hello.u8(0);
                hello.str(name);
            }
            TaskSource::File(path) => {
                let path = path.to_str().ok_or_else(|| SimError::Process(format!("the task path {} is not UTF-8", path.display())))?;
                hello.u8(1);
                hello.str(path);
            }
        }
        hello.u64(fingerprint);
        let (first, stride) = (env_ids.first().copied().unwrap_or(0), env_ids.get(1).map_or(1, |second| second - env_ids[0]));
        hello.index(first);
        hello.index(stride);
        hello.index(env_ids.len());
        match image_size {
            Some((width, height)) => {
                hello.u8(1);
                hello.u32(width);
                hello.u32(height);
            }
            None => hello.u8(0),
        }
        let name = std::env::current_exe().map_or_else(|_| program.display().to_string(), |exe| exe.display().to_string());
        let cannot = |error: std::io::Error| {
            SimError::Process(format!("cannot start {name} as an environment worker: {error} (S2S_ENV_PROCESSES=0 runs the pool in threads)"))
        };
        let (ours, theirs) = UnixStream::pair().map_err(cannot)?;
        let output = std::io::stderr().as_fd().try_clone_to_owned().map_err(cannot)?;
        let child = Command::new(program)
            .arg0("s2s-env-worker")
            .env(WORKER_ENV, "1")
            .env(WORKER_OF_ENV, std::process::id().to_string())
            .stdin(Stdio::from(OwnedFd::from(theirs)))
            .stdout(Stdio::from(output))
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(cannot)?;
        let mut worker = ProcessWorker { child, stream: Some(ours), stopped: false, image_size, pending: Vec::new() };
        worker.write(&hello)?;
        Ok(worker)
    }

    fn write(&mut self, message: &Enc) -> Result<(), SimError> {
        let written = match &mut self.stream {
            Some(stream) => write_message(stream, message),
            None => Err(std::io::ErrorKind::BrokenPipe.into()),
        };
        written.map_err(|_| self.failed(None))
    }

    pub(crate) fn send(&mut self, job: &Job) -> Result<(), SimError> {
        self.pending = match job {
            Job::Reset(items) => items.iter().map(|(env, _)| *env).collect(),
            Job::Step(items) => items.iter().map(|(env, _)| *env).collect(),
            Job::Restore(items) => items.iter().map(|(env, _)| *env).collect(),
            Job::States(ids) | Job::Outcomes(ids) => ids.clone(),
        };
        self.write(&encode_job(job))
    }

    pub(crate) fn recv(&mut self) -> Result<Reply, SimError> {
        let message = match &mut self.stream {
            Some(stream) => read_message(stream),
            None => Err(std::io::ErrorKind::BrokenPipe.into()),
        };
        let reply = match message {
            Ok(Some(message)) => decode_reply(&message).and_then(|reply| self.check(reply)),
            Err(error) if error.kind() == std::io::ErrorKind::InvalidData => Err(error.to_string()),
            Ok(None) | Err(_) => return Err(self.failed(None)),
        };
        // Taken by this reply: the next one answers the next job.
        self.pending.clear();
        reply.map_err(|garbled| self.failed(Some(garbled)))?
    }

    /// A reply must answer the job sent: its environments in order, observations of the
    /// pool's shape.
    fn check(&self, reply: Result<Reply, SimError>) -> Result<Result<Reply, SimError>, Garbled> {
        let envs: Vec<usize> = match &reply {
            Ok(Reply::Observations(items)) => {
                let cameras = if self.image_size.is_some() { CAMERAS.len() } else { 0 };
                for (env, observation) in items {
                    let images = &observation.images;
                    let shaped = images.len() == cameras && images.iter().all(|image| Some((image.width, image.height)) == self.image_size);
                    if !shaped || observation.state.len() != STATE_DIM {
                        let sizes: Vec<(u32, u32)> = images.iter().map(|image| (image.width, image.height)).collect();
                        return Err(format!(
                            "environment {env}'s observation has images {sizes:?} and {} state values; the pool wants {cameras} of {:?} and {STATE_DIM}",
                            observation.state.len(),
                            self.image_size
                        ));
                    }
                }
                items.iter().map(|(env, _)| *env).collect()
            }
            Ok(Reply::Outcomes(items)) => items.iter().map(|(env, _)| *env).collect(),
            Ok(Reply::States(items)) => items.iter().map(|(env, _)| *env).collect(),
            Err(_) => return Ok(reply),
        };
        if envs != self.pending {
            return Err(format!("it answered for environments {envs:?}, not {:?}", self.pending));
        }
        Ok(reply)
    }

    /// The error for a worker that stopped answering, or answered `garbled`: it is stopped
    /// (killed if needed) and its exit named.
    fn failed(&mut self, garbled: Option<Garbled>) -> SimError {
        self.stream = None;
        if garbled.is_some() {
            let _ = self.child.kill();
        }
        self.stopped = true;
        let status = match self.child.wait() {
            Ok(status) => match (status.code(), status.signal()) {
                (Some(101), _) => "it panicked (its message is above)".to_string(),
                (Some(code), _) => format!("it exited with status {code}"),
                (None, Some(9)) => "it was killed by signal 9 (SIGKILL: out of memory, or killed by hand)".to_string(),
                (None, Some(signal)) => format!("it was killed by signal {signal}"),
                (None, None) => format!("it ended ({status})"),
            },
            Err(error) => format!("cannot wait for it: {error}"),
        };
        match garbled {
            Some(garbled) => SimError::Process(format!("process {} sent a garbled message ({garbled}); {status}", self.child.id())),
            None => SimError::Process(format!("process {} stopped answering: {status}", self.child.id())),
        }
    }

    /// Closes the socket, which ends the worker.
    pub(crate) fn close(&mut self) {
        self.stream = None;
    }

    pub(crate) fn wait(&mut self) {
        self.stream = None;
        if !self.stopped {
            self.stopped = true;
            let _ = self.child.wait();
        }
    }
}

impl Drop for ProcessWorker {
    /// A worker ends when its socket closes; it is reaped here (also one whose start failed half-way).
    fn drop(&mut self) {
        self.wait();
    }
}

/// A worker process's life: the parent's first message, then one reply per job until the
/// parent closes the socket.
fn serve() -> Result<(), String> {
    crate::render::rasterise_on_the_calling_thread();
    let descriptor = std::io::stdin().as_fd().try_clone_to_owned().map_err(|error| format!("no standard input: {error}"))?;
    let mut stream = UnixStream::from(descriptor);
    if stream.local_addr().is_err() {
        return Err(format!("standard input is not a pool's socket ({WORKER_ENV}=1 is for the workers a pool starts)"));
    }
    let hello = read_message(&mut stream).map_err(|error| format!("reading the pool's first message: {error}"))?.ok_or("the pool sent nothing")?;
    let mut envs = match start(&hello) {
        Ok(envs) => envs,
        Err(error) => {
            // The pool names the error; the worker only ends with a failure status.
            reply(&mut stream, &Err(error))?;
            std::process::exit(2);
        }
    };
    reply(&mut stream, &Ok(Reply::Observations(Vec::new())))?;
    loop {
        let message = match read_message(&mut stream) {
            Ok(Some(message)) => message,
            // The pool is gone (closed with a reply unread, or killed): the worker just ends.
            Ok(None) => return Ok(()),
            Err(error) if matches!(error.kind(), std::io::ErrorKind::ConnectionReset | std::io::ErrorKind::BrokenPipe) => return Ok(()),
            Err(error) => return Err(format!("reading a job: {error}")),
        };
        let job = decode_job(&message).map_err(|garbled| format!("a garbled job: {garbled}"))?;
        reply(&mut stream, &envs.run(job))?;
    }
}

/// Sends a reply. A pool that has gone (dropped after another worker's error) is no error: the
/// worker just ends.
fn reply(stream: &mut (impl Read + Write), reply: &Result<Reply, SimError>) -> Result<(), String> {
    let mut message = encode_reply(reply);
    if message.0.len() > MAX_MESSAGE {
        let size = message.0.len();
        message = encode_reply(&Err(SimError::Process(format!(
            "one worker's reply would be {size} bytes, over the limit of {MAX_MESSAGE}: use more workers or smaller images"
        ))));
    }
    match write_message(stream, &message) {
        Err(error) if !matches!(error.kind(), std::io::ErrorKind::BrokenPipe | std::io::ErrorKind::ConnectionReset) => {
            Err(format!("answering the pool: {error}"))
        }
        _ => Ok(()),
    }
}

fn start(hello: &[u8]) -> Result<WorkerEnvs, SimError> {
    let garbled = |garbled: Garbled| SimError::Process(format!("a garbled first message: {garbled}"));
    if !hello.starts_with(MAGIC) {
        return Err(SimError::Process("the first message is not from a seed2scale pool of this version".into()));
    }
    let mut dec = Dec::new(&hello[MAGIC.len()..]);
    let kind = dec.u8().map_err(garbled)?;
    let source = dec.string().map_err(garbled)?;
    let fingerprint_wanted = dec.u64().map_err(garbled)?;
    let (first, stride, n) = (dec.index().map_err(garbled)?, dec.index().map_err(garbled)?, dec.index().map_err(garbled)?);
    if stride == 0 || n > MAX_WORKER_ENVS || first.checked_add(stride.saturating_mul(n)).is_none() {
        return Err(garbled(format!("{n} environments from {first} every {stride}")));
    }
    let env_ids: Vec<usize> = (0..n).map(|i| first + i * stride).collect();
    let image_size = match dec.u8().map_err(garbled)? {
        0 => None,
        _ => Some((dec.u32().map_err(garbled)?, dec.u32().map_err(garbled)?)),
    };
    dec.finish().map_err(garbled)?;
    let task = if kind == 0 { Task::builtin(&source)? } else { Task::load(&source)? };
    let sim: Arc<SimModel> = SimModel::load(task)?;
    if fingerprint(&sim)? != fingerprint_wanted {
        return Err(SimError::Process(format!("the task '{source}' loads differently here than in the pool (were its files changed?)")));
    }
    WorkerEnvs::new(&sim, &env_ids, image_size)
}

fn encode_job(job: &Job) -> Enc {
    let mut enc = Enc::default();
    match job {
        Job::Reset(starts) => {
            enc.u8(0);
            enc.index(starts.len());
            for (env, start) in starts {
                enc.index(*env);
                enc.f64s(start);
            }
        }
        Job::Step(actions) => {
            enc.u8(1);
            enc.index(actions.len());
            for (env, action) in actions {
                enc.index(*env);
                enc.f32s(action);
            }
        }
        Job::Restore(states) => {
            enc.u8(2);
            enc.index(states.len());
            for (env, state) in states {
                enc.index(*env);
                encode_state(&mut enc, state);
            }
        }
        Job::States(ids) | Job::Outcomes(ids) => {
            enc.u8(if matches!(job, Job::States(_)) { 3 } else { 4 });
            enc.index(ids.len());
            for env in ids {
                enc.index(*env);
            }
        }
    }
    enc
}

fn decode_job(message: &[u8]) -> Result<Job, Garbled> {
    let mut dec = Dec::new(message);
    let tag = dec.u8()?;
    // Each count is checked against the smallest encoding of one item, so that what a count
    // reserves is at most a few times the message's own size.
    let job = match tag {
        0 => {
            let n = dec.count(4 + 4 + 16)?;
            Job::Reset((0..n).map(|_| Ok((dec.index()?, dec.f64_array::<2>()?))).collect::<Result<_, Garbled>>()?)
        }
        1 => {
            let n = dec.count(4 + 4)?;
            Job::Step((0..n).map(|_| Ok((dec.index()?, dec.f32s()?))).collect::<Result<_, Garbled>>()?)
        }
        2 => {
            let n = dec.count(4 + 8)?;
            Job::Restore((0..n).map(|_| Ok((dec.index()?, decode_state(&mut dec)?))).collect::<Result<_, Garbled>>()?)
        }
        3 | 4 => {
            let n = dec.count(4)?;
            let ids = (0..n).map(|_| dec.index()).collect::<Result<_, _>>()?;
            if tag == 3 { Job::States(ids) } else { Job::Outcomes(ids) }
        }
        other => return Err(format!("unknown job {other}")),
    };
    dec.finish()?;
    Ok(job)
}

fn encode_state(enc: &mut Enc, state: &InitialState) {
    enc.f64s(&state.qpos);
    enc.f64s(&state.qvel);
}

fn decode_state(dec: &mut Dec) -> Result<InitialState, Garbled> {
    Ok(InitialState { qpos: dec.f64s()?, qvel: dec.f64s()? })
}

fn encode_reply(reply: &Result<Reply, SimError>) -> Enc {
    let mut enc = Enc::default();
    match reply {
        Ok(Reply::Observations(observations)) => {
            enc.u8(0);
            enc.index(observations.len());
            for (env, observation) in observations {
                enc.index(*env);
                enc.u32(observation.step);
                enc.index(observation.images.len());
                for image in &observation.images {
                    enc.u32(image.width);
                    enc.u32(image.height);
                    enc.bytes(&image.rgb);
                }
                enc.f32s(&observation.state);
                let p = &observation.privileged;
                for values in [&p.object_pos_m[..], &p.object_quat, &p.target_pos_m, &p.tcp_pos_m, &p.tcp_quat, &p.arm_qpos] {
                    enc.f64s(values);
                }
            }
        }
        Ok(Reply::Outcomes(outcomes)) => {
            enc.u8(1);
            enc.index(outcomes.len());
            for (env, outcome) in outcomes {
                enc.index(*env);
                enc.u8(u8::from(outcome.success));
                enc.f64s(&outcome.final_object_pos_m);
                enc.f64s(&outcome.target_pos_m);
                enc.u8(u8::from(outcome.dropped));
                enc.u32(outcome.table_contact_steps);
                match outcome.success_step {
                    Some(step) => {
                        enc.u8(1);
                        enc.u32(step);
                    }
                    None => enc.u8(0),
                }
            }
        }
        Ok(Reply::States(states)) => {
            enc.u8(2);
            enc.index(states.len());
            for (env, state) in states {
                enc.index(*env);
                encode_state(&mut enc, state);
            }
        }
        Err(error) => {
            enc.u8(3);
            let (kind, message) = match error {
                SimError::BadAction(message) => (1, message.clone()),
                SimError::BadState(message) => (2, message.clone()),
                SimError::Renderer(message) => (3, message.clone()),
                SimError::Controller(message) => (4, message.clone()),
                // Decoded as `Process` again: its own words, without the variant's prefix.
                SimError::Process(message) => (0, message.clone()),
                other => (0, other.to_string()),
            };
            enc.u8(kind);
            enc.str(&message);
        }
    }
    enc
}

/// A worker's reply; `Ok(Err(..))` is the worker's own error, passed on as the pool's.
fn decode_reply(message: &[u8]) -> Result<Result<Reply, SimError>, Garbled> {
    let mut dec = Dec::new(message);
    let tag = dec.u8()?;
    let reply = match tag {
        0 => {
            // An observation's smallest encoding: environment, step, camera count, the state's
            // count and six arrays of the world state (23 values).
            let n = dec.count(4 + 4 + 4 + 4 + 6 * 4 + 23 * 8)?;
            let mut observations = Vec::with_capacity(n);
            for _ in 0..n {
                let env = dec.index()?;
                let step = dec.u32()?;
                let cameras = dec.count(12)?;
                let mut images = Vec::with_capacity(cameras);
                for _ in 0..cameras {
                    let (width, height) = (dec.u32()?, dec.u32()?);
                    let rgb = dec.bytes()?;
                    if rgb.len() as u64 != u64::from(width) * u64::from(height) * 3 {
                        return Err(format!("an image of {width}x{height} has {} bytes", rgb.len()));
                    }
                    images.push(Image::new(width, height, rgb));
                }
                let state = dec.f32s()?;
                let privileged = Privileged {
                    object_pos_m: dec.f64_array::<3>()?,
                    object_quat: dec.f64_array::<4>()?,
                    target_pos_m: dec.f64_array::<3>()?,
                    tcp_pos_m: dec.f64_array::<3>()?,
                    tcp_quat: dec.f64_array::<4>()?,
                    arm_qpos: dec.f64_array::<ARM_JOINTS>()?,
                };
                observations.push((env, Observation { step, images, state, privileged }));
            }
            Ok(Reply::Observations(observations))
        }
        1 => {
            let n = dec.count(4 + 1 + 2 * (4 + 24) + 1 + 4 + 1)?;
            let mut outcomes = Vec::with_capacity(n);
            for _ in 0..n {
                let env = dec.index()?;
                let success = dec.u8()? != 0;
                let final_object_pos_m = dec.f64_array::<3>()?;
                let target_pos_m = dec.f64_array::<3>()?;
                let dropped = dec.u8()? != 0;
                let table_contact_steps = dec.u32()?;
                let success_step = if dec.u8()? != 0 { Some(dec.u32()?) } else { None };
                outcomes.push((env, Outcome { success, final_object_pos_m, target_pos_m, dropped, table_contact_steps, success_step }));
            }
            Ok(Reply::Outcomes(outcomes))
        }
        2 => {
            let n = dec.count(4 + 8)?;
            Ok(Reply::States((0..n).map(|_| Ok((dec.index()?, decode_state(&mut dec)?))).collect::<Result<_, Garbled>>()?))
        }
        3 => {
            let kind = dec.u8()?;
            let message = dec.string()?;
            Err(match kind {
                1 => SimError::BadAction(message),
                2 => SimError::BadState(message),
                3 => SimError::Renderer(message),
                4 => SimError::Controller(message),
                _ => SimError::Process(message),
            })
        }
        other => return Err(format!("unknown reply {other}")),
    };
    dec.finish()?;
    Ok(reply)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_and_replies_round_trip() {
        let state = InitialState { qpos: vec![0.5, -1.25], qvel: vec![3.0] };
        let jobs = [
            Job::Reset(vec![(0, [0.5, -0.1]), (2, [0.45, 0.05])]),
            Job::Step(vec![(1, vec![0.1; 8])]),
            Job::Restore(vec![(3, state.clone())]),
            Job::States(vec![0, 2]),
            Job::Outcomes(vec![1]),
        ];
        for job in &jobs {
            let back = decode_job(&encode_job(job).0).unwrap();
            assert_eq!(format!("{job:?}"), format!("{back:?}"));
        }
        let observation = Observation {
            step: 9,
            images: vec![Image::new(2, 1, vec![1, 2, 3, 4, 5, 6]), Image::black(2, 2)],
            state: vec![0.25; 8],
            privileged: Privileged {
                object_pos_m: [1.0, 2.0, 3.0],
                object_quat: [1.0, 0.0, 0.0, 0.0],
                target_pos_m: [0.1, 0.2, 0.3],
                tcp_pos_m: [0.4, 0.5, 0.6],
                tcp_quat: [0.0, 1.0, 0.0, 0.0],
                arm_qpos: [0.7; ARM_JOINTS],
            },
        };
        let outcome = Outcome {
            success: true,
            final_object_pos_m: [0.5, 0.0, 0.8],
            target_pos_m: [0.5, 0.1, 0.8],
            dropped: false,
            table_contact_steps: 4,
            success_step: Some(120),
        };
        match decode_reply(&encode_reply(&Ok(Reply::Observations(vec![(5, observation.clone())]))).0).unwrap().unwrap() {
            Reply::Observations(back) => {
                assert_eq!(back[0].0, 5);
                assert_eq!(back[0].1.images, observation.images);
                assert_eq!((back[0].1.step, &back[0].1.state, back[0].1.privileged), (9, &observation.state, observation.privileged));
            }
            _ => panic!("not observations"),
        }
        match decode_reply(&encode_reply(&Ok(Reply::Outcomes(vec![(1, outcome.clone())]))).0).unwrap().unwrap() {
            Reply::Outcomes(back) => assert_eq!(back, vec![(1, outcome)]),
            _ => panic!("not outcomes"),
        }
        match decode_reply(&encode_reply(&Ok(Reply::States(vec![(3, state.clone())]))).0).unwrap().unwrap() {
            Reply::States(back) => assert_eq!(back, vec![(3, state)]),
            _ => panic!("not states"),
        }
        let error = decode_reply(&encode_reply(&Err(SimError::BadState("two qpos".into()))).0).unwrap().err().unwrap();
        assert!(matches!(error, SimError::BadState(message) if message == "two qpos"));
        let error = decode_reply(&encode_reply(&Err(SimError::Process("no such task".into()))).0).unwrap().err().unwrap();
        assert_eq!(error.to_string(), "an environment process failed: no such task");
        // An image whose bytes do not match its size, and an unknown tag, are garbled.
        let mut bad = encode_reply(&Ok(Reply::Observations(vec![(0, observation)]))).0;
        bad[17] = 9; // the first image's width: tag, count, environment, step, cameras, then it
        assert!(decode_reply(&bad).unwrap_err().contains("has 6 bytes"));
        assert!(decode_reply(&[7]).unwrap_err().contains("unknown reply"));
        assert!(decode_job(&[9, 0, 0, 0, 0]).unwrap_err().contains("unknown job"));
    }
}
