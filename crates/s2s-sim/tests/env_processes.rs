//! A pool in worker processes gives the observations of a pool in worker threads, bit for bit,
//! passes the workers' errors on, names a worker that died, and refuses a task whose files
//! changed under it.
//!
//! A test binary of its own without libtest's harness: the pool starts this very binary as its
//! workers, so `main` must serve them first (as `s2s` and `s2s-bench` do).
#![allow(clippy::unwrap_used, clippy::print_stdout, reason = "a test: a failure is the test failing")]

use std::path::Path;
use std::sync::Arc;

use s2s_sim::{EnvPool, Isolation, Observation, PoolConfig, SimError, SimModel, Task};

const NAME: &str = "env_processes";

/// Set for the copy of this binary that holds a pool until it is killed.
const HOLD: &str = "S2S_TEST_HOLD_A_POOL";

fn main() {
    s2s_sim::serve_env_worker_if_asked();
    if std::env::var_os(HOLD).is_some() {
        hold_a_pool();
        return;
    }
    // `cargo test` passes its own arguments to every test binary: filters, `--skip F`, `--list`.
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|arg| arg == "--list") {
        println!("{NAME}: test");
        return;
    }
    let skipped = args.windows(2).any(|pair| pair[0] == "--skip" && NAME.contains(pair[1].as_str()));
    let filters: Vec<&String> =
        args.iter().enumerate().filter(|(i, arg)| !arg.starts_with('-') && (*i == 0 || args[i - 1] != "--skip")).map(|(_, arg)| arg).collect();
    if skipped || (!filters.is_empty() && !filters.iter().any(|filter| NAME.contains(filter.as_str()))) {
        println!("{NAME}: filtered out");
        return;
    }
    processes_give_the_threads_observations();
    a_dead_worker_is_named_and_errors_pass_through();
    a_task_changed_on_disk_is_refused();
    workers_end_with_a_killed_pool();
    println!("{NAME}: 4 checks passed");
}

/// In the copy started by [`workers_end_with_a_killed_pool`]: a pool in processes, then wait
/// for standard input to end (it never does: the copy is killed).
fn hold_a_pool() {
    let mut pool =
        EnvPool::with_isolation(sim("cylinder-to-box"), PoolConfig { envs: 2, threads: 2, image_size: Some((32, 32)) }, Isolation::Processes)
            .unwrap();
    pool.reset(vec![(0, [0.5, -0.1]), (1, [0.45, -0.2])]).unwrap();
    println!("ready");
    let mut rest = String::new();
    let _ = std::io::Read::read_to_string(&mut std::io::stdin(), &mut rest);
}

fn workers_end_with_a_killed_pool() {
    use std::io::BufRead;
    let mut holder = std::process::Command::new(std::env::current_exe().unwrap())
        .env(HOLD, "1")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(holder.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "ready");
    let workers = workers_of(holder.id());
    assert_eq!(workers.len(), 2, "the holder's two workers: {workers:?}");
    assert!(std::process::Command::new("kill").args(["-9", &holder.id().to_string()]).status().unwrap().success());
    holder.wait().unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while !workers_of(holder.id()).is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert_eq!(workers_of(holder.id()), Vec::<u32>::new(), "workers outlived their killed pool");
}

/// The live processes that are environment workers of process `pool` (named `s2s-env-worker`,
/// with `S2S_ENV_WORKER_OF=pool`).
fn workers_of(pool: u32) -> Vec<u32> {
    let marker = format!("S2S_ENV_WORKER_OF={pool}");
    let Ok(entries) = std::fs::read_dir("/proc") else { return Vec::new() };
    entries
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            let pid: u32 = path.file_name()?.to_str()?.parse().ok()?;
            let status = std::fs::read_to_string(path.join("status")).ok()?;
            // A zombie is dead already, only not yet reaped by its new parent.
            if status.lines().any(|line| line.starts_with("State:") && line.contains('Z')) {
                return None;
            }
            let environ = std::fs::read(path.join("environ")).ok()?;
            let cmdline = std::fs::read(path.join("cmdline")).ok()?;
            (cmdline.starts_with(b"s2s-env-worker") && environ.split(|b| *b == 0).any(|var| var == marker.as_bytes())).then_some(pid)
        })
        .collect()
}

fn sim(task: &str) -> Arc<SimModel> {
    SimModel::load(Task::load(task).unwrap()).unwrap()
}

fn action(home: &[f64], step: u32, env: usize) -> Vec<f32> {
    let phase = f64::from(step) * 0.07 + env as f64;
    let mut action: Vec<f32> = home.iter().enumerate().map(|(j, q)| (q + 0.25 * (phase + j as f64).sin()) as f32).collect();
    action.push(if step % 20 < 10 { 0.04 } else { 0.0 });
    action
}

fn same(a: &[(usize, Observation)], b: &[(usize, Observation)], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: counts");
    for ((ea, oa), (eb, ob)) in a.iter().zip(b) {
        assert_eq!(ea, eb, "{what}: environment order");
        assert_eq!(oa.step, ob.step, "{what}: step of env {ea}");
        assert_eq!(oa.state, ob.state, "{what}: state of env {ea}");
        assert_eq!(oa.privileged, ob.privileged, "{what}: world state of env {ea}");
        assert_eq!(oa.images.len(), 2, "{what}: both cameras");
        assert!(oa.images == ob.images, "{what}: pixels of env {ea}");
    }
}

fn processes_give_the_threads_observations() {
    let sim = sim("cylinder-to-box");
    let config = PoolConfig { envs: 5, threads: 2, image_size: Some((32, 32)) };
    let mut threads = EnvPool::with_isolation(sim.clone(), config, Isolation::Threads).unwrap();
    let mut processes = EnvPool::with_isolation(sim.clone(), config, Isolation::Processes).unwrap();
    let starts: Vec<(usize, [f64; 2])> = (0..5).map(|e| (e, [0.45 + 0.03 * e as f64, -0.2 + 0.05 * e as f64])).collect();
    same(&threads.reset(starts.clone()).unwrap(), &processes.reset(starts).unwrap(), "reset");
    let home = sim.home_qpos;
    let mut moved = false;
    for step in 0..40 {
        // Every step all but one environment, to deal uneven jobs to the workers.
        let actions: Vec<(usize, Vec<f32>)> = (0..5).filter(|e| (step as usize) % 5 != *e).map(|e| (e, action(&home, step, e))).collect();
        let (a, b) = (threads.step(actions.clone()).unwrap(), processes.step(actions).unwrap());
        same(&a, &b, &format!("step {step}"));
        moved |= a[0].1.images != a.last().unwrap().1.images;
    }
    assert!(moved, "the environments drew different pictures");
    let ids: Vec<usize> = (0..5).collect();
    let saved = threads.states(ids.clone()).unwrap();
    assert_eq!(saved, processes.states(ids.clone()).unwrap());
    assert_eq!(threads.outcomes(ids.clone()).unwrap(), processes.outcomes(ids).unwrap());
    // A state put back (environment 3's into environment 0) looks the same both ways.
    let restore = vec![(0, saved[3].1.clone()), (4, saved[1].1.clone())];
    same(&threads.restore(restore.clone()).unwrap(), &processes.restore(restore).unwrap(), "restore");
    // One worker's error while the other succeeds: the error is returned, and no reply is left
    // queued to answer the next job.
    let bad = s2s_sim::InitialState { qpos: vec![0.0; 3], qvel: vec![0.0; 2] };
    let mixed = vec![(0, bad), (1, saved[2].1.clone())];
    assert!(matches!(threads.restore(mixed.clone()), Err(SimError::BadState(_))));
    assert!(matches!(processes.restore(mixed), Err(SimError::BadState(_))));
    let actions: Vec<(usize, Vec<f32>)> = (0..5).map(|e| (e, action(&home, 41, e))).collect();
    let (a, b) = (threads.step(actions.clone()).unwrap(), processes.step(actions).unwrap());
    same(&a, &b, "after an error");
    assert_eq!(
        a.iter().map(|(_, o)| o.step).collect::<Vec<_>>(),
        [1, 1, 33, 33, 1],
        "restored environments start again at 0; the others took 32 of the 40 steps"
    );
    // Without images the pool in processes works too.
    let mut blind = EnvPool::with_isolation(sim.clone(), PoolConfig { envs: 2, threads: 2, image_size: None }, Isolation::Processes).unwrap();
    assert!(blind.reset(vec![(1, [0.5, -0.1])]).unwrap()[0].1.images.is_empty());
}

fn a_dead_worker_is_named_and_errors_pass_through() {
    let sim = sim("chip-to-basket");
    let before = workers_of(std::process::id());
    let mut pool =
        EnvPool::with_isolation(sim.clone(), PoolConfig { envs: 2, threads: 2, image_size: Some((32, 32)) }, Isolation::Processes).unwrap();
    let firsts = pool.reset(vec![(0, [0.5, -0.1]), (1, [0.45, -0.2])]).unwrap();
    // A worker's own error comes back as the same error a thread gives, and the pool goes on.
    let bad = s2s_sim::InitialState { qpos: vec![0.0; 3], qvel: vec![0.0; 2] };
    match pool.restore(vec![(1, bad)]) {
        Err(SimError::BadState(message)) => assert!(message.contains("got 3 and 2"), "{message}"),
        other => panic!("expected a bad state, got {:?}", other.map(|_| ())),
    }
    let hold = firsts[0].1.state.clone();
    pool.step(vec![(0, hold.clone()), (1, hold.clone())]).unwrap();
    // Kill one worker: the next step names it and how it ended.
    let workers: Vec<u32> = workers_of(std::process::id()).into_iter().filter(|pid| !before.contains(pid)).collect();
    assert_eq!(workers.len(), 2, "two worker processes: {workers:?}");
    let status = std::process::Command::new("kill").args(["-9", &workers[1].to_string()]).status().unwrap();
    assert!(status.success());
    let error = pool.step(vec![(0, hold.clone()), (1, hold)]).expect_err("a dead worker is an error");
    let message = error.to_string();
    assert!(matches!(error, SimError::Process(_)), "{message}");
    assert!(message.contains(&workers[1].to_string()) && message.contains("killed by signal 9"), "{message}");
    drop(pool);
    // Dropping the pool ended (and reaped) its workers.
    let left: Vec<u32> = workers_of(std::process::id()).into_iter().filter(|pid| workers.contains(pid)).collect();
    assert!(left.is_empty(), "workers still alive: {left:?}");
}

fn a_task_changed_on_disk_is_refused() {
    let dir = std::env::temp_dir().join(format!("s2s-env-processes-{}", std::process::id()));
    // A leftover of an earlier run with this process id would nest the copy.
    let _ = std::fs::remove_dir_all(&dir);
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    let copied = std::process::Command::new("cp").arg("-r").arg(&assets).arg(&dir).status().unwrap();
    assert!(copied.success(), "copying {}", assets.display());
    let task_dir = dir.join("tasks/cylinder-to-box");
    let sim = SimModel::load(Task::load(task_dir.to_str().unwrap()).unwrap()).unwrap();
    let config = PoolConfig { envs: 2, threads: 2, image_size: Some((32, 32)) };
    // Loaded from its files, the same task serves.
    EnvPool::with_isolation(sim.clone(), config, Isolation::Processes).unwrap().reset(vec![(0, [0.5, -0.1])]).unwrap();
    // The table's colour changed after the pool's own model was loaded.
    let scene = dir.join("tasks/common.xml");
    let text = std::fs::read_to_string(&scene).unwrap();
    let edited = text.replacen("<material name=\"table\" rgba=\"0.62 0.5 0.38 1\"", "<material name=\"table\" rgba=\"0.9 0.1 0.1 1\"", 1);
    assert_ne!(edited, text, "the scene names its table material so");
    std::fs::write(&scene, edited).unwrap();
    let error = EnvPool::with_isolation(sim, config, Isolation::Processes).err().expect("a changed scene is refused");
    assert!(error.to_string().contains("loads differently"), "{error}");
    std::fs::remove_dir_all(&dir).unwrap();
}
