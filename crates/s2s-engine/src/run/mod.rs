//! The self-evolving loop (the paper's equations 6-8): train the collector on D(i), evaluate it
//! on the grid, roll it out from random starts, verify, admit score >= gamma, D(i+1) = D(i) +
//! admitted.
//!
//! Crash safety and resume: every stage writes its outputs first and records completion last
//! (a checkpoint's `checkpoint.json`, `eval.json`, per-batch appends to datasets, `report.json`,
//! all atomic); there is no separate state file, the markers are the state. A rerun skips what is complete and redoes at most the cut stage; rollouts resume
//! at the granularity of a batch of `envs` episodes. Every random draw derives from (seed,
//! iteration, task, index), so the result equals an uninterrupted run's.
//!
//! One module per part: `dir` (the run directory, its config and resume), `train_stage`,
//! `eval_stage`, `rollouts` (roll out, verify, admit); this file orders them.

mod background;
mod baseline_stage;
mod dir;
mod eval_stage;
mod fork;
mod held_out;
mod rollouts;
mod target_stage;
mod train_stage;

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use s2s_data::{DatasetFeatures, Episode, LeRobotDataset, Origin};
use s2s_policy::{CollectorPolicy, EpisodeCache, TextEncoder};
use s2s_sim::{Rng, SimModel, Task};

use background::Background;
pub use background::{TargetWorker, enable_background_training};
pub use dir::{RunDir, prepare, saved_config};
pub(crate) use dir::{read_json, write_json};
pub use fork::{ForkOrigin, fork, fork_origin};
pub use rollouts::trim_after_success;

use crate::EngineError;
use crate::config::RunConfig;
use crate::report::{IterationReport, Report, TaskIteration};
use crate::seeds::record_seeds;
pub use baseline_stage::BaselineRow;
use eval_stage::eval_stage;
pub use held_out::{HeldOutRow, collector_iteration, collector_model};
use rollouts::roll_out_task;
use s2s_verify::VerifierKind;
pub use target_stage::TargetRow;
use target_stage::target_stage;
pub(crate) use target_stage::{TargetVariant, train_and_evaluate_target};
use train_stage::train_stage;

/// For crash tests: with `S2S_DEBUG_PAUSE_STAGE=<train|eval|rollouts|target>` the loop stops in
/// the middle of that stage (half-way through training, after the first evaluation episode,
/// after the first rollout batch is stored but before it is admitted, half-way through the
/// curated target's training), says so on stderr and waits,
/// so a test can SIGKILL it exactly there.
fn debug_pause(stage: &str) {
    if std::env::var("S2S_DEBUG_PAUSE_STAGE").is_ok_and(|s| s == stage) {
        eprintln!("paused in stage {stage}");
        std::thread::sleep(std::time::Duration::from_secs(600));
    }
}

/// What the loop tells its caller as it goes (for progress bars and logs).
pub enum Event<'a> {
    Stage { iteration: u32, stage: &'a str, total: u64 },
    Progress { done: u64 },
    StageDone { iteration: u32, stage: &'a str, secs: f64, summary: String },
}

/// One task's loaded model and reference seed.
pub(crate) struct TaskContext {
    pub(crate) sim: Arc<SimModel>,
    pub(crate) reference: Episode,
}

/// The instruction encoder a run config names: its T5, or the hashed stand-in.
pub(crate) fn text_encoder(config: &RunConfig) -> Result<TextEncoder, EngineError> {
    Ok(TextEncoder::t5_or_hashed(config.t5.as_deref())?)
}

/// The simulator models of a run config's tasks (loaded and checked) and the dataset features
/// they record.
pub(crate) fn task_models(config: &RunConfig) -> Result<(Vec<Arc<SimModel>>, DatasetFeatures), EngineError> {
    let sims: Vec<Arc<SimModel>> = config.tasks.iter().map(|t| Task::load(t).and_then(SimModel::load)).collect::<Result<_, _>>()?;
    for sim in &sims {
        sim.check_image_size(config.image_size, config.image_size)?;
        let grid = sim.task.evaluation_grid().len();
        if let Some(n) = config.eval_episodes.filter(|&n| n as usize > grid) {
            return Err(EngineError::Config(format!(
                "eval-episodes {n} is more than task {}'s evaluation grid of {grid} starts; leave it out for the whole grid",
                sim.task.name()
            )));
        }
    }
    let features = sims[0].dataset_features(config.image_size, config.image_size);
    Ok((sims, features))
}

/// Builds the run's verifier, which may fail only on what the config says: everything but the
/// learned verifier's model, which needs D(0)'s seeds ([`build_verifier`]).
pub(crate) fn check_verifier(config: &RunConfig) -> Result<(), EngineError> {
    if config.verifier == VerifierKind::Learned {
        return Ok(());
    }
    config.verifier.build(Some(&config.vlm), Some(&config.noisy_oracle), Some(&config.oracle), None, None).map(|_| ()).map_err(EngineError::Config)
}

/// The run's verifier. The learned one uses RUN_DIR/learned-verifier.json, trained once from
/// D(0)'s seed videos (and the labelled rollouts `[learned]` names) and not again as D grows:
/// rollouts it admitted would teach it to confirm its own mistakes.
pub(crate) fn build_verifier(dir: &RunDir, config: &RunConfig, dataset: &LeRobotDataset) -> Result<Box<dyn s2s_verify::Verifier>, EngineError> {
    if config.verifier != VerifierKind::Learned {
        let cache = dir.verifier_cache();
        return config
            .verifier
            .build(Some(&config.vlm), Some(&config.noisy_oracle), Some(&config.oracle), Some(&cache), None)
            .map_err(EngineError::Config);
    }
    let path = dir.learned_verifier();
    let model = if path.is_file() {
        s2s_verify::LearnedModel::load(&path).map_err(EngineError::Config)?
    } else {
        let model = s2s_verify::learned::train_from_datasets(dataset, &config.learned).map_err(EngineError::Config)?;
        model.save(&path).map_err(EngineError::Config)?;
        model
    };
    // Rollouts reach it straight from the simulator, so it judges their pictures as the dataset
    // will store them (its seeds were read from one).
    Ok(Box::new(s2s_verify::LearnedVerifier { model, as_stored: true }))
}

/// Whether `dataset` holds seeds of `sim`'s task.
fn has_seeds(dataset: &LeRobotDataset, sim: &SimModel) -> bool {
    dataset
        .episodes()
        .iter()
        .any(|e| e.tasks.first() == Some(&sim.task.spec.instruction) && e.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed))
}

/// The seeds the config's `seeds` names, per task, read and checked before the run directory is
/// touched; none for a task that records the expert's, or whose seeds the run's D(0) already
/// holds (a resume does not need the seed dataset again).
fn imported_seeds(
    root: &Path,
    config: &RunConfig,
    sims: &[Arc<SimModel>],
    features: &DatasetFeatures,
) -> Result<Vec<Option<Vec<Episode>>>, EngineError> {
    let Some(source) = &config.seeds else {
        return Ok(vec![None; sims.len()]);
    };
    let existing = RunDir { root: root.to_path_buf() }.dataset();
    let existing = if existing.join("meta/info.json").is_file() { Some(LeRobotDataset::open(&existing)?) } else { None };
    let instructions: Vec<&str> = sims.iter().map(|sim| sim.task.spec.instruction.as_str()).collect();
    let mut seeds = Vec::with_capacity(sims.len());
    for (name, sim) in config.tasks.iter().zip(sims) {
        let wanted = source.for_task(name).filter(|_| existing.as_ref().is_none_or(|d| !has_seeds(d, sim)));
        seeds.push(match wanted {
            Some(path) => Some(crate::seeds::seeds_from_dataset(path, sim, features, &instructions)?),
            None => None,
        });
    }
    Ok(seeds)
}

/// Runs (or resumes) the loop to completion; returns the report.
pub fn run(root: &Path, config: &RunConfig, threads: usize, mut events: impl FnMut(Event)) -> Result<Report, EngineError> {
    let mut events = |event: Event| events(event);
    // Everything the config names is loaded and checked before the run directory is touched, so
    // a mistake leaves nothing behind that would block the corrected rerun.
    config.validate()?;
    check_verifier(config)?;
    let text_encoder = text_encoder(config)?;
    let (sims, features) = task_models(config)?;
    let mut imported = imported_seeds(root, config, &sims, &features)?;
    let dir = prepare(root, config)?;

    // D(0): the seeds of every task, one append per task (a rerun adds what is missing): the
    // dataset's `seeds` names, or 4 by the expert.
    let mut dataset = LeRobotDataset::open_or_create(&dir.dataset(), features.clone())?;
    for (task_index, sim) in sims.iter().enumerate() {
        if !has_seeds(&dataset, sim) {
            let started = Instant::now();
            events(Event::Stage { iteration: 0, stage: "seeds", total: imported[task_index].as_ref().map_or(4, |s| s.len() as u64) });
            let seeds = match imported[task_index].take() {
                Some(seeds) => seeds,
                None => record_seeds(sim, config.seed_starts, config.image_size, Rng::derive(&[config.seed, task_index as u64]), threads)?,
            };
            dataset.append(&seeds)?;
            events(Event::StageDone {
                iteration: 0,
                stage: "seeds",
                secs: started.elapsed().as_secs_f64(),
                summary: format!("{} seeds of {}", seeds.len(), sim.task.name()),
            });
        }
    }
    let verifier = build_verifier(&dir, config, &dataset)?;
    let mut tasks = Vec::new();
    for sim in &sims {
        let reference_index = s2s_verify::reference::reference_seed_index(&dataset, &sim.task.spec.instruction)
            .ok_or_else(|| EngineError::Config(format!("no successful seed episode of {} in {}", sim.task.name(), dir.dataset().display())))?;
        let reference = dataset.read_episode(reference_index, verifier.needs_images())?;
        tasks.push(TaskContext { sim: sim.clone(), reference });
    }

    // The target model on the seeds alone needs only D(0): it trains beside the loop (when the
    // binary enabled background training), starting now that D(0) is complete.
    let mut background = Background::default();
    if config.target.enabled {
        background.start(&dir, config, "seeds-only", threads)?;
    }

    let settings = config.ensemble();
    let mut report = Report::new(config.clone());
    report.fork = fork_origin(&dir.root);
    // Decoded frames of D, kept across iterations (D only grows) and for the target stage.
    let mut cache = EpisodeCache::default();
    for iteration in 0..config.iterations {
        let mut stage_secs: Vec<(String, f64)> = read_json(&dir.stage_times(iteration)).unwrap_or_default();
        let timed = |name: &str, secs: f64, stage_secs: &mut Vec<(String, f64)>| -> Result<(), EngineError> {
            stage_secs.retain(|(n, _)| n != name);
            stage_secs.push((name.to_string(), secs));
            write_json(&dir.stage_times(iteration), stage_secs)
        };
        // The last iteration trains on the final D: so can the curated target model, beside it.
        if config.target.enabled && iteration + 1 == config.iterations {
            background.start(&dir, config, "curated", threads)?;
        }
        // Train on D(i).
        let checkpoint_dir = dir.checkpoint(iteration);
        if !checkpoint_dir.join("checkpoint.json").is_file() {
            let secs = train_stage(&dir, config, iteration, &features, &text_encoder, &mut cache, &mut events)?;
            timed("train", secs, &mut stage_secs)?;
        }
        let policy = CollectorPolicy::load(&checkpoint_dir)?;

        // Evaluate on every task's grid.
        let eval: Vec<(String, f64)> = match read_json(&dir.eval(iteration)) {
            Some(eval) => eval,
            None => {
                let (rates, secs) = eval_stage(&dir, config, iteration, &tasks, &policy, settings, threads, &mut events)?;
                timed("eval", secs, &mut stage_secs)?;
                rates
            }
        };

        // Roll out, verify, admit (not after the last training: nothing would learn from it).
        let mut rollout_stats = Vec::new();
        if iteration + 1 < config.iterations {
            let started = Instant::now();
            let total = u64::from(config.rollouts_per_iteration) * tasks.len() as u64;
            events(Event::Stage { iteration, stage: "rollouts", total });
            let mut rollouts = LeRobotDataset::open_or_create(&dir.rollouts(iteration), features.clone())?;
            let mut done = rollouts.episodes().len() as u64;
            let stored_before = rollouts.episodes().len();
            for (task_index, task) in tasks.iter().enumerate() {
                let stats = roll_out_task(
                    &dir,
                    iteration,
                    task_index,
                    task,
                    config,
                    &policy,
                    settings,
                    threads,
                    verifier.as_ref(),
                    &mut rollouts,
                    &mut dataset,
                    &mut |n| {
                        done += n;
                        events(Event::Progress { done });
                    },
                )?;
                rollout_stats.push(stats);
            }
            let secs = started.elapsed().as_secs_f64();
            // A resume that found every batch stored keeps the time the stage took.
            if rollouts.episodes().len() > stored_before || !stage_secs.iter().any(|(name, _)| name == "rollouts") {
                timed("rollouts", secs, &mut stage_secs)?;
            }
            let summary =
                rollout_stats.iter().map(|s| format!("{}: {} of {} admitted", s.task, s.admitted, s.rollouts)).collect::<Vec<_>>().join(", ");
            events(Event::StageDone { iteration, stage: "rollouts", secs, summary });
        }

        // The iteration's figures.
        // D(iteration + 1): the seeds and what iterations up to this one admitted (counted from
        // provenance, so a resumed run reports every iteration as the uninterrupted one did).
        let in_d = |meta: &&s2s_data::EpisodeMeta| {
            meta.provenance.as_ref().is_none_or(|p| p.origin != Origin::Collector || p.iteration.is_none_or(|i| i <= iteration))
        };
        let dataset_episodes = dataset.episodes().iter().filter(in_d).count() as u64;
        let mut per_task = Vec::new();
        for (task, (name, rate)) in tasks.iter().zip(&eval) {
            let stats = rollout_stats.iter().find(|s| &s.task == name);
            per_task.push(TaskIteration {
                iteration,
                task: name.clone(),
                success_rate: *rate,
                rollouts: stats.map_or(0, |s| s.rollouts),
                admitted: stats.map_or(0, |s| s.admitted),
                rollout_successes: stats.map_or(0, |s| s.successes),
                verifier_precision: stats.and_then(|s| s.precision),
                admitted_metrics: stats.and_then(|s| s.admitted_metrics),
                dataset_episodes: dataset.episodes().iter().filter(in_d).filter(|e| e.tasks.first() == Some(&task.sim.task.spec.instruction)).count()
                    as u64,
            });
        }
        report.iterations.push(IterationReport { iteration, dataset_episodes, tasks: per_task, stage_secs: stage_secs.clone() });
        report.write(&dir.root)?;
    }
    if config.compute_matched_baseline {
        report.baseline = baseline_stage::baseline_stage(&dir, config, &tasks, &features, &text_encoder, threads, settings, &mut cache, &mut events)?;
        report.write(&dir.root)?;
    }
    // The collectors on the held-out starts while the target models' children may still work.
    held_out::held_out_stage(&dir, config, &tasks, threads, settings, false, &mut events)?;
    if config.target.enabled {
        report.target = target_stage(&dir, config, &tasks, &features, &text_encoder, threads, &mut cache, &mut background, &mut events)?;
        report.write(&dir.root)?;
    }
    report.held_out = held_out::held_out_stage(&dir, config, &tasks, threads, settings, true, &mut events)?;
    report.write(&dir.root)?;
    crate::html::write_run_html(&report, &dir.root)?;
    Ok(report)
}
