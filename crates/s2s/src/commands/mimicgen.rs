use std::path::PathBuf;

use anyhow::Context;
use s2s_data::LeRobotDataset;
use s2s_engine::mimicgen::{MimicGenSettings, generate, prepare_sources};
use s2s_sim::{SimModel, Task};

#[derive(clap::Args)]
pub struct Args {
    /// The seed dataset (read only): its successful episodes of --task are the sources.
    #[arg(long)]
    seeds: PathBuf,
    /// A built-in task name or a path to a task.toml.
    #[arg(long)]
    task: String,
    /// Successful trials to generate.
    #[arg(long)]
    episodes: usize,
    /// Output dataset directory (created; must not hold a dataset already, unless --force).
    #[arg(long)]
    out: PathBuf,
    /// Trials at most (default: 20 per episode asked for).
    #[arg(long)]
    max_attempts: Option<usize>,
    /// Seed of the starts, the source draws and the action noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Steps of each interpolation segment (MimicGen's default, 5).
    #[arg(long, default_value_t = 5)]
    interpolation_steps: usize,
    /// Standard deviation of the noise on every commanded position, metres (MimicGen's 0.05 in
    /// robosuite's delta-action units).
    #[arg(long, default_value_t = 0.0025)]
    action_noise_m: f64,
    /// Environments stepped at once.
    #[arg(long, default_value_t = 8)]
    envs: usize,
    /// Replace a dataset already at --out (it is deleted first).
    #[arg(long)]
    force: bool,
    /// Print one JSON object: attempts, generated, generation_rate, per_source.
    #[arg(long)]
    json: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let sim = SimModel::load(Task::load(&args.task)?)?;
    let settings = MimicGenSettings {
        episodes: args.episodes,
        max_attempts: args.max_attempts.unwrap_or(args.episodes.saturating_mul(20)),
        seed: args.seed,
        interpolation_steps: args.interpolation_steps,
        action_noise_m: args.action_noise_m,
        envs: args.envs,
        threads: super::default_threads(),
        image_size: 0,
    };
    let seeds = LeRobotDataset::open(&args.seeds)?;
    let features = seeds.features().clone();
    if features.image_width != features.image_height {
        return Err(super::bad_input(format!(
            "{}: images are {}x{}; MimicGen records square ones",
            args.seeds.display(),
            features.image_width,
            features.image_height
        )));
    }
    let settings = MimicGenSettings { image_size: features.image_width, ..settings };
    settings.validate()?;
    sim.check_image_size(settings.image_size, settings.image_size)?;
    let expected = sim.dataset_features(settings.image_size, settings.image_size);
    if features.cameras != expected.cameras
        || features.state_names.len() != expected.state_names.len()
        || features.action_names.len() != expected.action_names.len()
    {
        return Err(super::bad_input(format!(
            "{} ({}) was not recorded in this engine's arm and cameras ({}); MimicGen replays its joint targets through our IK",
            args.seeds.display(),
            features.describe(),
            expected.describe()
        )));
    }
    super::guard_output(&args.out, &[&args.seeds], args.force, |out| LeRobotDataset::open(out).is_ok())?;
    // The sources: successful episodes of the task (a multi-task seed set holds others).
    let mut sources = Vec::new();
    for meta in seeds.episodes() {
        let episode = seeds.read_episode(meta.episode_index, false)?;
        if episode.task == sim.task.name() && episode.success() != Some(false) {
            sources.push((meta.episode_index, episode));
        }
    }
    if sources.is_empty() {
        return Err(super::bad_input(format!("{} holds no successful episode of task '{}' to generate from", args.seeds.display(), sim.task.name())));
    }
    // Every source is checked (world state, segments) before anything is written.
    let sources = prepare_sources(&sim, &sources)?;
    let bar = super::progress_bar(settings.episodes as u64, "mimicgen", args.quiet || args.json);
    let report = super::write_new_dataset(&args.out, args.force, |staging| {
        let mut dataset = LeRobotDataset::create(staging, expected).with_context(|| format!("cannot write the dataset at {}", args.out.display()))?;
        let (mut trials, mut generated) = (0u64, 0u64);
        let report = generate(
            &sim,
            sources,
            &settings,
            |kept| {
                dataset.append(kept)?;
                Ok(())
            },
            |success| {
                trials += 1;
                generated += u64::from(success);
                bar.set_position(generated.min(settings.episodes as u64));
                bar.set_message(format!("{trials} trials"));
            },
        )?;
        Ok(report)
    })?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "{}: {} of {} trials succeeded (generation rate {:.1}%), written to {}",
            sim.task.name(),
            report.generated,
            report.attempts,
            report.generation_rate * 100.0,
            args.out.display()
        );
        for source in &report.per_source {
            println!("  source episode {}: {} of {} trials", source.episode_index, source.generated, source.attempts);
        }
    }
    if (report.generated as usize) < settings.episodes {
        eprintln!(
            "warning: only {} of the {} episodes asked for within {} trials (--max-attempts)",
            report.generated, settings.episodes, settings.max_attempts
        );
    }
    Ok(())
}
