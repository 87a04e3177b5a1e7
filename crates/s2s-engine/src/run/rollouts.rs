//! The rollout stage: the collector from seeded random starts across the pool, each batch
//! verified and stored, the admitted ones appended to D (idempotently, so a resume redoes at
//! most one batch).

use std::collections::BTreeSet;
use std::path::Path;

use s2s_data::lerobot::write_atomic;
use s2s_data::{Episode, LeRobotDataset, Origin, Provenance, TrajectoryMetrics};
use s2s_policy::CollectorPolicy;
use s2s_sim::{EnvPool, EpisodeRequest, ExploringController, PoolConfig, Rng, run_episodes};
use s2s_verify::{Judgement, VerifierKind};

use super::{RunDir, TaskContext, debug_pause};
use crate::EngineError;
use crate::collector::{EnsembleSettings, PolicyController};
use crate::config::RunConfig;
use crate::starts::StartSampler;

/// What one task's rollouts of one iteration gave.
pub(crate) struct RolloutStats {
    pub(crate) task: String,
    pub(crate) rollouts: u32,
    pub(crate) admitted: u32,
    pub(crate) successes: u32,
    pub(crate) precision: Option<f64>,
    pub(crate) admitted_metrics: Option<TrajectoryMetrics>,
}

/// The seed of one rollout: its start, its controller's randomness and its exploration offset.
fn rollout_seed(config: &RunConfig, iteration: u32, task_index: usize, rollout_index: u64) -> u64 {
    Rng::derive(&[config.seed, u64::from(iteration), task_index as u64, rollout_index])
}

#[expect(clippy::too_many_arguments, reason = "one stage's inputs; a struct would only rename them")]
pub(super) fn roll_out_task(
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
    // D's starts before this iteration (so a resumed stage draws the same starts).
    let anchors: Vec<[f64; 2]> = dataset
        .episodes()
        .iter()
        .filter(|meta| meta.tasks.first() == Some(&spec.instruction))
        .filter_map(|meta| meta.provenance.as_ref())
        .filter(|p| p.iteration.is_none_or(|i| i < iteration))
        .map(|p| p.start_xy_m)
        .collect();
    let sampler =
        StartSampler::new(spec.start_area.clone(), config.rollout_starts, anchors, config.frontier_fraction, config.frontier_radius_mm / 1000.0);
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
                    let seed = rollout_seed(config, iteration, task_index, index as u64);
                    let mut rng = Rng::new(seed);
                    let start_xy = sampler.draw(&mut rng);
                    EpisodeRequest {
                        start_xy_m: start_xy,
                        seed,
                        provenance: Provenance::unverified(Origin::Collector, Some(iteration), index as u64, start_xy),
                    }
                })
                .collect();
            let mut controller = PolicyController::new(policy, &spec.instruction, settings);
            let explore = config.explore();
            let mut exploring = ExploringController::new(&mut controller, &task.sim, explore);
            let mut episodes = run_episodes(pool, &mut exploring, requests, spec.max_steps, |_| progress(1))?;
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
                        "start_xy_m": episode.provenance.start_xy_m,
                        "explore_offset_mm": explore.offset_for_seed(rollout_seed(config, iteration, task_index, episode.provenance.rollout_index))
                            .map(|[x, y]| [x * 1000.0, y * 1000.0]),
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
                let mut episode = rollouts.read_episode(meta.episode_index, false)?;
                if config.trim_after_success {
                    trim_after_success(&mut episode, &task.reference);
                }
                admitted.push((meta.episode_index, episode));
            }
        }
        admitted.sort_by_key(|(_, e)| e.provenance.rollout_index);
        admit(rollouts, dataset, admitted)?;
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

/// Appends admitted rollouts (each with its index in `rollouts`) to D. Their pictures are copied
/// out of `rollouts` as they are, so a rollout's video is encoded once; a rollouts dataset whose
/// videos do not allow that (an older build's) has them decoded and encoded again.
fn admit(rollouts: &LeRobotDataset, dataset: &mut LeRobotDataset, admitted: Vec<(u64, Episode)>) -> Result<(), EngineError> {
    if dataset.try_append_copied(rollouts, &admitted)?.is_some() {
        return Ok(());
    }
    let mut decoded = Vec::with_capacity(admitted.len());
    for (index, episode) in admitted {
        let mut pictures = rollouts.read_episode(index, true)?;
        pictures.frames.truncate(episode.len());
        decoded.push(pictures);
    }
    dataset.append(&decoded)?;
    Ok(())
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
                .map(|t| Frame {
                    images: vec![],
                    state: vec![t as f32],
                    environment_state: Vec::new(),
                    action: vec![t as f32],
                    timestamp_secs: t as f32 / 15.0,
                })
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
