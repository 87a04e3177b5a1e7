//! `s2s-bench`: measures speed on this machine and prints JSON lines for BENCHMARKS.md.
//! Run with `cargo run --release -p s2s-bench -- <benchmark>`.

use std::time::Instant;

use clap::{Parser, Subcommand};
use s2s_data::{DatasetFeatures, Episode, Frame, Image, LeRobotDataset, Origin, Provenance};
use s2s_policy::Policy;
use s2s_sim::{ACTION_DIM, Cameras, Env, EnvPool, Isolation, PoolConfig, SimModel, Task};

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    bench: Bench,
}

#[derive(Subcommand)]
enum Bench {
    /// The learned verifier: training from the seed episodes of `--seeds` and scoring every
    /// episode of `--rollouts`, decoding excluded (both read first), in ms.
    Learned {
        #[arg(long)]
        seeds: std::path::PathBuf,
        #[arg(long)]
        rollouts: std::path::PathBuf,
        #[arg(long, default_value_t = 5, value_parser = at_least_one::<u32>)]
        repeats: u32,
    },
    /// Environment control steps/s with both cameras rendered: one env on one core, and the
    /// pool over all cores.
    Env {
        #[arg(long, default_value = "cylinder-to-box")]
        task: String,
        #[arg(long, default_value_t = 96)]
        size: u32,
        #[arg(long, default_value_t = 300, value_parser = at_least_one::<u32>)]
        steps: u32,
    },
    /// Where a rendered step's time goes (make-current, mjv_updateScene, mjr_render, glFinish,
    /// glReadPixels, flip and copy), per camera frame, beside physics; `--task` takes a path, so
    /// a scene copy with other `<quality>` settings can be compared.
    Render {
        #[arg(long, default_value = "cylinder-to-box")]
        task: String,
        #[arg(long, default_value_t = 96)]
        size: u32,
        #[arg(long, default_value_t = 600, value_parser = at_least_one::<u32>)]
        steps: u32,
    },
    /// A stress test of the offscreen renderer, not a speed figure: each round starts
    /// `--threads` threads at once, each building its own renderer, drawing `--frames` steps of
    /// both cameras and dropping it, as an evaluation's pool does. A crash in Mesa ends the
    /// process (run it in a shell loop to count crashes); otherwise it prints the rounds done.
    RenderStress {
        #[arg(long, default_value = "cylinder-to-box")]
        task: String,
        #[arg(long, default_value_t = 32)]
        size: u32,
        #[arg(long, default_value_t = 20, value_parser = at_least_one::<u32>)]
        rounds: u32,
        /// Render threads at once, 1-64.
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..=64))]
        threads: u16,
        #[arg(long, default_value_t = 40, value_parser = at_least_one::<u32>)]
        frames: u32,
        /// Stack size of each render thread, 128-65536 KiB (Rust's default for a spawned thread
        /// is 2048; a renderer needs under 128, BENCHMARKS.md).
        #[arg(long, default_value_t = 2048, value_parser = clap::value_parser!(u32).range(128..=65536))]
        stack_kib: u32,
    },
    /// Rollouts of a cpu-preset collector (briefly trained on synthetic data) over the pool:
    /// environment steps/s with its batched inference, beside the pool's own rate with scripted
    /// actions, for each `--query-every`.
    Rollouts {
        #[arg(long, default_value = "cylinder-to-box")]
        task: String,
        #[arg(long, default_value_t = 8, value_parser = at_least_one::<usize>)]
        envs: usize,
        /// Steps per episode.
        #[arg(long, default_value_t = 60, value_parser = at_least_one::<u32>)]
        steps: u32,
        #[arg(long, value_delimiter = ',', default_value = "1,2,5", value_parser = at_least_one::<u32>)]
        query_every: Vec<u32>,
    },
    /// Collector training samples/s and inference latency (batch 1 and batched per env).
    Collector {
        #[arg(long, default_value = "cpu")]
        preset: String,
        #[arg(long, default_value_t = 16)]
        batch_size: usize,
        #[arg(long, default_value_t = 10)]
        steps: u64,
        /// Environments in the batched-inference measurement.
        #[arg(long, default_value_t = 16)]
        envs: usize,
        /// Input image size (default: the preset's), to compare with others at one size.
        #[arg(long)]
        image_size: Option<usize>,
        /// Data-parallel parts per batch (`TrainConfig::parts`).
        #[arg(long, default_value_t = 1)]
        parts: usize,
        /// The trunk's normalisation, `batch` or `group` (default: the preset's).
        #[arg(long, value_parser = parse_norm)]
        norm: Option<s2s_policy::NormKind>,
    },
    /// Target-model (flow matching) training samples/s and chunk latency (all Euler steps),
    /// batch 1 and batched.
    Target {
        #[arg(long, default_value = "cpu")]
        preset: String,
        #[arg(long, default_value_t = 16)]
        batch_size: usize,
        #[arg(long, default_value_t = 10)]
        steps: u64,
        #[arg(long, default_value_t = 16)]
        envs: usize,
        /// Data-parallel parts per batch (`TrainConfig::parts`).
        #[arg(long, default_value_t = 1)]
        parts: usize,
        /// (time, noise) draws per training sample (`flow.noise-draws`).
        #[arg(long, default_value_t = 1)]
        noise_draws: usize,
        /// Decay of the weight average kept while training (`train.ema-decay`; 0: none).
        #[arg(long, default_value_t = 0.0)]
        ema_decay: f64,
    },
    /// Forward and forward+backward time of each op of a collector preset's image trunk (the
    /// stem, its batch norm and pooling, each stage's 3x3 convolutions), one JSON line per op;
    /// `scripts/bench-ops-torch.py` times the same ops in PyTorch.
    Ops {
        #[arg(long, default_value = "cpu")]
        preset: String,
        /// Samples per batch (each has the preset's cameras).
        #[arg(long, default_value_t = 16, value_parser = at_least_one::<usize>)]
        batch_size: usize,
        #[arg(long, default_value_t = 10, value_parser = at_least_one::<usize>)]
        repeats: usize,
        /// Input image size (default: the preset's).
        #[arg(long)]
        image_size: Option<usize>,
        /// The trunk's normalisation, `batch` or `group` (default: the preset's): which norm
        /// layer each stage's row times.
        #[arg(long, value_parser = parse_norm)]
        norm: Option<s2s_policy::NormKind>,
    },
    /// The `vlm` verifier client: cost per rollout of frame sampling + JPEG (+ base64) encoding,
    /// and verdicts/s against a local OpenAI-compatible server that answers after a fixed delay,
    /// at several concurrency limits.
    Verifier {
        /// Server delay per answer, milliseconds.
        #[arg(long, default_value_t = 200)]
        delay_ms: u64,
        /// Rollouts judged per concurrency level.
        #[arg(long, default_value_t = 64)]
        rollouts: usize,
        #[arg(long, value_delimiter = ',', default_value = "1,8,32")]
        concurrency: Vec<usize>,
        /// Frames sampled per episode and their size.
        #[arg(long, default_value_t = 8)]
        frames: u32,
        #[arg(long, default_value_t = 224)]
        image_size: u32,
    },
    /// Dataset frames/s written (with video encoding) and read back (with decoding).
    Data {
        #[arg(long, default_value_t = 96)]
        size: u32,
        #[arg(long, default_value_t = 8)]
        episodes: usize,
        #[arg(long, default_value_t = 150)]
        frames: usize,
    },
}

/// A count of at least 1 (clap refuses anything else with a one-line error, exit 2).
fn at_least_one<T: std::str::FromStr + PartialOrd + From<u8>>(text: &str) -> Result<T, String> {
    match text.parse::<T>() {
        Ok(value) if value >= T::from(1) => Ok(value),
        _ => Err(format!("'{text}' is not a whole number of at least 1")),
    }
}

fn main() -> std::process::ExitCode {
    // First: in an environment process of a pool this serves the pool and exits.
    s2s_sim::serve_env_worker_if_asked();
    s2s_sim::render::rasterise_on_the_calling_thread();
    s2s_policy::train::one_kernel_thread_unless_told();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.bench {
        Bench::Learned { seeds, rollouts, repeats } => bench_learned(&seeds, &rollouts, repeats),
        Bench::Env { task, size, steps } => bench_env(&task, size, steps),
        Bench::Render { task, size, steps } => bench_render(&task, size, steps),
        Bench::RenderStress { task, size, rounds, threads, frames, stack_kib } => {
            bench_render_stress(&task, size, rounds, threads, frames, stack_kib)
        }
        Bench::Rollouts { task, envs, steps, query_every } => bench_rollouts(&task, envs, steps, &query_every),
        Bench::Ops { preset, batch_size, repeats, image_size, norm } => bench_ops(&preset, batch_size, repeats, image_size, norm),
        Bench::Data { size, episodes, frames } => bench_data(size, episodes, frames),
        Bench::Collector { preset, batch_size, steps, envs, image_size, parts, norm } => {
            bench_collector(&preset, batch_size, steps, envs, image_size, parts, norm)
        }
        Bench::Target { preset, batch_size, steps, envs, parts, noise_draws, ema_decay } => {
            bench_target(&preset, batch_size, steps, envs, parts, noise_draws, ema_decay)
        }
        Bench::Verifier { delay_ms, rollouts, concurrency, frames, image_size } => {
            bench_verifier(delay_ms, rollouts, &concurrency, frames, image_size)
        }
    }
}

fn bench_learned(seeds: &std::path::Path, rollouts: &std::path::Path, repeats: u32) -> anyhow::Result<()> {
    use s2s_verify::{LearnedModel, LearnedSettings, Sight};
    let seeds = LeRobotDataset::open(seeds)?;
    let seed_sights: Vec<Sight> = seeds
        .episodes()
        .iter()
        .filter(|m| m.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed))
        .map(|m| seeds.read_episode(m.episode_index, true).map_err(anyhow::Error::from).and_then(|e| Sight::of(&e).map_err(anyhow::Error::msg)))
        .collect::<anyhow::Result<_>>()?;
    let rollouts = LeRobotDataset::open(rollouts)?;
    let sights: Vec<Sight> = rollouts
        .episodes()
        .iter()
        .map(|m| rollouts.read_episode(m.episode_index, true).map_err(anyhow::Error::from).and_then(|e| Sight::of(&e).map_err(anyhow::Error::msg)))
        .collect::<anyhow::Result<_>>()?;
    let settings = LearnedSettings::default();
    let mut train_ms = Vec::new();
    let mut score_ms = Vec::new();
    for _ in 0..repeats {
        let started = Instant::now();
        let model = LearnedModel::train(&seed_sights, &[], &settings).map_err(anyhow::Error::msg)?;
        train_ms.push(started.elapsed().as_secs_f64() * 1e3);
        let started = Instant::now();
        for sight in &sights {
            std::hint::black_box(model.score(sight).map_err(anyhow::Error::msg)?);
        }
        score_ms.push(started.elapsed().as_secs_f64() * 1e3 / sights.len() as f64);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let frames = sights.first().map_or(0, |s| s.frames.len());
    let size = sights.first().and_then(|s| s.frames.first()).and_then(|f| f.first()).map_or(0, |i| i.width);
    println!(
        "{}",
        serde_json::json!({
            "bench": "learned", "seeds": seed_sights.len(), "rollouts": sights.len(), "frames_per_rollout": frames, "image_size": size,
            "train_ms_median": median(&mut train_ms), "score_ms_per_rollout_median": median(&mut score_ms),
        })
    );
    Ok(())
}

/// A gentle joint-space sweep around home, so the arm moves and the renderer redraws.
fn sweep_action(home: &[f64], step: u32) -> Vec<f32> {
    let phase = f64::from(step) * 0.05;
    let mut action: Vec<f32> = home.iter().enumerate().map(|(j, q)| (q + 0.2 * (phase + j as f64).sin()) as f32).collect();
    action.push(0.04);
    assert_eq!(action.len(), ACTION_DIM);
    action
}

fn bench_env(task: &str, size: u32, steps: u32) -> anyhow::Result<()> {
    let sim = SimModel::load(Task::load(task)?)?;
    let home = sim.home_qpos;
    // One env, one core, physics + both cameras.
    let mut env = Env::new(sim.clone());
    let mut cameras = Cameras::new(&sim, size, size)?;
    env.reset([0.5, -0.1]);
    let start = Instant::now();
    for step in 0..steps {
        env.step(&sweep_action(&home, step))?;
        env.observe(Some(&mut cameras))?;
    }
    let single = f64::from(steps) / start.elapsed().as_secs_f64();
    // Physics only.
    env.reset([0.5, -0.1]);
    let start = Instant::now();
    for step in 0..steps {
        env.step(&sweep_action(&home, step))?;
    }
    let physics_only = f64::from(steps) / start.elapsed().as_secs_f64();
    // The pool on every core, in worker threads and in worker processes.
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let envs = threads * 4;
    let mut pooled = serde_json::Map::new();
    for isolation in [Isolation::Threads, Isolation::Processes] {
        let mut pool = EnvPool::with_isolation(sim.clone(), PoolConfig { envs, threads, image_size: Some((size, size)) }, isolation)?;
        pool.reset((0..envs).map(|e| (e, [0.5, -0.1])).collect())?;
        let start = Instant::now();
        for step in 0..steps / 4 {
            pool.step((0..envs).map(|e| (e, sweep_action(&home, step))).collect())?;
        }
        let rate = (envs as f64 * f64::from(steps / 4)) / start.elapsed().as_secs_f64();
        pooled.insert(isolation.name().into(), rate.into());
    }
    println!(
        "{}",
        serde_json::json!({
            "bench": "env", "task": task, "image_size": size, "substeps_per_step": sim.substeps,
            "single_env_steps_per_s": single, "single_env_physics_only_steps_per_s": physics_only,
            "pool_envs": envs, "pool_workers": threads, "pool_steps_per_s": pooled,
        })
    );
    Ok(())
}

fn bench_render(task: &str, size: u32, steps: u32) -> anyhow::Result<()> {
    let sim = SimModel::load(Task::load(task)?)?;
    let home = sim.home_qpos;
    let lp_threads = std::env::var("LP_NUM_THREADS").unwrap_or_default();
    {
        let mut env = Env::new(sim.clone());
        let mut cameras = Cameras::new(&sim, size, size)?;
        env.reset([0.5, -0.1]);
        for step in 0..20 {
            env.step(&sweep_action(&home, step))?;
            env.observe(Some(&mut cameras))?;
        }
        cameras.enable_profiling();
        let mut physics = std::time::Duration::ZERO;
        let start = Instant::now();
        for step in 0..steps {
            let before = Instant::now();
            env.step(&sweep_action(&home, step))?;
            physics += before.elapsed();
            env.observe(Some(&mut cameras))?;
        }
        let elapsed = start.elapsed();
        let times = cameras.profile().expect("profiling was enabled");
        let per_frame_ms = |d: std::time::Duration| d.as_secs_f64() * 1e3 / times.frames as f64;
        println!(
            "{}",
            serde_json::json!({
                "bench": "render", "task": task, "image_size": size,
                "lp_num_threads": lp_threads, "cameras": times.frames / times.steps,
                "ms_per_frame": {
                    "make_current": per_frame_ms(times.make_current), "update_scene": per_frame_ms(times.update_scene),
                    "draw": per_frame_ms(times.draw), "finish": per_frame_ms(times.finish),
                    "read": per_frame_ms(times.read), "copy": per_frame_ms(times.copy), "total": per_frame_ms(times.total()),
                },
                "physics_ms_per_step": physics.as_secs_f64() * 1e3 / f64::from(steps),
                "single_env_steps_per_s": f64::from(steps) / elapsed.as_secs_f64(),
            })
        );
    }
    Ok(())
}

fn bench_render_stress(task: &str, size: u32, rounds: u32, threads: u16, frames: u32, stack_kib: u32) -> anyhow::Result<()> {
    let sim = SimModel::load(Task::load(task)?)?;
    let start = Instant::now();
    for round in 0..rounds {
        std::thread::scope(|scope| -> anyhow::Result<()> {
            let workers: Vec<_> = (0..threads)
                .map(|thread| {
                    let sim = &sim;
                    std::thread::Builder::new().stack_size(stack_kib as usize * 1024).spawn_scoped(scope, move || -> anyhow::Result<()> {
                        let mut env = Env::new(sim.clone());
                        let mut cameras = Cameras::new(sim, size, size)?;
                        env.reset([0.45 + 0.01 * thread as f64, -0.1]);
                        for step in 0..frames {
                            env.step(&sweep_action(&sim.home_qpos, step + round))?;
                            env.observe(Some(&mut cameras))?;
                        }
                        Ok(())
                    })
                })
                .collect::<Result<_, _>>()?;
            for worker in workers {
                worker.join().map_err(|_| anyhow::anyhow!("a render thread panicked"))??;
            }
            Ok(())
        })?;
    }
    let lp_threads = std::env::var("LP_NUM_THREADS").unwrap_or_default();
    println!(
        "{}",
        serde_json::json!({"bench": "render-stress", "task": task, "image_size": size, "rounds": rounds, "threads": threads,
            "frames": frames, "stack_kib": stack_kib, "lp_num_threads": lp_threads, "seconds": start.elapsed().as_secs_f64()})
    );
    Ok(())
}

/// Two 8-dim cameras' worth of synthetic features at `size` pixels.
fn bench_features(size: u32) -> DatasetFeatures {
    DatasetFeatures {
        fps: 15,
        robot_type: "bench".into(),
        cameras: vec!["front".into(), "wrist".into()],
        image_height: size,
        image_width: size,
        state_names: (0..8).map(|i| format!("s{i}")).collect(),
        action_names: (0..8).map(|i| format!("a{i}")).collect(),
        environment_state_names: Vec::new(),
        world_state: Default::default(),
    }
}

fn synthetic_episode(index: usize, frames: usize, size: u32) -> Episode {
    let image = |t: usize, c: usize| {
        let rgb = (0..size * size)
            .flat_map(|p| {
                let (x, y) = (p % size, p / size);
                [((x + t as u32) % 256) as u8, ((y * 2 + c as u32 * 50) % 256) as u8, ((x ^ y) % 256) as u8]
            })
            .collect();
        Image::new(size, size, rgb)
    };
    Episode {
        task: "bench".into(),
        instruction: "benchmark".into(),
        fps: 15,
        cameras: vec!["front".into(), "wrist".into()],
        frames: (0..frames)
            .map(|t| Frame {
                images: vec![image(t, 0), image(t, 1)],
                state: vec![t as f32; 8],
                environment_state: Vec::new(),
                action: vec![index as f32; 8],
                timestamp_secs: t as f32 / 15.0,
            })
            .collect(),
        provenance: Provenance::unverified(Origin::Collector, Some(0), index as u64, [0.5, 0.0]),
        outcome: None,
    }
}

fn bench_data(size: u32, episodes: usize, frames: usize) -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let root = dir.path().join("ds");
    let features = bench_features(size);
    let batch: Vec<Episode> = (0..episodes).map(|i| synthetic_episode(i, frames, size)).collect();
    let mut dataset = LeRobotDataset::create(&root, features)?;
    let start = Instant::now();
    dataset.append(&batch)?;
    let write_secs = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let reopened = LeRobotDataset::open(&root)?;
    let mut read_frames = 0;
    for index in 0..episodes as u64 {
        read_frames += reopened.read_episode(index, true)?.len();
    }
    let read_secs = start.elapsed().as_secs_f64();
    // Admitting every episode, cut to its first two thirds (as the run admits a rollout into D):
    // decoded and encoded again, as before, against its packets copied.
    let keep = (frames * 2 / 3).max(1);
    let cut = |index: u64, with_images: bool| -> anyhow::Result<Episode> {
        let mut episode = reopened.read_episode(index, with_images)?;
        episode.frames.truncate(keep);
        Ok(episode)
    };
    let mut reencoded = LeRobotDataset::create(&dir.path().join("reencoded"), bench_features(size))?;
    let start = Instant::now();
    let decoded = (0..episodes as u64).map(|index| cut(index, true)).collect::<anyhow::Result<Vec<_>>>()?;
    reencoded.append(&decoded)?;
    let reencode_secs = start.elapsed().as_secs_f64();
    let mut copied = LeRobotDataset::create(&dir.path().join("copied"), bench_features(size))?;
    let start = Instant::now();
    let rows = (0..episodes as u64).map(|index| Ok((index, cut(index, false)?))).collect::<anyhow::Result<Vec<_>>>()?;
    copied.append_copied(&reopened, &rows)?;
    let copy_secs = start.elapsed().as_secs_f64();
    let total = (episodes * frames) as f64;
    let admitted = (episodes * keep) as f64;
    println!(
        "{}",
        serde_json::json!({
            "bench": "data", "image_size": size, "cameras": 2, "episodes": episodes, "frames": total,
            "write_frames_per_s": total / write_secs, "read_frames_per_s": read_frames as f64 / read_secs,
            "admit_frames": admitted, "admit_reencoded_frames_per_s": admitted / reencode_secs, "admit_copied_frames_per_s": admitted / copy_secs,
        })
    );
    Ok(())
}

/// Synthetic training episodes at `size` pixels (4 episodes of 60 frames).
fn bench_set(size: u32) -> anyhow::Result<s2s_policy::TrainingSet> {
    use s2s_policy::{TrainingEpisode, TrainingSet};
    let episodes: Vec<TrainingEpisode> = (0..4)
        .map(|e| {
            let episode = synthetic_episode(e, 60, size);
            TrainingEpisode {
                instruction: "benchmark the collector".into(),
                images: episode.frames.iter().map(|f| f.images.iter().map(|i| i.rgb.clone()).collect()).collect(),
                states: episode.frames.iter().map(|f| f.state.clone()).collect(),
                actions: episode.frames.iter().map(|f| f.action.clone()).collect(),
            }
        })
        .collect();
    Ok(TrainingSet::from_episodes(bench_features(size), episodes)?)
}

/// Median milliseconds of one `predict` over batch 1 and over `envs` inputs.
fn time_predictions(policy: &dyn Policy, size: u32, envs: usize) -> anyhow::Result<(f64, f64)> {
    use s2s_policy::PolicyInput;
    let image = Image::new(size, size, vec![128; (size * size * 3) as usize]);
    let images = vec![image.clone(), image];
    let state = vec![0.0f32; 8];
    let input = || PolicyInput { images: &images, state: &state, instruction: "benchmark the collector" };
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let time = |n: usize, repeats: usize| -> anyhow::Result<f64> {
        let inputs: Vec<PolicyInput> = (0..n).map(|_| input()).collect();
        policy.predict(&inputs)?;
        let mut samples = Vec::new();
        for _ in 0..repeats {
            let start = Instant::now();
            policy.predict(&inputs)?;
            samples.push(start.elapsed().as_secs_f64() * 1000.0);
        }
        Ok(median(samples))
    };
    Ok((time(1, 10)?, time(envs, 5)?))
}

/// Seconds per training step, from the times each step was reported (warm-up steps excluded).
fn step_secs(step_started: &[Instant], warmup: usize) -> f64 {
    let timed = &step_started[warmup..];
    timed.last().expect("at least two timed steps").duration_since(timed[0]).as_secs_f64() / (timed.len() - 1) as f64
}

fn bench_rollouts(task: &str, envs: usize, steps: u32, query_every: &[u32]) -> anyhow::Result<()> {
    use s2s_data::Provenance;
    use s2s_engine::collector::{EnsembleSettings, PolicyController};
    use s2s_policy::{CollectorPolicy, SuperTinyConfig, TextEncoder, TrainConfig};
    use s2s_sim::{EpisodeRequest, run_episodes};
    let sim = SimModel::load(Task::load(task)?)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let size = 96;
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs, threads, image_size: Some((size, size)) })?;
    // The pool alone, scripted actions.
    let home = sim.home_qpos;
    pool.reset((0..envs).map(|e| (e, [0.5, -0.1])).collect())?;
    let start = Instant::now();
    for step in 0..steps {
        pool.step((0..envs).map(|e| (e, sweep_action(&home, step))).collect())?;
    }
    let pool_rate = (envs as f64 * f64::from(steps)) / start.elapsed().as_secs_f64();
    // A collector: 2 training steps on synthetic data are enough to time inference.
    let model = SuperTinyConfig::preset("cpu", 2, s2s_sim::STATE_DIM, ACTION_DIM).ok_or_else(|| anyhow::anyhow!("no cpu preset"))?;
    let set = rollout_bench_set(size)?;
    let config = TrainConfig { steps: 2, batch_size: 4, warmup_steps: 1, ..TrainConfig::default() };
    let checkpoint = s2s_policy::train(&set, &model, &TextEncoder::Hashed { dim: model.text_dim }, &config, None, |_| {})?;
    let policy = CollectorPolicy::from_checkpoint(checkpoint);
    for &every in query_every {
        let mut controller =
            PolicyController::new(&policy, "benchmark the collector", EnsembleSettings { query_every: every, ..EnsembleSettings::default() });
        let requests: Vec<EpisodeRequest> = (0..envs)
            .map(|i| EpisodeRequest {
                start_xy_m: sim.task.spec.start_area.lerp(0.5, i as f64 / envs.max(2) as f64),
                seed: i as u64,
                provenance: Provenance::unverified(s2s_data::Origin::Collector, Some(0), i as u64, [0.5, 0.0]),
            })
            .collect();
        let start = Instant::now();
        let episodes = run_episodes(&mut pool, &mut controller, requests, steps, |_| {})?;
        let env_steps: usize = episodes.iter().map(|e| e.len()).sum();
        let rate = env_steps as f64 / start.elapsed().as_secs_f64();
        println!(
            "{}",
            serde_json::json!({
                "bench": "rollouts", "task": task, "envs": envs, "workers": threads, "query_every": every,
                "isolation": pool.isolation().name(),
                "env_steps": env_steps, "rollout_steps_per_s": rate, "pool_steps_per_s": pool_rate,
                "fraction_of_pool": rate / pool_rate,
            })
        );
    }
    Ok(())
}

/// Synthetic training data with the simulator's state and action sizes.
fn rollout_bench_set(size: u32) -> anyhow::Result<s2s_policy::TrainingSet> {
    let mut set = bench_set(size)?;
    for episode in &mut set.episodes {
        let episode = std::sync::Arc::make_mut(episode);
        for row in episode.states.iter_mut() {
            row.resize(s2s_sim::STATE_DIM, 0.0);
        }
        for row in episode.actions.iter_mut() {
            row.resize(ACTION_DIM, 0.0);
        }
    }
    set.features.state_names = (0..s2s_sim::STATE_DIM).map(|i| format!("s{i}")).collect();
    set.features.action_names = (0..ACTION_DIM).map(|i| format!("a{i}")).collect();
    Ok(s2s_policy::TrainingSet::from_episodes(set.features.clone(), set.episodes.iter().map(|e| (**e).clone()).collect())?)
}

/// The end of an `ops` row's name whose op runs at inference only (no forward+backward time).
const INFERENCE_ONLY: &str = " (inference kernel, burn-flex's values)";

/// One op of a trunk: its name, input shape and how to build it on a device.
type OpBuilder = Box<dyn Fn(&burn::tensor::Device) -> Box<dyn Fn(burn::tensor::Tensor<4>) -> burn::tensor::Tensor<4>>>;

/// `--norm`: `batch` or `group`.
fn parse_norm(text: &str) -> Result<s2s_policy::NormKind, String> {
    match text {
        "batch" => Ok(s2s_policy::NormKind::Batch),
        "group" => Ok(s2s_policy::NormKind::Group),
        other => Err(format!("'{other}' is not batch or group")),
    }
}

fn bench_ops(preset: &str, batch_size: usize, repeats: usize, image_size: Option<usize>, norm: Option<s2s_policy::NormKind>) -> anyhow::Result<()> {
    use burn::nn::conv::Conv2dConfig;
    use burn::nn::pool::MaxPool2dConfig;
    use burn::nn::{BatchNormConfig, GroupNormConfig, PaddingConfig2d};
    use burn::tensor::{Distribution, Tensor, activation::relu};
    let mut config = s2s_policy::SuperTinyConfig::preset(preset, 2, 8, 8).ok_or_else(|| anyhow::anyhow!("unknown preset {preset}"))?;
    if let Some(size) = image_size {
        config.image_size = size;
    }
    if let Some(norm) = norm {
        config.norm = norm;
    }
    // The trunk's norm layer (and relu) over `channels`, as its row names and builds it.
    let norm_op = move |channels: usize| -> (String, serde_json::Value, OpBuilder) {
        match config.norm {
            s2s_policy::NormKind::Batch => (
                format!("batch norm + relu ({channels})"),
                serde_json::json!({"kind": "batch_norm_relu", "channels": channels}),
                Box::new(move |device| {
                    let bn = BatchNormConfig::new(channels).init(device);
                    Box::new(move |x| relu(bn.forward(x)))
                }),
            ),
            s2s_policy::NormKind::Group => {
                let groups = s2s_policy::model::norm_groups(channels);
                (
                    format!("group norm + relu ({channels}, {groups} groups)"),
                    serde_json::json!({"kind": "group_norm_relu", "channels": channels, "groups": groups}),
                    Box::new(move |device| {
                        let gn = GroupNormConfig::new(groups, channels).init(device);
                        Box::new(move |x| relu(gn.forward(x)))
                    }),
                )
            }
        }
    };
    config.validate().map_err(|message| anyhow::anyhow!("{preset} preset: {message}"))?;
    let images = batch_size * config.cameras;
    let conv = move |cin: usize, cout: usize, k: usize, stride: usize| -> OpBuilder {
        Box::new(move |device| {
            let pad = k / 2;
            let conv = Conv2dConfig::new([cin, cout], [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(device);
            Box::new(move |x| conv.forward(x))
        })
    };
    let conv_im2col = move |cin: usize, cout: usize, k: usize, stride: usize| -> OpBuilder {
        Box::new(move |device| {
            let weight = burn::module::Param::from_tensor(Tensor::<4>::random([cout, cin, k, k], Distribution::Normal(0.0, 0.05), device));
            Box::new(move |x| s2s_policy::model::conv2d_im2col(x, weight.val(), [stride, stride], [k / 2, k / 2]))
        })
    };
    let side = config.image_size;
    let mut res = side.div_ceil(config.stem_stride);
    let (k, stride, w0) = (config.stem_kernel, config.stem_stride, config.widths[0]);
    let mut ops: Vec<(String, [usize; 4], serde_json::Value, OpBuilder)> = vec![
        (
            format!("stem conv {k}x{k}/{stride} 3->{w0}"),
            [images, 3, side, side],
            serde_json::json!({"kind": "conv", "cin": 3, "cout": w0, "kernel": k, "stride": stride}),
            conv(3, w0, k, stride),
        ),
        (
            format!("stem conv {k}x{k}/{stride} 5->{w0} (3 channels zero-padded to 5)"),
            [images, 5, side, side],
            serde_json::json!({"kind": "conv", "cin": 5, "cout": w0, "kernel": k, "stride": stride}),
            conv(5, w0, k, stride),
        ),
        (
            format!("stem conv {k}x{k}/{stride} 3->{} ({w0} + 1 output channel)", w0 + 1),
            [images, 3, side, side],
            serde_json::json!({"kind": "conv", "cin": 3, "cout": w0 + 1, "kernel": k, "stride": stride}),
            conv(3, w0 + 1, k, stride),
        ),
        (
            format!("stem conv {k}x{k}/{stride} 5->{w0} (im2col + matmul)"),
            [images, 5, side, side],
            serde_json::json!({"kind": "conv", "cin": 5, "cout": w0, "kernel": k, "stride": stride}),
            conv_im2col(5, w0, k, stride),
        ),
    ];
    let (name, spec, build) = norm_op(w0);
    ops.push((format!("stem {name}"), [images, w0, res, res], spec, build));
    if config.stem_max_pool {
        ops.push((
            "max pool 3x3/2".into(),
            [images, w0, res, res],
            serde_json::json!({"kind": "max_pool"}),
            Box::new(|_| {
                let pool = MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init();
                Box::new(move |x| pool.forward(x))
            }),
        ));
        // The model runs it on Flex only.
        if s2s_policy::train::backend_name() == "flex" {
            ops.push((
                format!("max pool 3x3/2{INFERENCE_ONLY}"),
                [images, w0, res, res],
                serde_json::json!({"kind": "max_pool"}),
                Box::new(|_| Box::new(|x| s2s_policy::flex_kernels::max_pool2d(x, [3, 3], [2, 2], [1, 1]))),
            ));
        }
        res = res.div_ceil(2);
    }
    let mut channels = w0;
    for stage in 0..config.blocks.len() {
        let out = config.widths[stage + 1];
        let stride = if stage > 0 { 2 } else { 1 };
        let spec = |cin: usize, stride: usize| serde_json::json!({"kind": "conv", "cin": cin, "cout": out, "kernel": 3, "stride": stride});
        ops.push((
            format!("stage {} conv 3x3/{stride} {channels}->{out}", stage + 1),
            [images, channels, res, res],
            spec(channels, stride),
            conv(channels, out, 3, stride),
        ));
        ops.push((
            format!("stage {} conv 3x3/{stride} {channels}->{out} (im2col + matmul)", stage + 1),
            [images, channels, res, res],
            spec(channels, stride),
            conv_im2col(channels, out, 3, stride),
        ));
        res = res.div_ceil(stride);
        ops.push((format!("stage {} conv 3x3/1 {out}->{out}", stage + 1), [images, out, res, res], spec(out, 1), conv(out, out, 3, 1)));
        ops.push((
            format!("stage {} conv 3x3/1 {out}->{out} (im2col + matmul)", stage + 1),
            [images, out, res, res],
            spec(out, 1),
            conv_im2col(out, out, 3, 1),
        ));
        let (name, spec, build) = norm_op(out);
        ops.push((format!("stage {} {name}", stage + 1), [images, out, res, res], spec, build));
        channels = out;
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for (index, (name, shape, spec, build)) in ops.into_iter().enumerate() {
        let plain = s2s_policy::train::device();
        let op = build(&plain);
        let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &plain);
        let mut forward = Vec::new();
        // The first op of the process also warms the thread pool and the allocator: timed
        // after 2 runs it read about twice its time as a later row.
        let warmup = if index == 0 { 10 } else { 2 };
        for repeat in 0..repeats + warmup {
            let start = Instant::now();
            let y = op(x.clone());
            let _ = y.sum().into_scalar::<f32>();
            if repeat >= warmup {
                forward.push(start.elapsed().as_secs_f64() * 1e3);
            }
        }
        let mut both = Vec::new();
        if !name.ends_with(INFERENCE_ONLY) {
            let autodiff = plain.clone().autodiff();
            let op = build(&autodiff);
            let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &autodiff).require_grad();
            for repeat in 0..repeats + warmup {
                let start = Instant::now();
                let grads = op(x.clone()).sum().backward();
                drop(grads);
                if repeat >= warmup {
                    both.push(start.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
        println!(
            "{}",
            serde_json::json!({
                "bench": "ops", "backend": s2s_policy::train::backend_name(), "kernel_threads": s2s_policy::train::kernel_threads(), "preset": preset, "op": name, "input": shape, "spec": spec,
                "forward_ms": median(forward), "forward_backward_ms": (!both.is_empty()).then(|| median(both)),
                "threads": std::thread::available_parallelism().map_or(1, |n| n.get()),
            })
        );
    }
    Ok(())
}

fn bench_collector(
    preset: &str,
    batch_size: usize,
    steps: u64,
    envs: usize,
    image_size: Option<usize>,
    parts: usize,
    norm: Option<s2s_policy::NormKind>,
) -> anyhow::Result<()> {
    use s2s_policy::{CollectorPolicy, SuperTinyConfig, TextEncoder, TrainConfig};
    let mut model = SuperTinyConfig::preset(preset, 2, 8, 8).ok_or_else(|| anyhow::anyhow!("unknown preset {preset}"))?;
    if let Some(size) = image_size {
        model.image_size = size;
    }
    if let Some(norm) = norm {
        model.norm = norm;
    }
    let size = model.image_size as u32;
    let set = bench_set(size)?;
    let encoder = TextEncoder::Hashed { dim: model.text_dim };
    // Warm-up steps excluded: the first steps allocate.
    let warmup = 2;
    let config = TrainConfig { steps: steps + warmup, batch_size, warmup_steps: 1, parts, ..TrainConfig::default() };
    let mut step_started = Vec::new();
    let checkpoint = s2s_policy::train(&set, &model, &encoder, &config, None, |_| step_started.push(Instant::now()))?;
    let train_secs = step_secs(&step_started, warmup as usize);
    let policy = CollectorPolicy::from_checkpoint(checkpoint);
    let (batch1_ms, batched_ms) = time_predictions(&policy, size, envs)?;
    println!(
        "{}",
        serde_json::json!({
            "bench": "collector", "backend": s2s_policy::train::backend_name(), "kernel_threads": s2s_policy::train::kernel_threads(), "preset": preset, "norm": model.norm, "image_size": size, "batch_size": batch_size, "parts": parts,
            "train_step_ms": train_secs * 1000.0, "train_samples_per_s": batch_size as f64 / train_secs,
            "inference_batch1_ms": batch1_ms, "inference_batch_envs": envs,
            "inference_batched_ms": batched_ms, "inference_per_env_ms": batched_ms / envs as f64,
            "threads": std::thread::available_parallelism().map_or(1, |n| n.get()),
        })
    );
    Ok(())
}

fn bench_target(preset: &str, batch_size: usize, steps: u64, envs: usize, parts: usize, noise_draws: usize, ema_decay: f64) -> anyhow::Result<()> {
    use s2s_policy::flow::FlowConfig;
    use s2s_policy::{TargetPolicy, TextEncoder, TrainConfig, train_target};
    let mut model = FlowConfig::preset(preset, 2, 8, 8).ok_or_else(|| anyhow::anyhow!("unknown target preset {preset}"))?;
    model.flow.noise_draws = noise_draws;
    let size = model.base.image_size as u32;
    let set = bench_set(size)?;
    let encoder = TextEncoder::Hashed { dim: model.base.text_dim };
    let warmup = 2;
    let config = TrainConfig { steps: steps + warmup, batch_size, warmup_steps: 1, parts, ema_decay, ..TrainConfig::default() };
    let mut step_started = Vec::new();
    let checkpoint = train_target(&set, &model, &encoder, &config, |_| step_started.push(Instant::now()))?;
    let train_secs = step_secs(&step_started, warmup as usize);
    let policy = TargetPolicy::from_checkpoint(checkpoint);
    let (batch1_ms, batched_ms) = time_predictions(&policy, size, envs)?;
    println!(
        "{}",
        serde_json::json!({
            "bench": "target", "backend": s2s_policy::train::backend_name(), "kernel_threads": s2s_policy::train::kernel_threads(), "preset": preset, "parts": parts, "image_size": size, "batch_size": batch_size,
            "noise_draws": noise_draws, "ema_decay": ema_decay, "euler_steps": model.flow.euler_steps, "horizon": model.base.chunk_len,
            "train_step_ms": train_secs * 1000.0, "train_samples_per_s": batch_size as f64 / train_secs,
            "chunk_batch1_ms": batch1_ms, "chunk_batch_envs": envs,
            "chunk_batched_ms": batched_ms, "chunk_per_env_ms": batched_ms / envs as f64,
            "threads": std::thread::available_parallelism().map_or(1, |n| n.get()),
        })
    );
    Ok(())
}

fn bench_verifier(delay_ms: u64, rollouts: usize, levels: &[usize], frames: u32, image_size: u32) -> anyhow::Result<()> {
    use s2s_verify::local_server::{LocalServer, Reply};
    use s2s_verify::{Verifier, VlmConfig, VlmVerifier};
    let delay = std::time::Duration::from_millis(delay_ms);
    let server = LocalServer::start(move |_| Reply::chat(r#"{"score": 8, "success": true, "reason": "ok"}"#).after(delay))?;
    // Rollouts as the engine holds them: 180 frames of two 96x96 cameras.
    let reference = synthetic_episode(0, 180, 96);
    let episodes: Vec<Episode> = (0..rollouts).map(|i| synthetic_episode(i + 1, 180, 96)).collect();
    let config = VlmConfig { endpoint: server.url(), model: "bench".into(), frames, image_size, cache: false, ..VlmConfig::default() };
    // Client-side cost: building one request (sampling, resizing, JPEG, base64, JSON), the
    // reference's parts already built.
    let verifier = VlmVerifier::new(config.clone(), None).map_err(anyhow::Error::msg)?;
    verifier.request_body(&episodes[0], &reference).map_err(anyhow::Error::msg)?;
    let started = Instant::now();
    let mut bytes = 0;
    for episode in &episodes {
        bytes += serde_json::to_vec(&verifier.request_body(episode, &reference).map_err(anyhow::Error::msg)?)?.len();
    }
    let per_rollout = started.elapsed().as_secs_f64() / episodes.len() as f64;
    println!(
        "{}",
        serde_json::json!({"bench": "verifier-client", "frames": frames, "image_size": image_size,
            "ms_per_rollout": per_rollout * 1e3, "request_kib": bytes as f64 / episodes.len() as f64 / 1024.0})
    );
    for &concurrency in levels {
        let verifier = VlmVerifier::new(VlmConfig { concurrency, ..config.clone() }, None).map_err(anyhow::Error::msg)?;
        let items: Vec<(&Episode, &Episode)> = episodes.iter().map(|e| (e, &reference)).collect();
        let started = Instant::now();
        let judgements = verifier.verify_batch(&items);
        let secs = started.elapsed().as_secs_f64();
        let scored = judgements.iter().filter(|j| j.score().is_some()).count();
        println!(
            "{}",
            serde_json::json!({"bench": "verifier-throughput", "server_delay_ms": delay_ms, "concurrency": concurrency,
                "rollouts": rollouts, "scored": scored, "secs": secs, "verdicts_per_sec": rollouts as f64 / secs,
                "max_in_flight": server.max_in_flight()})
        );
    }
    Ok(())
}
