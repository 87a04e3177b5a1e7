use std::path::PathBuf;

use anyhow::Context;
use s2s_data::{LeRobotDataset, Origin, Provenance};
use s2s_sim::{EnvPool, EpisodeRequest, ExpertController, PoolConfig, Rng, SimModel, Task, run_episodes};

#[derive(clap::Args)]
pub struct Args {
    /// A built-in task name or a path to a task.toml.
    #[arg(long)]
    task: String,
    /// Output dataset directory (created; must not hold a dataset already).
    #[arg(long)]
    out: PathBuf,
    /// Camera image size in pixels (square).
    #[arg(long, default_value_t = 96)]
    image_size: u32,
    /// Seed of the expert's tremor and timing.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Add the seeds to an existing dataset at --out (e.g. to build a multi-task seed set).
    #[arg(long, conflicts_with = "force")]
    append: bool,
    /// Replace a dataset already at --out (it is deleted first).
    #[arg(long)]
    force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let task = Task::load(&args.task)?;
    let sim = SimModel::load(task)?;
    let episodes = record_seeds(&sim, args.image_size, args.seed)?;
    let failed = episodes.iter().filter(|e| e.success() != Some(true)).count();
    if args.force && args.out.join("meta/info.json").is_file() {
        // Only ever delete something that is a dataset.
        LeRobotDataset::open(&args.out).with_context(|| format!("--force: {} is not a dataset I can replace", args.out.display()))?;
        std::fs::remove_dir_all(&args.out).with_context(|| format!("cannot remove {}", args.out.display()))?;
    }
    let features = sim.dataset_features(args.image_size, args.image_size);
    let mut dataset = if args.append {
        LeRobotDataset::open_or_create(&args.out, features)
    } else {
        LeRobotDataset::create(&args.out, features)
    }
    .with_context(|| format!("cannot write the seed dataset at {}", args.out.display()))?;
    dataset.append_with_hook(&episodes, &mut super::debug_append_hook())?;
    println!(
        "{}: wrote {} seed episodes ({} frames, {} successful) to {}",
        sim.task.name(),
        episodes.len(),
        dataset.total_frames(),
        episodes.len() - failed,
        args.out.display()
    );
    Ok(())
}

/// The 4 corner seed demonstrations of a task, by the scripted expert, with both cameras.
pub fn record_seeds(sim: &std::sync::Arc<SimModel>, image_size: u32, seed: u64) -> anyhow::Result<Vec<s2s_data::Episode>> {
    let corners = sim.task.spec.start_area.corners();
    let requests = corners
        .iter()
        .enumerate()
        .map(|(index, start)| EpisodeRequest {
            start_xy_m: *start,
            seed: Rng::derive(&[seed, 0x5EED, index as u64]),
            provenance: Provenance {
                origin: Origin::Seed,
                iteration: None,
                rollout_seed: index as u64,
                start_xy_m: *start,
                verdict_score: None,
                verdict_admitted: None,
            },
        })
        .collect();
    let threads = super::default_threads();
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: threads, threads, image_size: Some((image_size, image_size)) })?;
    let mut controller = ExpertController::new(sim.clone());
    Ok(run_episodes(&mut pool, &mut controller, requests, u32::MAX, |_| {})?)
}
