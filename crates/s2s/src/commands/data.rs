use std::path::PathBuf;

use s2s_data::journal::Recovery;
use s2s_data::{LeRobotDataset, WorldStateKey, check::check, merge::merge};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Validate a dataset end to end (row counts, indices, timestamps, video frames, stats).
    Check(CheckArgs),
    /// Summarise a dataset.
    Info(InfoArgs),
    /// Write the union of datasets A and B (same features) to a new dataset.
    Merge(MergeArgs),
    /// Put every video frame back at its timestamp (index / fps) by stream copy, for a dataset
    /// written by an older build whose packing moved frames off them (`data check`
    /// names such files; lerobot refuses to read them). The pictures are not touched.
    Retime(RetimeArgs),
    /// Finish or roll back an append that was interrupted (a crash, a kill), after checking
    /// that its journal names only files the append itself created.
    Recover(RecoverArgs),
    /// Write a copy of a dataset with its world state under the other name: `hidden`
    /// (s2s.environment_state, which lerobot does not hand its policies; what this build writes,
    /// and the way to bring a dataset an older build wrote up to date) or `observation`
    /// (observation.environment_state, which every policy lerobot trains takes as an input: a
    /// privileged dataset). The pictures are copied, not encoded again; DIR is only read.
    WorldState(WorldStateArgs),
}

#[derive(clap::Args)]
pub struct WorldStateArgs {
    dir: PathBuf,
    /// The new dataset's directory (must not exist).
    #[arg(long)]
    out: PathBuf,
    /// Where the copy keeps the world state: `hidden` or `observation`.
    #[arg(long = "as", value_enum, default_value = "hidden")]
    key: WorldStateName,
}

/// `--as` of `s2s data world-state`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum WorldStateName {
    /// s2s.environment_state: not an input of the policies lerobot trains.
    Hidden,
    /// observation.environment_state: an input of the policies lerobot trains (privileged).
    Observation,
}

#[derive(clap::Args)]
pub struct RecoverArgs {
    dir: PathBuf,
    /// Print what was done as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct RetimeArgs {
    dir: PathBuf,
    /// Print the files rewritten as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct CheckArgs {
    dir: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct InfoArgs {
    dir: PathBuf,
    /// Print one JSON object (codebase_version, episodes, frames, fps, cameras, tasks, ...).
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct MergeArgs {
    a: PathBuf,
    b: PathBuf,
    /// The merged dataset's directory (must not exist).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::WorldState(args) => {
            super::guard_output(&args.out, &[&args.dir], false, |_| false)?;
            let source = LeRobotDataset::open(&args.dir)?;
            if source.features().environment_state_names.is_empty() {
                return Err(super::bad_input(format!("{} holds no world state to put under another name", args.dir.display())));
            }
            let mut features = source.features().clone();
            features.world_state = match args.key {
                WorldStateName::Hidden => WorldStateKey::Hidden,
                WorldStateName::Observation => WorldStateKey::Observation,
            };
            let key = features.world_state.key();
            let (episodes, frames) = super::write_new_dataset(&args.out, false, |staging| {
                let mut copy = LeRobotDataset::create(staging, features)?;
                let indices: Vec<u64> = source.episodes().iter().map(|m| m.episode_index).collect();
                for batch in indices.chunks(16) {
                    let rows = batch.iter().map(|&i| Ok((i, source.read_episode(i, false)?))).collect::<anyhow::Result<Vec<_>>>()?;
                    if copy.try_append_copied(&source, &rows)?.is_none() {
                        // Videos an older build wrote may not start each episode at a keyframe:
                        // those pictures are decoded and encoded again.
                        let whole = batch.iter().map(|&i| source.read_episode(i, true)).collect::<Result<Vec<_>, _>>()?;
                        copy.append(&whole)?;
                    }
                }
                Ok((copy.episodes().len(), copy.total_frames()))
            })?;
            println!("{}: {episodes} episodes, {frames} frames, the world state as {key}", args.out.display());
            Ok(())
        }
        Command::Retime(args) => {
            let dataset = LeRobotDataset::open(&args.dir)?;
            let retimed = dataset.retime_videos()?;
            if args.json {
                println!("{}", serde_json::json!({"retimed": retimed}));
            } else if retimed.is_empty() {
                println!("{}: every video frame is at its timestamp; nothing to do", args.dir.display());
            } else {
                for path in &retimed {
                    println!("retimed {}", path.display());
                }
                println!("{}: {} video files retimed", args.dir.display(), retimed.len());
            }
            Ok(())
        }
        Command::Recover(args) => {
            let recovery = LeRobotDataset::recover(&args.dir)?;
            // Opening it afterwards checks that what is left is a sound dataset.
            let dataset = LeRobotDataset::open(&args.dir)?;
            if args.json {
                println!("{}", serde_json::json!({"recovery": recovery, "episodes": dataset.episodes().len()}));
            } else {
                let what = match recovery {
                    Recovery::Clean => "nothing to recover".to_string(),
                    Recovery::Discarded => "removed an empty journal".to_string(),
                    Recovery::Finished { .. } => "the interrupted append had committed; removed its journal".to_string(),
                    Recovery::RolledBack { removed_files, .. } => format!("rolled back an interrupted append ({removed_files} files removed)"),
                };
                println!("{}: {what}; {} episodes", args.dir.display(), dataset.episodes().len());
            }
            Ok(())
        }
        Command::Check(args) => {
            let report = check(&args.dir)?;
            if args.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                for problem in &report.problems {
                    println!("problem: {problem}");
                }
                println!(
                    "{}: {} episodes, {} frames, {} data files, {} video files: {}",
                    args.dir.display(),
                    report.episodes,
                    report.frames,
                    report.data_files,
                    report.video_files,
                    if report.ok() { "ok".to_string() } else { format!("{} problems", report.problems.len()) }
                );
            }
            if !report.ok() {
                return Err(super::bad_input(format!("{} failed the check with {} problems", args.dir.display(), report.problems.len())));
            }
            Ok(())
        }
        Command::Info(args) => {
            let dataset = LeRobotDataset::open(&args.dir)?;
            let features = dataset.features();
            let successes = dataset.episodes().iter().filter(|e| e.outcome.as_ref().is_some_and(|o| o.success)).count();
            let mut origins = std::collections::BTreeMap::<String, usize>::new();
            for episode in dataset.episodes() {
                let origin = episode.provenance.as_ref().map_or("unknown", |p| p.origin.as_str());
                *origins.entry(origin.to_string()).or_default() += 1;
            }
            if args.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "codebase_version": s2s_data::lerobot::CODEBASE_VERSION,
                        "episodes": dataset.episodes().len(),
                        "frames": dataset.total_frames(),
                        "fps": dataset.fps(),
                        "cameras": features.cameras,
                        "image_size": [features.image_width, features.image_height],
                        "state_dim": features.state_names.len(),
                        "action_dim": features.action_names.len(),
                        "robot_type": features.robot_type,
                        "features": dataset.feature_list(),
                        "tasks": dataset.tasks(),
                        "origins": origins,
                        "successes": successes,
                    })
                );
            } else {
                println!("dataset     {}", args.dir.display());
                println!("version     {}", s2s_data::lerobot::CODEBASE_VERSION);
                println!("episodes    {} ({} successful; {:?})", dataset.episodes().len(), successes, origins);
                println!("frames      {} at {} fps", dataset.total_frames(), dataset.fps());
                println!("cameras     {} at {}x{}", features.cameras.join(", "), features.image_width, features.image_height);
                println!("state/action {}/{} ({})", features.state_names.len(), features.action_names.len(), features.robot_type);
                for (index, task) in dataset.tasks().iter().enumerate() {
                    println!("task {index}      {task}");
                }
            }
            Ok(())
        }
        Command::Merge(args) => {
            super::guard_output(&args.out, &[&args.a, &args.b], false, |_| false)?;
            let merged = merge(&[&args.a, &args.b], &args.out)?;
            println!(
                "{}: {} episodes, {} frames, {} tasks",
                args.out.display(),
                merged.episodes().len(),
                merged.total_frames(),
                merged.tasks().len()
            );
            Ok(())
        }
    }
}
