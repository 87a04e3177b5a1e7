use std::path::PathBuf;

use anyhow::Context;
use s2s_data::video::VideoEncoder;
use s2s_data::{Image, Origin, Provenance};
use s2s_sim::{EnvPool, EpisodeRequest, ExpertController, PoolConfig, Rng, SimModel, Task, run_episodes};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Write an MP4 of one expert episode, front and wrist views side by side.
    Record(RecordArgs),
}

#[derive(clap::Args)]
pub struct RecordArgs {
    /// A built-in task name or a path to a task.toml.
    #[arg(long)]
    task: String,
    /// Seed of the start position (uniform in the start area) and of the expert's tremor.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Start the object here ("X,Y" in metres) instead of a random point of the start area.
    #[arg(long, value_parser = parse_xy)]
    start: Option<[f64; 2]>,
    /// Output MP4 file (must not exist unless --force).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing --out file.
    #[arg(long)]
    force: bool,
    /// Size of each view in pixels (square).
    #[arg(long, default_value_t = 256)]
    size: u32,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Record(args) => record(args),
    }
}

fn record(args: RecordArgs) -> anyhow::Result<()> {
    let task = Task::load(&args.task)?;
    let sim = SimModel::load(task)?;
    sim.check_image_size(args.size, args.size)?;
    super::guard_output(&args.out, &[], args.force, |path| path.is_file())?;
    if let Some(start) = args.start
        && !start.iter().all(|v| v.is_finite() && v.abs() < 2.0)
    {
        return Err(super::bad_input(format!("--start {start:?} is not a point on the table (metres, |x|, |y| < 2)")));
    }
    let mut rng = Rng::new(args.seed);
    let random_start = sim.task.spec.start_area.lerp(rng.uniform(), rng.uniform());
    let start = args.start.unwrap_or(random_start);
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: 1, threads: 1, image_size: Some((args.size, args.size)) })?;
    let request = EpisodeRequest { start_xy_m: start, seed: args.seed, provenance: Provenance::unverified(Origin::Expert, None, args.seed, start) };
    let mut controller = ExpertController::new(sim.clone());
    let episode = run_episodes(&mut pool, &mut controller, vec![request], u32::MAX, |_| {})?.remove(0);
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let mut encoder = VideoEncoder::create(&args.out, args.size * 2, args.size, episode.fps)?;
    for frame in &episode.frames {
        let views: Vec<&Image> = frame.images.iter().collect();
        encoder.push(&Image::side_by_side(&views))?;
    }
    let frames = encoder.finish()?;
    let success = episode.success().unwrap_or(false);
    println!("{}: wrote {} ({frames} frames, start ({:.3}, {:.3}) m, success: {success})", sim.task.name(), args.out.display(), start[0], start[1]);
    Ok(())
}

fn parse_xy(text: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = text.split(',').collect();
    match parts.as_slice() {
        [x, y] => {
            Ok([x.trim().parse().map_err(|_| format!("'{x}' is not a number"))?, y.trim().parse().map_err(|_| format!("'{y}' is not a number"))?])
        }
        _ => Err(format!("expected X,Y in metres, got '{text}'")),
    }
}
