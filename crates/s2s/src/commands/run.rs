use std::path::PathBuf;

use s2s_engine::{Event, RunConfig};

/// Runs the self-evolving loop. Without --config it uses the built-in default (every key is
/// documented in examples/run.toml): task cylinder-to-box, its 4 scripted seeds, the cpu
/// collector, the oracle verifier, gamma 6, 5 iterations of 64 rollouts, sized for 2 cores.
#[derive(clap::Args)]
pub struct Args {
    /// A TOML file of settings (kebab-case keys; unknown keys are rejected).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The run directory (created; rerunning the same command resumes it).
    #[arg(long, default_value = "runs/default")]
    out: PathBuf,
    /// Continue the run in this directory with its saved settings.
    #[arg(long, conflicts_with_all = ["config", "out", "fork"])]
    resume: Option<PathBuf>,
    /// Start the new run (--out) from this finished or unfinished run's first iterations: its
    /// iterations before --fork-at whole (checkpoints, evaluations, rollouts and their verdicts)
    /// and iteration K's trained collector and evaluations are copied; from iteration K's
    /// rollouts on, the new run computes with its own settings. They may differ from the
    /// forked run's only in the verifier and its settings, gamma, iterations, the target model
    /// and the evaluations after the loop: a verifier or gamma ablation without training
    /// iteration 0 again. The forked run is only read; rerunning the command resumes the fork.
    #[arg(long)]
    fork: Option<PathBuf>,
    /// The iteration of --fork's run whose rollouts the new run makes again (default 0).
    #[arg(long, requires = "fork")]
    fork_at: Option<u32>,
    /// Override `tasks` (comma-separated).
    #[arg(long, value_delimiter = ',')]
    tasks: Option<Vec<String>>,
    /// Override `iterations`.
    #[arg(long)]
    iterations: Option<u32>,
    /// Override `rollouts-per-iteration`.
    #[arg(long)]
    rollouts: Option<u32>,
    /// Override `gamma`.
    #[arg(long)]
    gamma: Option<f32>,
    /// Override `verifier` (oracle, success-only, none, vlm, noisy-oracle, learned).
    #[arg(long)]
    verifier: Option<String>,
    /// Override `vlm.endpoint` (an OpenAI-compatible base URL, e.g. http://127.0.0.1:8000/v1).
    #[arg(long)]
    vlm_endpoint: Option<String>,
    /// Override `vlm.model`.
    #[arg(long)]
    vlm_model: Option<String>,
    /// Override `train-steps`.
    #[arg(long)]
    train_steps: Option<u64>,
    /// Override `seed`.
    #[arg(long)]
    seed: Option<u64>,
    /// Start from the seed demonstrations in this LeRobotDataset v3.0 directory instead of the
    /// expert's (`seeds`): every episode whose task is a run task's instruction, 1 or more per
    /// task. It must record what the run records: the task's cameras (any order) at the run's
    /// image size, the task's control rate as fps, its robot's state and action, and the world
    /// state (s2s.environment_state); nothing is resized or resampled, and a mismatch
    /// is refused with what to change. Recorded by `s2s seeds`, the Python recorder, or
    /// lerobot's writer in the seed2scale environments.
    #[arg(long)]
    seeds: Option<PathBuf>,
    /// No progress bars or stage lines.
    #[arg(long)]
    quiet: bool,
    /// Print report.json's iterations as one JSON object at the end.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (root, config) = match &args.resume {
        Some(root) => {
            // A resume keeps the run's settings; only how the VLM server is reached may change.
            let changed = [
                ("--tasks", args.tasks.is_some()),
                ("--iterations", args.iterations.is_some()),
                ("--rollouts", args.rollouts.is_some()),
                ("--gamma", args.gamma.is_some()),
                ("--verifier", args.verifier.is_some()),
                ("--vlm-model", args.vlm_model.is_some()),
                ("--train-steps", args.train_steps.is_some()),
                ("--seed", args.seed.is_some()),
                ("--seeds", args.seeds.is_some()),
            ];
            let refused: Vec<&str> = changed.iter().filter(|(_, given)| *given).map(|(flag, _)| *flag).collect();
            if !refused.is_empty() {
                return Err(super::bad_input(format!(
                    "--resume continues {} with its saved settings; {} would change them (only --vlm-endpoint may be given)",
                    root.display(),
                    refused.join(", ")
                )));
            }
            let mut config = s2s_engine::run::saved_config(root)?;
            if let Some(endpoint) = args.vlm_endpoint.clone() {
                config.vlm.endpoint = endpoint;
            }
            config.validate()?;
            (root.clone(), config)
        }
        None => {
            let mut config = read_config(args.config.as_deref())?;
            if let Some(tasks) = args.tasks.clone() {
                config.tasks = tasks;
            }
            if let Some(v) = args.iterations {
                config.iterations = v;
            }
            if let Some(v) = args.rollouts {
                config.rollouts_per_iteration = v;
            }
            if let Some(v) = args.gamma {
                config.gamma = v;
            }
            if let Some(v) = args.verifier.as_deref() {
                config.verifier = s2s_verify::VerifierKind::parse(v)
                    .ok_or_else(|| super::bad_input(format!("--verifier '{v}' is not one of {}", s2s_verify::VerifierKind::NAMES)))?;
            }
            if let Some(v) = args.vlm_endpoint.clone() {
                config.vlm.endpoint = v;
            }
            if let Some(v) = args.vlm_model.clone() {
                config.vlm.model = v;
            }
            if let Some(v) = args.train_steps {
                config.train_steps = v;
            }
            if let Some(v) = args.seed {
                config.seed = v;
            }
            if let Some(dir) = &args.seeds {
                // Saved whole in config.toml, so the run reads the same seeds wherever it resumes.
                let dir = std::fs::canonicalize(dir).map_err(|e| super::bad_input(format!("--seeds {}: {e}", dir.display())))?;
                config.seeds = Some(s2s_engine::config::SeedSource::Dataset(dir));
            }
            config.validate()?;
            if let Some(from) = &args.fork {
                // Nesting is refused here; an existing --out, by the fork (resumed where it is one).
                super::guard_output(&args.out, &[from.as_path()], true, |_| true)?;
                s2s_engine::run::fork(from, args.fork_at.unwrap_or(0), &args.out, &config)?;
            }
            (args.out.clone(), config)
        }
    };
    super::refuse_inside_data(&root, true)?;
    let quiet = args.quiet || args.json;
    let report = s2s_engine::run(&root, &config, super::default_threads(), stage_display(quiet))?;
    if args.json {
        println!("{}", serde_json::json!({ "run_dir": root, "iterations": report.rows() }));
    } else {
        println!("{}", report.table());
        println!("report: {} and {}", root.join("report.md").display(), root.join("report.html").display());
    }
    Ok(())
}

/// The run settings of a `--config` file (bad input when it cannot be read), or the built-in
/// default without one.
pub fn read_config(path: Option<&std::path::Path>) -> anyhow::Result<RunConfig> {
    let Some(path) = path else { return Ok(RunConfig::default()) };
    let text = s2s_data::read_regular_text(path, 1 << 20).map_err(|error| super::bad_input(format!("cannot read {}: {error}", path.display())))?;
    Ok(RunConfig::from_toml(&text, &path.display().to_string())?)
}

/// Shows a run's events: a progress bar per stage, a line as each ends (nothing when `quiet`).
pub fn stage_display(quiet: bool) -> impl FnMut(Event) {
    let mut bar: Option<indicatif::ProgressBar> = None;
    move |event| match event {
        Event::Stage { iteration, stage, total } => {
            if let Some(old) = bar.take() {
                old.finish_and_clear();
            }
            bar = Some(super::progress_bar(total, &format!("{iteration}:{stage}"), quiet));
        }
        Event::Progress { done } => {
            if let Some(bar) = &bar {
                bar.set_position(done);
            }
        }
        Event::StageDone { iteration, stage, secs, summary } => {
            if let Some(old) = bar.take() {
                old.finish_and_clear();
            }
            if !quiet {
                eprintln!("iteration {iteration} {stage:<8} {secs:>6.0} s  {summary}");
            }
        }
    }
}
