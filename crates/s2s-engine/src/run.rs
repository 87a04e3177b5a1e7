//! The self-evolving loop (the paper's equations 6-8): train the collector on D(i), evaluate it
//! on the grid, roll it out from random starts, verify, admit score >= gamma, D(i+1) = D(i) +
//! admitted.
//!
//! Crash safety and resume: every stage writes its outputs first and records completion last
//! (a checkpoint's `checkpoint.json`, `eval.json`, per-batch appends to datasets, `report.json`,
//! all atomic); there is no separate state file, the markers are the state. A rerun skips what is complete and redoes at most the cut stage; rollouts resume
//! at the granularity of a batch of `envs` episodes. Every random draw derives from (seed,
//! iteration, task, index), so the result equals an uninterrupted run's.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use s2s_data::lerobot::write_atomic;
use s2s_data::{Episode, LeRobotDataset, Origin, Provenance, TrajectoryMetrics};
use s2s_policy::{Checkpoint, CollectorPolicy, TextEncoder, TrainConfig, TrainingSet, train};
use s2s_sim::{EnvPool, EpisodeRequest, PoolConfig, Rng, SimModel, Task, run_episodes};
use s2s_verify::{Judgement, VerifierKind};
use serde::{Deserialize, Serialize};

use crate::EngineError;
use crate::collector::{EnsembleSettings, PolicyController};
use crate::config::{RunConfig, WarmNormalizer};
use crate::evaluation::evaluate;
use crate::report::{IterationReport, Report, TaskIteration};
use crate::seeds::record_seeds;

/// For crash tests: with `S2S_DEBUG_PAUSE_STAGE=<train|eval|rollouts>` the loop stops in the
/// middle of that stage (half-way through training, after the first evaluation episode, after
/// the first rollout batch is stored but before it is admitted), says so on stderr and waits,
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

pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn dataset(&self) -> PathBuf {
        self.root.join("dataset")
    }
    pub fn iteration(&self, i: u32) -> PathBuf {
        self.root.join("iterations").join(format!("iter-{i:03}"))
    }
    pub fn checkpoint(&self, i: u32) -> PathBuf {
        self.iteration(i).join("checkpoint")
    }
    pub fn rollouts(&self, i: u32) -> PathBuf {
        self.iteration(i).join("rollouts")
    }
    pub fn eval(&self, i: u32) -> PathBuf {
        self.iteration(i).join("eval.json")
    }
    pub fn verdicts(&self, i: u32) -> PathBuf {
        self.iteration(i).join("verdicts.jsonl")
    }
    pub fn stage_times(&self, i: u32) -> PathBuf {
        self.iteration(i).join("stages.json")
    }
    /// The `vlm` verifier's answers by request hash (what makes a resumed run free).
    pub fn verifier_cache(&self) -> PathBuf {
        self.root.join("verifier-cache")
    }
}

/// Opens RUN_DIR for `config`: a new directory gets the config; an existing one must hold the
/// same config (else resuming would mix runs).
pub fn prepare(root: &Path, config: &RunConfig) -> Result<RunDir, EngineError> {
    let config_path = root.join("config.toml");
    if config_path.is_file() {
        let text = std::fs::read_to_string(&config_path).map_err(|e| EngineError::io(&config_path, e))?;
        let saved = RunConfig::from_toml(&text, &config_path.display().to_string())?;
        // How to reach the VLM server may change between sessions (a new host, more
        // concurrency); what it is asked, and everything else, may not.
        let comparable = RunConfig { vlm: saved.vlm.with_transport_of(&config.vlm), ..saved.clone() };
        if &comparable != config {
            return Err(EngineError::Config(format!(
                "{} was started with other settings; resume it with `s2s run --resume {}` or choose a new --out",
                root.display(),
                root.display()
            )));
        }
        if &saved != config {
            write_atomic(&config_path, config.to_toml().as_bytes())?;
        }
    } else {
        if std::fs::read_dir(root).is_ok_and(|mut entries| entries.next().is_some()) {
            return Err(EngineError::Config(format!(
                "{} exists and is not a run directory (no config.toml); choose a new or empty --out",
                root.display()
            )));
        }
        std::fs::create_dir_all(root).map_err(|e| EngineError::io(root, e))?;
        write_atomic(&config_path, config.to_toml().as_bytes())?;
    }
    Ok(RunDir { root: root.to_path_buf() })
}

/// Reads the config of an existing run directory (for `--resume`).
pub fn saved_config(root: &Path) -> Result<RunConfig, EngineError> {
    let path = root.join("config.toml");
    let text =
        std::fs::read_to_string(&path).map_err(|_| EngineError::Config(format!("{} is not a run directory (no config.toml)", root.display())))?;
    RunConfig::from_toml(&text, &path.display().to_string())
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), EngineError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| EngineError::io(parent, e))?;
    }
    write_atomic(path, &serde_json::to_vec_pretty(value).expect("serialises"))?;
    Ok(())
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Option<T> {
    std::fs::read(path).ok().and_then(|bytes| serde_json::from_slice(&bytes).ok())
}

/// One task's loaded model and reference seed.
struct TaskContext {
    sim: Arc<SimModel>,
    reference: Episode,
}

/// Runs (or resumes) the loop to completion; returns the report.
pub fn run(root: &Path, config: &RunConfig, threads: usize, mut events: impl FnMut(Event)) -> Result<Report, EngineError> {
    // Everything the config names is loaded and checked before the run directory is touched, so
    // a mistake leaves nothing behind that would block the corrected rerun.
    config.validate()?;
    let kind = config.verifier;
    kind.build(Some(&config.vlm), None).map_err(EngineError::Config)?;
    let text_encoder = match &config.t5 {
        Some(path) => TextEncoder::t5_from_dir(path)?,
        None => TextEncoder::Hashed { dim: 512 },
    };
    let sims: Vec<Arc<SimModel>> = config.tasks.iter().map(|t| Task::load(t).and_then(SimModel::load)).collect::<Result<_, _>>()?;
    for sim in &sims {
        sim.check_image_size(config.image_size, config.image_size)?;
    }
    let features = sims[0].dataset_features(config.image_size, config.image_size);
    let dir = prepare(root, config)?;
    let verifier = kind.build(Some(&config.vlm), Some(&dir.verifier_cache())).map_err(EngineError::Config)?;

    // D(0): the 4 corner seeds of every task, one append per task (a rerun adds what is missing).
    let mut dataset = LeRobotDataset::open_or_create(&dir.dataset(), features.clone())?;
    for (task_index, sim) in sims.iter().enumerate() {
        let has_seeds = dataset
            .episodes()
            .iter()
            .any(|e| e.tasks.first() == Some(&sim.task.spec.instruction) && e.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed));
        if !has_seeds {
            let started = Instant::now();
            events(Event::Stage { iteration: 0, stage: "seeds", total: 4 });
            let seeds = record_seeds(sim, config.image_size, Rng::derive(&[config.seed, task_index as u64]), threads)?;
            dataset.append(&seeds)?;
            events(Event::StageDone {
                iteration: 0,
                stage: "seeds",
                secs: started.elapsed().as_secs_f64(),
                summary: format!("{} seeds of {}", seeds.len(), sim.task.name()),
            });
        }
    }
    let mut tasks = Vec::new();
    for sim in &sims {
        let reference_index = s2s_verify::reference::reference_seed_index(&dataset, &sim.task.spec.instruction)
            .ok_or_else(|| EngineError::Config(format!("no successful seed episode of {} in {}", sim.task.name(), dir.dataset().display())))?;
        let reference = dataset.read_episode(reference_index, verifier.needs_images())?;
        tasks.push(TaskContext { sim: sim.clone(), reference });
    }

    let settings = EnsembleSettings { query_every: config.query_every, lambda: config.lambda };
    let mut report = Report::new(config.clone());
    for iteration in 0..config.iterations {
        let mut stage_secs: Vec<(String, f64)> = read_json(&dir.stage_times(iteration)).unwrap_or_default();
        let timed = |name: &str, secs: f64, stage_secs: &mut Vec<(String, f64)>| -> Result<(), EngineError> {
            stage_secs.retain(|(n, _)| n != name);
            stage_secs.push((name.to_string(), secs));
            write_json(&dir.stage_times(iteration), stage_secs)
        };
        // Train on D(i).
        let checkpoint_dir = dir.checkpoint(iteration);
        if !checkpoint_dir.join("checkpoint.json").is_file() {
            let started = Instant::now();
            let dataset_root = dir.dataset();
            let mut set = TrainingSet::load(&[dataset_root.as_path()], |_, _| {})?;
            let mut model = config.preset.config(features.cameras.len(), features.state_names.len(), features.action_names.len());
            model.text_dim = text_encoder.dim();
            let warm = if config.warm_start && iteration > 0 {
                Some(Checkpoint::load(&dir.checkpoint(iteration - 1), &s2s_policy::train::device(), Some(config.preset.as_str()))?)
            } else {
                None
            };
            if let (Some(warm), WarmNormalizer::Keep) = (&warm, config.warm_normalizer) {
                set.state_norm = warm.meta.state_norm.clone();
                set.action_norm = warm.meta.action_norm.clone();
            }
            let train_config = TrainConfig {
                steps: config.train_steps,
                batch_size: config.batch_size,
                learning_rate: config.learning_rate,
                seed: Rng::derive(&[config.seed, u64::from(iteration), 0x7A1E]),
                ..TrainConfig::default()
            };
            events(Event::Stage { iteration, stage: "train", total: config.train_steps });
            let checkpoint = train(&set, &model, &text_encoder, &train_config, warm, |p| {
                events(Event::Progress { done: p.step + 1 });
                if p.step + 1 == config.train_steps / 2 {
                    debug_pause("train");
                }
            })?;
            checkpoint.save(&checkpoint_dir)?;
            let secs = started.elapsed().as_secs_f64();
            timed("train", secs, &mut stage_secs)?;
            events(Event::StageDone {
                iteration,
                stage: "train",
                secs,
                summary: format!("{} episodes, final loss {:.4}", set.episodes.len(), checkpoint.meta.training.final_loss),
            });
        }
        let policy = CollectorPolicy::load(&checkpoint_dir)?;

        // Evaluate on every task's grid.
        let eval: Vec<(String, f64)> = match read_json(&dir.eval(iteration)) {
            Some(eval) => eval,
            None => {
                let started = Instant::now();
                let total = tasks.iter().map(|t| config.eval_episodes.map_or(t.sim.task.evaluation_grid().len(), |n| n as usize) as u64).sum();
                events(Event::Stage { iteration, stage: "eval", total });
                let mut done = 0;
                let mut rates = Vec::new();
                for task in &tasks {
                    let result = evaluate(&policy, &task.sim, config.envs, threads, settings, config.eval_episodes, |_| {
                        done += 1;
                        events(Event::Progress { done });
                        if done == 1 {
                            debug_pause("eval");
                        }
                    })?;
                    rates.push((task.sim.task.name().to_string(), result.success_rate));
                }
                write_json(&dir.eval(iteration), &rates)?;
                let secs = started.elapsed().as_secs_f64();
                timed("eval", secs, &mut stage_secs)?;
                let summary = rates.iter().map(|(t, r)| format!("{t} {:.1}%", r * 100.0)).collect::<Vec<_>>().join(", ");
                events(Event::StageDone { iteration, stage: "eval", secs, summary });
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
            timed("rollouts", secs, &mut stage_secs)?;
            let summary =
                rollout_stats.iter().map(|s| format!("{}: {} of {} admitted", s.task, s.admitted, s.rollouts)).collect::<Vec<_>>().join(", ");
            events(Event::StageDone { iteration, stage: "rollouts", secs, summary });
        }

        // The iteration's figures.
        let dataset_episodes = dataset.episodes().len() as u64;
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
                dataset_episodes: dataset.episodes().iter().filter(|e| e.tasks.first() == Some(&task.sim.task.spec.instruction)).count() as u64,
            });
        }
        report.iterations.push(IterationReport { iteration, dataset_episodes, tasks: per_task, stage_secs: stage_secs.clone() });
        report.write(&dir.root)?;
    }
    Ok(report)
}

/// What one task's rollouts of one iteration gave.
struct RolloutStats {
    task: String,
    rollouts: u32,
    admitted: u32,
    successes: u32,
    precision: Option<f64>,
    admitted_metrics: Option<TrajectoryMetrics>,
}

#[expect(clippy::too_many_arguments, reason = "one stage's inputs; a struct would only rename them")]
fn roll_out_task(
    dir: &RunDir,
    iteration: u32,
    task_index: usize,
    task: &TaskContext,
    config: &RunConfig,
    policy: &CollectorPolicy,
    settings: EnsembleSettings,
    threads: usize,
    verifier: &dyn s2s_verify::Verifier,
    rollouts: &mut LeRobotDataset,
    dataset: &mut LeRobotDataset,
    progress: &mut dyn FnMut(u64),
) -> Result<RolloutStats, EngineError> {
    let spec = &task.sim.task.spec;
    let n = config.rollouts_per_iteration as usize;
    let batch = config.envs.max(1);
    let mut pool: Option<EnvPool> = None;
    for start in (0..n).step_by(batch) {
        let indices: Vec<usize> = (start..(start + batch).min(n)).collect();
        // Global rollout ids of this task and iteration; the rollouts dataset holds them once each.
        let done_ids = provenance_ids(rollouts, iteration, &spec.instruction);
        let missing: Vec<usize> = indices.iter().copied().filter(|i| !done_ids.contains(&(*i as u64))).collect();
        if !missing.is_empty() {
            let pool = match &mut pool {
                Some(pool) => pool,
                None => pool.insert(EnvPool::new(
                    task.sim.clone(),
                    PoolConfig { envs: batch, threads, image_size: Some((config.image_size, config.image_size)) },
                )?),
            };
            let requests: Vec<EpisodeRequest> = missing
                .iter()
                .map(|&index| {
                    let seed = Rng::derive(&[config.seed, u64::from(iteration), task_index as u64, index as u64]);
                    let mut rng = Rng::new(seed);
                    let start_xy = spec.start_area.lerp(rng.uniform(), rng.uniform());
                    EpisodeRequest {
                        start_xy_m: start_xy,
                        seed,
                        provenance: Provenance::unverified(Origin::Collector, Some(iteration), index as u64, start_xy),
                    }
                })
                .collect();
            let mut controller = PolicyController::new(policy, &spec.instruction, settings);
            let mut episodes = run_episodes(pool, &mut controller, requests, spec.max_steps, |_| progress(1))?;
            let judgements = verifier.verify_batch(&episodes.iter().map(|e| (e, &task.reference)).collect::<Vec<_>>());
            if let Some(Judgement::Unscored { reason }) = judgements.first()
                && judgements.iter().all(|j| j.score().is_none())
            {
                // Nothing of this batch is stored, so a rerun after the verifier is fixed redoes it.
                return Err(EngineError::Verifier(format!(
                    "the {} verifier scored none of the {} rollouts of a batch (iteration {iteration}, {}): {reason}; the run stopped \
                     with everything admitted so far kept; fix the verifier and rerun the same command to resume",
                    verifier.name(),
                    judgements.len(),
                    spec.name,
                )));
            }
            let mut verdict_lines = String::new();
            for (episode, judgement) in episodes.iter_mut().zip(judgements) {
                episode.provenance.verdict_score = judgement.score();
                episode.provenance.verdict_admitted = Some(judgement.admitted(config.gamma));
                verdict_lines.push_str(
                    &serde_json::json!({
                        "iteration": iteration, "task": spec.name, "instruction": spec.instruction, "rollout": episode.provenance.rollout_index,
                        "predicate_success": episode.success(), "admitted": judgement.admitted(config.gamma), "judgement": judgement,
                    })
                    .to_string(),
                );
                verdict_lines.push('\n');
            }
            // The verdict log first (compacted at the end of the stage), then all rollouts of the
            // batch, then the admitted ones.
            append_lines(&dir.verdicts(iteration), &verdict_lines)?;
            rollouts.append(&episodes)?;
            debug_pause("rollouts");
        } else {
            progress(indices.len() as u64);
        }
        // Admit what this batch admitted and D does not hold yet (idempotent on resume).
        let in_dataset = provenance_ids(dataset, iteration, &spec.instruction);
        let mut admitted = Vec::new();
        for meta in rollouts.episodes() {
            let Some(p) = &meta.provenance else { continue };
            let id = p.rollout_index as usize;
            if p.iteration == Some(iteration)
                && meta.tasks.first() == Some(&spec.instruction)
                && indices.contains(&id)
                && p.verdict_admitted == Some(true)
                && !in_dataset.contains(&p.rollout_index)
            {
                admitted.push(rollouts.read_episode(meta.episode_index, true)?);
            }
        }
        admitted.sort_by_key(|e| e.provenance.rollout_index);
        for episode in &mut admitted {
            if config.trim_after_success {
                trim_after_success(episode, &task.reference);
            }
        }
        dataset.append(&admitted)?;
    }
    compact_verdicts(&dir.verdicts(iteration), rollouts, iteration)?;
    // Figures of this task's rollouts in this iteration.
    let mut stats = RolloutStats { task: spec.name.clone(), rollouts: 0, admitted: 0, successes: 0, precision: None, admitted_metrics: None };
    let mut admitted_true = 0;
    let mut admitted_actions = Vec::new();
    for meta in rollouts.episodes() {
        let Some(p) = &meta.provenance else { continue };
        if p.iteration != Some(iteration) || meta.tasks.first() != Some(&spec.instruction) {
            continue;
        }
        stats.rollouts += 1;
        let success = meta.outcome.as_ref().is_some_and(|o| o.success);
        stats.successes += u32::from(success);
        if p.verdict_admitted == Some(true) {
            stats.admitted += 1;
            admitted_true += u32::from(success);
            admitted_actions.push(meta.episode_index);
        }
    }
    if config.verifier != VerifierKind::Oracle && stats.admitted > 0 {
        stats.precision = Some(f64::from(admitted_true) / f64::from(stats.admitted));
    }
    if !admitted_actions.is_empty() {
        let mut sums = [0.0; 3];
        for index in &admitted_actions {
            let frames = rollouts.read_frames(*index)?;
            let actions: Vec<Vec<f64>> = frames.action.iter().map(|r| r.iter().map(|&v| f64::from(v)).collect()).collect();
            let m = TrajectoryMetrics::of(&actions);
            sums[0] += m.total_variation;
            sums[1] += m.mean_abs_jerk;
            sums[2] += m.hf_power_ratio;
        }
        let n = admitted_actions.len() as f64;
        stats.admitted_metrics = Some(TrajectoryMetrics { total_variation: sums[0] / n, mean_abs_jerk: sums[1] / n, hf_power_ratio: sums[2] / n });
    }
    Ok(stats)
}

/// Cuts an admitted success so that it ends as long after its success step as the reference
/// seed does after its own. A rollout runs the task's full time limit; what the collector does
/// after the object is placed (hovering, drifting, states no demonstration ever showed) is not
/// worth imitating, and with most of D made of rollouts it would be most of what is learned
/// about the end of the task.
pub fn trim_after_success(episode: &mut Episode, reference: &Episode) {
    let success_step = |e: &Episode| e.outcome.as_ref().and_then(|o| o.success_step).map(|s| s as usize);
    let (Some(step), Some(reference_step)) = (success_step(episode), success_step(reference)) else { return };
    let keep = (step + reference.len().saturating_sub(reference_step)).min(episode.len());
    episode.frames.truncate(keep.max(1));
}

/// Rollout ids of `iteration` and `instruction` present in `dataset`.
fn provenance_ids(dataset: &LeRobotDataset, iteration: u32, instruction: &str) -> BTreeSet<u64> {
    dataset
        .episodes()
        .iter()
        .filter(|e| e.tasks.first().map(String::as_str) == Some(instruction))
        .filter_map(|e| e.provenance.as_ref())
        .filter(|p| p.origin == Origin::Collector && p.iteration == Some(iteration))
        .map(|p| p.rollout_index)
        .collect()
}

fn append_lines(path: &Path, lines: &str) -> Result<(), EngineError> {
    use std::io::Write;
    let mut file = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| EngineError::io(path, e))?;
    file.write_all(lines.as_bytes()).map_err(|e| EngineError::io(path, e))?;
    file.sync_all().map_err(|e| EngineError::io(path, e))
}

/// Keeps one verdict line per rollout that reached the rollouts dataset (a crash between the
/// log and the data leaves lines that the rerun writes again).
fn compact_verdicts(path: &Path, rollouts: &LeRobotDataset, iteration: u32) -> Result<(), EngineError> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(()) };
    let present: BTreeSet<(String, u64)> = rollouts
        .episodes()
        .iter()
        .filter_map(|e| {
            e.provenance.as_ref().filter(|p| p.iteration == Some(iteration)).map(|p| (e.tasks.first().cloned().unwrap_or_default(), p.rollout_index))
        })
        .collect();
    let mut kept: Vec<(String, u64, String)> = Vec::new();
    for line in text.lines() {
        let Ok(value) = serde_json::from_str::<serde_json::Value>(line) else { continue };
        let key = (value["instruction"].as_str().unwrap_or_default().to_string(), value["rollout"].as_u64().unwrap_or(u64::MAX));
        if present.contains(&key) {
            kept.retain(|(i, r, _)| (i, r) != (&key.0, &key.1));
            kept.push((key.0, key.1, line.to_string()));
        }
    }
    kept.sort_by(|a, b| (&a.0, a.1).cmp(&(&b.0, b.1)));
    let body: String = kept.into_iter().map(|(_, _, line)| line + "\n").collect();
    write_atomic(path, body.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use s2s_data::{Frame, Outcome};

    fn episode(len: usize, success_step: Option<u32>) -> Episode {
        Episode {
            task: "t".into(),
            instruction: "i".into(),
            fps: 15,
            cameras: vec![],
            frames: (0..len)
                .map(|t| Frame { images: vec![], state: vec![t as f32], environment_state: Vec::new(), action: vec![t as f32], timestamp_secs: t as f32 / 15.0 })
                .collect(),
            provenance: Provenance::unverified(Origin::Collector, Some(0), 0, [0.0, 0.0]),
            outcome: Some(Outcome {
                success: success_step.is_some(),
                final_object_pos_m: [0.0; 3],
                target_pos_m: [0.0; 3],
                dropped: false,
                table_contact_steps: 0,
                success_step,
            }),
        }
    }

    #[test]
    fn admitted_successes_end_like_the_reference() {
        // The reference succeeds at step 100 of 150: a 50-step tail.
        let reference = episode(150, Some(100));
        let mut rollout = episode(190, Some(110));
        trim_after_success(&mut rollout, &reference);
        assert_eq!(rollout.len(), 160);
        assert_eq!(rollout.frames.last().unwrap().action, vec![159.0]);
        // A late success keeps everything; a failure is never cut.
        let mut late = episode(190, Some(170));
        trim_after_success(&mut late, &reference);
        assert_eq!(late.len(), 190);
        let mut failure = episode(190, None);
        trim_after_success(&mut failure, &reference);
        assert_eq!(failure.len(), 190);
    }
}
