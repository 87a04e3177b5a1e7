use anyhow::Context;
use s2s_data::{Origin, Provenance};
use s2s_sim::{EnvPool, EpisodeRequest, ExpertController, GraspOffset, PoolConfig, Rng, SimModel, Task, run_episodes};

#[derive(clap::Args)]
pub struct Args {
    /// A built-in task name or a path to a task.toml.
    #[arg(long)]
    task: String,
    /// Print one JSON object (task, episodes, successes, success_rate, per_episode).
    #[arg(long)]
    json: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Environments run at once (default: one per thread).
    #[arg(long)]
    envs: Option<usize>,
    /// Seed of the expert's tremor and timing.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
    /// Instead of the grid, record `--episodes` expert demonstrations from random start
    /// positions (uniform in the start area), or one from each start of `--starts-of`, into a
    /// new dataset here.
    #[arg(long)]
    record: Option<std::path::PathBuf>,
    /// Episodes to record with --record.
    #[arg(long, default_value_t = 100, requires = "record")]
    episodes: usize,
    /// Camera image size for --record.
    #[arg(long, default_value_t = 96, requires = "record")]
    image_size: u32,
    /// With --record, one demonstration from the start of each episode of this dataset (the
    /// task's own episodes, by instruction; read only) instead of random starts, in its order:
    /// the expert's data at exactly the starts a run's data covers.
    #[arg(long, requires = "record", conflicts_with = "episodes")]
    starts_of: Option<std::path::PathBuf>,
    /// With --starts-of, only the episodes of this origin (seed, expert, collector, baseline).
    #[arg(long, requires = "starts_of")]
    origin: Option<String>,
    /// Grasp this many mm beside the object's axis, in a seeded random direction: an imprecise
    /// expert, for measuring what off-centre grasps teach a policy (0: on the axis).
    #[arg(long, default_value_t = 0.0, conflicts_with = "grasp_as_recorded")]
    grasp_offset_mm: f64,
    /// With --starts-of, each demonstration closes the gripper where that episode's did,
    /// relative to the object (read from its `s2s.environment_state`), with the expert's
    /// own motion: a collector's grasp points without the rest of its trajectory.
    #[arg(long, requires = "starts_of")]
    grasp_as_recorded: bool,
    /// With --record, keep only the successful episodes (as a verifier that admits successes).
    #[arg(long, requires = "record")]
    successes_only: bool,
}

/// The recorded starts of `dir`'s episodes of the task `sim` (and of `origin`, if given), each
/// checked to lie in the task's start area, with the episodes' indices.
fn starts_of(dir: &std::path::Path, sim: &SimModel, origin: Option<&str>) -> anyhow::Result<Vec<(u64, [f64; 2])>> {
    let origin = match origin {
        Some(name) => {
            Some(Origin::parse(name).ok_or_else(|| super::bad_input(format!("--origin '{name}' is not one of seed, expert, collector, baseline")))?)
        }
        None => None,
    };
    let dataset = s2s_data::LeRobotDataset::open(dir)?;
    let area = &sim.task.spec.start_area;
    let mut starts = Vec::new();
    for meta in dataset.episodes() {
        if meta.tasks.first() != Some(&sim.task.spec.instruction) {
            continue;
        }
        let Some(provenance) = &meta.provenance else {
            return Err(super::bad_input(format!("{}: episode {} records no start (no provenance)", dir.display(), meta.episode_index)));
        };
        if origin.is_some_and(|o| o != provenance.origin) {
            continue;
        }
        let [x, y] = provenance.start_xy_m;
        if !(x.is_finite() && y.is_finite() && (area.x_min_m..=area.x_max_m).contains(&x) && (area.y_min_m..=area.y_max_m).contains(&y)) {
            return Err(super::bad_input(format!(
                "{}: episode {} starts at ({x}, {y}) m, outside {}'s start area",
                dir.display(),
                meta.episode_index,
                sim.task.name()
            )));
        }
        starts.push((meta.episode_index, provenance.start_xy_m));
    }
    if starts.is_empty() {
        return Err(super::bad_input(format!("{} holds no episode of {} to take starts from", dir.display(), sim.task.name())));
    }
    if starts.len() > 100_000 {
        return Err(super::bad_input(format!(
            "{} holds {} episodes of {}; --starts-of takes at most 100000",
            dir.display(),
            starts.len(),
            sim.task.name()
        )));
    }
    Ok(starts)
}

/// Where each of `dir`'s episodes (by index) closed its gripper relative to the object; `None`
/// for one that never closed it (its demonstration then grasps on the axis). Bounded: an offset
/// of more than 10 cm is no grasp of the object and is refused.
fn recorded_grasp_offsets(dir: &std::path::Path, starts: &[(u64, [f64; 2])]) -> anyhow::Result<Vec<Option<[f64; 2]>>> {
    let dataset = s2s_data::LeRobotDataset::open(dir)?;
    let mut offsets = Vec::with_capacity(starts.len());
    for &(index, _) in starts {
        let episode = dataset.read_episode(index, false)?;
        let offset = episode.grasp_offset_xy_m();
        if let Some([x, y]) = offset
            && x.hypot(y) > 0.1
        {
            return Err(super::bad_input(format!(
                "{}: episode {index} closes its gripper {:.0} mm from the object; --grasp-as-recorded takes grasps within 100 mm",
                dir.display(),
                x.hypot(y) * 1000.0
            )));
        }
        offsets.push(offset);
    }
    Ok(offsets)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.threads == Some(0) || args.envs == Some(0) {
        return Err(super::bad_input("--threads and --envs must be at least 1"));
    }
    if args.record.is_some() && !(1..=100_000).contains(&args.episodes) {
        return Err(super::bad_input(format!("--episodes must be 1-100000, got {}", args.episodes)));
    }
    if !(0.0..=100.0).contains(&args.grasp_offset_mm) {
        return Err(super::bad_input(format!("--grasp-offset-mm must be 0-100, got {:?}", args.grasp_offset_mm)));
    }
    let task = Task::load(&args.task)?;
    let sim = SimModel::load(task)?;
    let mut recorded_grasps = Vec::new();
    let starts: Vec<[f64; 2]> = match (&args.record, &args.starts_of) {
        (None, _) => sim.task.evaluation_grid(),
        (Some(_), Some(dir)) => {
            let starts = starts_of(dir, &sim, args.origin.as_deref())?;
            if args.grasp_as_recorded {
                recorded_grasps = recorded_grasp_offsets(dir, &starts)?;
            }
            starts.into_iter().map(|(_, start)| start).collect()
        }
        (Some(_), None) => {
            let mut rng = Rng::new(Rng::derive(&[args.seed, 0x57A27]));
            let area = &sim.task.spec.start_area;
            (0..args.episodes).map(|_| area.lerp(rng.uniform(), rng.uniform())).collect()
        }
    };
    if let Some(dir) = &args.record {
        sim.check_image_size(args.image_size, args.image_size)?;
        super::guard_output(dir, &[], false, |_| false)?;
    }
    let threads = args.threads.unwrap_or_else(super::default_threads);
    let image_size = args.record.as_ref().map(|_| (args.image_size, args.image_size));
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: args.envs.unwrap_or(threads), threads, image_size })?;
    let requests: Vec<EpisodeRequest> = starts
        .iter()
        .enumerate()
        .map(|(index, start)| EpisodeRequest {
            start_xy_m: *start,
            seed: Rng::derive(&[args.seed, index as u64]),
            provenance: Provenance::unverified(Origin::Expert, None, index as u64, *start),
        })
        .collect();
    let seeds: Vec<u64> = requests.iter().map(|request| request.seed).collect();
    let bar = super::progress_bar(requests.len() as u64, "expert", args.quiet || args.json);
    let grasp_offset = if args.grasp_as_recorded {
        GraspOffset::PerSeed(seeds.iter().zip(&recorded_grasps).filter_map(|(&seed, offset)| offset.map(|o| (seed, o))).collect())
    } else if args.grasp_offset_mm > 0.0 {
        GraspOffset::Random(args.grasp_offset_mm / 1000.0)
    } else {
        GraspOffset::Centred
    };
    let mut controller = ExpertController::with_grasp_offset(sim.clone(), grasp_offset);
    let episodes = run_episodes(&mut pool, &mut controller, requests, u32::MAX, |_| bar.inc(1)).context("running the expert")?;
    bar.finish_and_clear();
    let successes = episodes.iter().filter(|episode| episode.success() == Some(true)).count();
    let rate = successes as f64 / episodes.len() as f64;
    if let Some(dir) = &args.record {
        let kept: Vec<_> = episodes.iter().filter(|episode| !args.successes_only || episode.success() == Some(true)).cloned().collect();
        if kept.is_empty() {
            return Err(super::bad_input(format!("no episode succeeded, so --successes-only has nothing to record in {}", dir.display())));
        }
        let mut dataset = s2s_data::LeRobotDataset::create(dir, sim.dataset_features(args.image_size, args.image_size))?;
        dataset.append(&kept)?;
        if !args.json {
            println!("{}: recorded {} expert episodes ({} frames) to {}", sim.task.name(), kept.len(), dataset.total_frames(), dir.display());
        }
    }
    if args.json {
        let per_episode: Vec<_> = episodes
            .iter()
            .zip(&seeds)
            .map(|(episode, seed)| {
                let outcome = episode.outcome.as_ref().expect("simulated episodes have outcomes");
                serde_json::json!({
                    "start_xy_m": episode.provenance.start_xy_m,
                    "seed": seed,
                    "success": outcome.success,
                    "steps": episode.len(),
                    "final_object_pos_m": outcome.final_object_pos_m,
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "task": sim.task.name(),
                "episodes": episodes.len(),
                "successes": successes,
                "success_rate": rate,
                "per_episode": per_episode,
            })
        );
    } else {
        let what = if args.record.is_some() { "episodes" } else { "grid points" };
        println!("{}: expert succeeded on {successes}/{} {what} ({:.1}%)", sim.task.name(), episodes.len(), rate * 100.0);
    }
    Ok(())
}
