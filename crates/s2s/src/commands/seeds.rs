use std::path::PathBuf;

use anyhow::Context;
use s2s_data::LeRobotDataset;
use s2s_sim::{SimModel, Task};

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
    /// Where the 4 seeds start: `corners` of the start area or `centres` of its quadrants
    /// (default: the run's default, `seed-starts` in examples/run.toml).
    #[arg(long)]
    at: Option<s2s_engine::seeds::SeedPlacement>,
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
    // Checked before anything is recorded or created, so a bad flag leaves nothing behind.
    sim.check_image_size(args.image_size, args.image_size)?;
    if !args.append && !args.force {
        super::guard_output(&args.out, &[], false, |_| false)?;
    }
    let episodes = s2s_engine::seeds::record_seeds(&sim, args.at.unwrap_or_default(), args.image_size, args.seed, super::default_threads())?;
    let failed = episodes.iter().filter(|e| e.success() != Some(true)).count();
    let features = sim.dataset_features(args.image_size, args.image_size);
    let write = |root: &std::path::Path, features: s2s_data::DatasetFeatures, create: bool| -> anyhow::Result<u64> {
        let mut dataset = if create { LeRobotDataset::create(root, features) } else { LeRobotDataset::open_or_create(root, features) }
            .with_context(|| format!("cannot write the seed dataset at {}", args.out.display()))?;
        dataset.append_with_hook(&episodes, &mut super::debug_append_hook())?;
        Ok(dataset.total_frames())
    };
    // A new dataset appears whole or not at all; an append goes through the dataset's journal.
    let total_frames = if args.append && args.out.join("meta/info.json").is_file() {
        write(&args.out, features, false)?
    } else {
        super::write_new_dataset(&args.out, args.force, |staging| write(staging, features, true))?
    };
    println!(
        "{}: wrote {} seed episodes ({} frames, {} successful) to {}",
        sim.task.name(),
        episodes.len(),
        total_frames,
        episodes.len() - failed,
        args.out.display()
    );
    Ok(())
}
