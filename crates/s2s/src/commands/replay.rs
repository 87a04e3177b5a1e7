use std::path::PathBuf;

use s2s_data::{Episode, LeRobotDataset};
use s2s_engine::EngineError;
use s2s_engine::replay::{ReplaySettings, replay};
use s2s_sim::{SimModel, Task};

#[derive(clap::Args)]
pub struct Args {
    /// The dataset whose episodes are replayed (read only).
    #[arg(long)]
    data: PathBuf,
    /// Shift each object's start by this many millimetres, in a seeded random direction.
    #[arg(long, default_value_t = 0.0)]
    perturb_mm: f64,
    /// Seed of the perturbation directions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The task (a built-in name or a task.toml) to replay in; default: the task each episode
    /// names (`s2s/task`), which must be built in.
    #[arg(long)]
    task: Option<String>,
    /// Environments stepped at once.
    #[arg(long, default_value_t = 8)]
    envs: usize,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !(1..=256).contains(&args.envs) {
        return Err(super::bad_input(format!("--envs must be 1-256, got {}", args.envs)));
    }
    if !(args.perturb_mm.is_finite() && (0.0..=100.0).contains(&args.perturb_mm)) {
        return Err(super::bad_input(format!("--perturb-mm must be within 0-100, got {:e}", args.perturb_mm)));
    }
    let dataset = LeRobotDataset::open(&args.data)?;
    let fixed = args.task.as_deref().map(|t| Task::load(t).and_then(SimModel::load)).transpose()?;
    let loaded: std::cell::RefCell<std::collections::BTreeMap<String, std::sync::Arc<SimModel>>> = Default::default();
    let sim_for = |episode: &Episode| -> Result<std::sync::Arc<SimModel>, EngineError> {
        if let Some(sim) = &fixed {
            return Ok(sim.clone());
        }
        if let Some(sim) = loaded.borrow().get(&episode.task) {
            return Ok(sim.clone());
        }
        // The dataset names its task; only a built-in name is taken from it (a path in a file
        // someone else made must not pick a scene on this machine).
        let sim = Task::builtin(&episode.task).and_then(SimModel::load).map_err(|error| {
            EngineError::BadInput(format!(
                "{}: an episode of task '{}': {error}; name the task (or a task.toml) with --task",
                args.data.display(),
                episode.task
            ))
        })?;
        loaded.borrow_mut().insert(episode.task.clone(), sim.clone());
        Ok(sim)
    };
    let bar = super::progress_bar(dataset.episodes().len() as u64, "replay", args.quiet || args.json);
    let report = replay(
        &dataset,
        &|_| true,
        &sim_for,
        ReplaySettings { perturb_mm: args.perturb_mm, seed: args.seed, envs: args.envs, threads: super::default_threads() },
        || bar.inc(1),
    )?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{}: {}/{} replayed episodes succeed ({:.1}%) with the start shifted {} mm; {} recorded successes, {} lost; {} not replayable (no recorded start)",
            args.data.display(),
            report.successes,
            report.replayable,
            report.success_rate * 100.0,
            report.perturb_mm,
            report.recorded_successes,
            report.lost_successes,
            report.not_replayable
        );
    }
    Ok(())
}
