use std::path::PathBuf;

use anyhow::Context;
use s2s_data::Image;
use s2s_data::video::VideoEncoder;
use s2s_policy::{Policy, PolicyFamily, TargetPolicy, load_policy};
use s2s_sim::{SimModel, Task};

use s2s_engine::collector::EnsembleSettings;
use s2s_engine::evaluation::{EvalSet, evaluate_on, wilson_95};
use s2s_engine::policy_ensemble::{MAX_MEMBERS, PolicyEnsemble};

#[derive(clap::Args)]
pub struct Args {
    /// A checkpoint directory of either family (collector or target model). Given more than
    /// once, the checkpoints act as one ensemble: each predicts a chunk and the mean is
    /// executed (all must be of one family and shape, e.g. collectors trained under different
    /// seeds).
    #[arg(long, required = true)]
    policy: Vec<PathBuf>,
    /// A built-in task name or a path to a task.toml.
    #[arg(long)]
    task: String,
    /// Print one JSON object (task, episodes, successes, success_rate, ...).
    #[arg(long)]
    json: bool,
    /// Write one MP4 per episode here (front and wrist side by side); a new or empty directory
    /// unless --force.
    #[arg(long)]
    videos: Option<PathBuf>,
    /// Write into a --videos directory that already holds files, or replace a --record dataset.
    #[arg(long)]
    force: bool,
    /// Also write every episode (cameras, states, actions, world state, outcome) as a
    /// LeRobotDataset here, for analysis (`s2s metrics`, `s2s replay`, pandas); a new directory.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Environments run at once (one batched forward for all).
    #[arg(long, default_value_t = 8)]
    envs: usize,
    /// Collector checkpoints only: predict a new chunk every this many steps (1: every step,
    /// ensembling all overlaps). Default: the run config's default (10), or the policy's chunk
    /// length if that is shorter. A target model replans instead (--n-action-steps).
    #[arg(long)]
    query_every: Option<u32>,
    /// Collector checkpoints only: the temporal-ensembling decay lambda (weights
    /// exp(-lambda * age)) [default: 0.1].
    #[arg(long)]
    lambda: Option<f64>,
    /// Collector checkpoints only: fade each new chunk in over the query interval instead of
    /// giving it its full weight at once (default: the run config's default).
    #[arg(long)]
    fade_in: Option<bool>,
    /// Target (flow-matching) checkpoints only: execute this many actions of each predicted chunk,
    /// then predict the next (receding horizon), 1 to the chunk's length (default: the
    /// checkpoint's `n-action-steps`, 10 in both presets).
    #[arg(long)]
    n_action_steps: Option<usize>,
    /// Target (flow-matching) checkpoints only: the standard deviation of the noise each chunk's
    /// integration starts from, 0-10 (default: the checkpoint's `noise-scale`; 1 samples as
    /// SmolVLA does, 0 is deterministic).
    #[arg(long)]
    noise_scale: Option<f32>,
    /// Evaluate on the task's held-out (reporting) starts instead of its grid: the first N
    /// (default 100) of a seeded stream of its own that no rollout, training or choice of
    /// settings uses. Report these figures; never decide on them (decide with --validation or
    /// the grid, the development set).
    #[arg(long, num_args = 0..=1, default_missing_value = "100", value_name = "N", conflicts_with = "validation")]
    held_out: Option<u32>,
    /// Evaluate on the task's validation starts instead of its grid: the first N (default 200)
    /// of a second seeded stream, apart from the held-out one, for choosing settings.
    #[arg(long, num_args = 0..=1, default_missing_value = "200", value_name = "N")]
    validation: Option<u32>,
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !(1..=256).contains(&args.envs) {
        return Err(super::bad_input(format!("--envs must be 1-256, got {}", args.envs)));
    }
    let task = Task::load(&args.task)?;
    let set = match (args.held_out, args.validation) {
        (Some(n), _) | (_, Some(n)) if !(1..=100_000).contains(&n) => {
            let flag = if args.held_out.is_some() { "--held-out" } else { "--validation" };
            return Err(super::bad_input(format!("{flag} must be 1-100000 starts, got {n}")));
        }
        (Some(n), _) => EvalSet::HeldOut(n),
        (None, Some(n)) => EvalSet::Validation(n),
        (None, None) => EvalSet::Grid(None),
    };
    let sim = SimModel::load(task)?;
    if args.policy.len() > MAX_MEMBERS {
        return Err(super::bad_input(format!("--policy: an ensemble takes at most {MAX_MEMBERS} checkpoints, got {}", args.policy.len())));
    }
    let overrides = TargetOverrides { noise_scale: args.noise_scale, n_action_steps: args.n_action_steps };
    let members: Vec<Box<dyn Policy>> = args.policy.iter().map(|dir| open_policy(dir, overrides)).collect::<anyhow::Result<_>>()?;
    let policy: Box<dyn Policy> = match members.len() {
        1 => members.into_iter().next().expect("one member"),
        _ => Box::new(PolicyEnsemble::new(members)?),
    };
    let inputs: Vec<&std::path::Path> = args.policy.iter().map(PathBuf::as_path).collect();
    if policy.receding_horizon().is_some() {
        // These would be ignored: a target model executes n-action-steps of each chunk, then replans.
        let given = [("--query-every", args.query_every.is_some()), ("--lambda", args.lambda.is_some()), ("--fade-in", args.fade_in.is_some())];
        if let Some((flag, _)) = given.iter().find(|(_, given)| *given) {
            return Err(super::bad_input(format!(
                "{flag} applies to collector checkpoints (temporal ensembling); a target (flow-matching) model replans every n-action-steps actions instead: use --n-action-steps"
            )));
        }
    }
    let defaults = EnsembleSettings::default();
    let query_every = args.query_every.unwrap_or_else(|| defaults.query_every.min(policy.chunk_len() as u32));
    let settings =
        EnsembleSettings { query_every, lambda: args.lambda.unwrap_or(defaults.lambda), fade_in: args.fade_in.unwrap_or(defaults.fade_in) };
    settings.validate(policy.chunk_len()).map_err(super::bad_input)?;
    if let Some(dir) = &args.videos {
        super::guard_output(dir, &inputs, args.force, |dir| dir.is_dir())?;
        super::ensure_writable_dir(dir)?;
    }
    let mut record = match &args.record {
        Some(dir) => {
            super::guard_output(dir, &inputs, args.force, |out| s2s_data::LeRobotDataset::open(out).is_ok())?;
            if args.force && dir.join("meta/info.json").is_file() {
                std::fs::remove_dir_all(dir).with_context(|| format!("cannot remove {}", dir.display()))?;
            }
            let (width, height) = policy.image_size();
            Some(
                s2s_data::LeRobotDataset::create(dir, sim.dataset_features(width, height))
                    .with_context(|| format!("cannot write {}", dir.display()))?,
            )
        }
        None => None,
    };
    let mut pending: Vec<s2s_data::Episode> = Vec::new();
    let mut record_error: Option<anyhow::Error> = None;
    let total = set.len(sim.task.evaluation_grid().len()) as u64;
    let bar = super::progress_bar(total, "eval", args.quiet || args.json);
    if let Some(dir) = &args.videos {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    // Each episode's video is written as it finishes; no frames are kept beyond that.
    let mut video_error: Option<anyhow::Error> = None;
    let result = evaluate_on(policy.as_ref(), &sim, args.envs, super::default_threads(), settings, set, |episode| {
        bar.inc(1);
        if let (Some(dir), None) = (&args.videos, &video_error) {
            video_error = write_video(dir, episode).err();
        }
        // Appended a few at a time: fewer files than one append per episode, bounded memory.
        if let (Some(dataset), None) = (record.as_mut(), &record_error) {
            pending.push(episode.clone());
            if pending.len() >= args.envs {
                record_error = dataset.append(&std::mem::take(&mut pending)).err().map(anyhow::Error::from);
            }
        }
    })?;
    if let (Some(dataset), None) = (record.as_mut(), &record_error) {
        record_error = dataset.append(&pending).err().map(anyhow::Error::from);
    }
    if let Some(error) = record_error {
        return Err(error.context("cannot record the evaluation episodes"));
    }
    bar.finish_and_clear();
    if let Some(error) = video_error {
        return Err(error);
    }
    let successes = result.episodes.iter().filter(|e| e.success).count();
    if args.json {
        let per_episode: Vec<_> =
            result.episodes.iter().map(|e| serde_json::json!({"start_xy_m": e.start_xy_m, "success": e.success, "steps": e.steps})).collect();
        println!(
            "{}",
            serde_json::json!({
                "task": sim.task.name(),
                "policy": if args.policy.len() == 1 { serde_json::json!(args.policy[0]) } else { serde_json::json!(args.policy) },
                "ensemble": args.policy.len(),
                "family": policy.family().as_str(),
                "noise_scale": policy.meta().flow.as_ref().map(|flow| flow.noise_scale),
                "n_action_steps": policy.receding_horizon(),
                "query_every": policy.receding_horizon().is_none().then_some(settings.query_every),
                "set": set.name(),
                "episodes": result.episodes.len(),
                "successes": successes,
                "success_rate": result.success_rate,
                "wilson_95": wilson_95(successes, result.episodes.len()),
                "secs": result.secs,
                "forwards": result.forwards,
                "mean_forward_batch": result.queried_envs as f64 / result.forwards.max(1) as f64,
                "per_episode": per_episode,
            })
        );
    } else {
        let (low, high) = wilson_95(successes, result.episodes.len());
        println!(
            "{}: {} policy{} succeeded on {successes}/{} {} starts ({:.1}%, Wilson 95 % {:.1}-{:.1}%) in {:.0} s",
            sim.task.name(),
            policy.family().as_str(),
            if args.policy.len() > 1 { format!(" (ensemble of {})", args.policy.len()) } else { String::new() },
            result.episodes.len(),
            set.name(),
            result.success_rate * 100.0,
            low * 100.0,
            high * 100.0,
            result.secs
        );
    }
    Ok(())
}

/// What `s2s eval` may replace in a target model's inference settings.
#[derive(Clone, Copy)]
struct TargetOverrides {
    noise_scale: Option<f32>,
    n_action_steps: Option<usize>,
}

/// The checkpoint in `dir`, of either family; the overrides replace a target model's settings,
/// and are refused for a collector.
fn open_policy(dir: &std::path::Path, overrides: TargetOverrides) -> anyhow::Result<Box<dyn Policy>> {
    let flag = match overrides {
        TargetOverrides { noise_scale: None, n_action_steps: None } => return Ok(load_policy(dir)?),
        TargetOverrides { noise_scale: Some(_), .. } => "--noise-scale",
        TargetOverrides { n_action_steps: Some(_), .. } => "--n-action-steps",
    };
    if let Some(scale) = overrides.noise_scale {
        s2s_policy::flow::check_noise_scale(scale).map_err(|error| super::bad_input(format!("--{error}")))?;
    }
    let family = s2s_policy::checkpoint::read_family(dir)?;
    if family != PolicyFamily::FlowMatching {
        return Err(super::bad_input(format!(
            "{flag} applies to target (flow-matching) checkpoints; {} holds a {} checkpoint",
            dir.display(),
            family.as_str()
        )));
    }
    let mut policy = TargetPolicy::load(dir)?;
    if let Some(scale) = overrides.noise_scale {
        policy.set_noise_scale(scale)?;
    }
    if let Some(steps) = overrides.n_action_steps {
        s2s_policy::flow::check_n_action_steps(steps, policy.chunk_len()).map_err(|error| super::bad_input(format!("--{error}")))?;
        policy.set_n_action_steps(steps)?;
    }
    Ok(Box::new(policy))
}

/// `DIR/episode-NNN-{success,failure}.mp4`: the cameras side by side (NNN is the grid index).
fn write_video(dir: &std::path::Path, episode: &s2s_data::Episode) -> anyhow::Result<()> {
    let Some(first) = episode.frames.first().and_then(|frame| frame.images.first()) else { return Ok(()) };
    let outcome = if episode.success() == Some(true) { "success" } else { "failure" };
    let path = dir.join(format!("episode-{:03}-{outcome}.mp4", episode.provenance.rollout_index));
    let mut encoder = VideoEncoder::create(&path, first.width * episode.cameras.len() as u32, first.height, episode.fps)?;
    for frame in &episode.frames {
        let views: Vec<&Image> = frame.images.iter().collect();
        encoder.push(&Image::side_by_side(&views))?;
    }
    encoder.finish()?;
    Ok(())
}
