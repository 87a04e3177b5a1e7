//! The target stage, after the last iteration: the flow-matching target model trained twice
//! with the same steps and seed, on the seeds alone and on the curated dataset, and both
//! evaluated on every task's grid (the paper's Table I).

use std::time::Instant;

use s2s_data::{DatasetFeatures, Origin};
use s2s_policy::flow::FlowConfig;
use s2s_policy::{FlowCheckpoint, TargetPolicy, TextEncoder, TrainConfig, TrainingSet, train_target};
use s2s_sim::Rng;
use serde::{Deserialize, Serialize};

use super::{Event, RunDir, TaskContext, debug_pause, read_json, write_json};
use crate::EngineError;
use crate::collector::EnsembleSettings;
use crate::config::RunConfig;
use crate::evaluation::evaluate;

/// One task's Table I row: the target's grid success trained on each dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetRow {
    pub task: String,
    pub seeds_only: f64,
    pub curated: f64,
}

/// Whether an episode of D belongs to a training's data.
type Keep = fn(&s2s_data::EpisodeMeta) -> bool;

/// The two trainings: their directory name under RUN_DIR/target and their data.
const VARIANTS: [(&str, Keep); 2] =
    [("seeds-only", |meta| meta.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed)), ("curated", |_| true)];

/// Trains (or, resumed, reuses) both target models and evaluates them; returns the rows.
pub(super) fn target_stage(
    dir: &RunDir,
    config: &RunConfig,
    tasks: &[TaskContext],
    features: &DatasetFeatures,
    text_encoder: &TextEncoder,
    threads: usize,
    events: &mut dyn FnMut(Event),
) -> Result<Vec<TargetRow>, EngineError> {
    let settings = &config.target;
    let mut rates: Vec<Vec<(String, f64)>> = Vec::new();
    for (name, keep) in VARIANTS {
        let root = dir.root.join("target").join(name);
        let checkpoint_dir = root.join("checkpoint");
        let stage = format!("target {name}");
        if !checkpoint_dir.join("checkpoint.json").is_file() {
            let started = Instant::now();
            let set = TrainingSet::load_where(&[dir.dataset().as_path()], keep, |_, _| {})?;
            let mut model = FlowConfig::preset(&settings.preset, features.cameras.len(), features.state_names.len(), features.action_names.len())
                .ok_or_else(|| EngineError::Config(format!("target.preset '{}' is unknown", settings.preset)))?;
            model.base.text_dim = text_encoder.dim();
            let train_config = TrainConfig {
                steps: settings.steps,
                batch_size: settings.batch_size,
                learning_rate: config.learning_rate,
                // The same seed for both: the data is the only difference.
                seed: Rng::derive(&[config.seed, 0x7A26E7]),
                ..TrainConfig::default()
            };
            events(Event::Stage { iteration: config.iterations, stage: &stage, total: settings.steps });
            let checkpoint: FlowCheckpoint = train_target(&set, &model, text_encoder, &train_config, |p| {
                events(Event::Progress { done: p.step + 1 });
                if name == "curated" && p.step + 1 == settings.steps / 2 {
                    debug_pause("target");
                }
            })?;
            checkpoint.save(&checkpoint_dir)?;
            events(Event::StageDone {
                iteration: config.iterations,
                stage: &stage,
                secs: started.elapsed().as_secs_f64(),
                summary: format!("{} episodes, final loss {:.4}", set.episodes.len(), checkpoint.meta.training.final_loss),
            });
        }
        let eval_path = root.join("eval.json");
        let variant_rates: Vec<(String, f64)> = match read_json(&eval_path) {
            Some(rates) => rates,
            None => {
                let started = Instant::now();
                let policy = TargetPolicy::load(&checkpoint_dir)?;
                let total = tasks.iter().map(|t| config.eval_episodes.map_or(t.sim.task.evaluation_grid().len(), |n| n as usize) as u64).sum();
                let eval_stage = format!("{stage} eval");
                events(Event::Stage { iteration: config.iterations, stage: &eval_stage, total });
                let mut done = 0;
                let mut task_rates = Vec::new();
                for task in tasks {
                    // Receding horizon: the ensembling settings do not apply to the target.
                    let result = evaluate(&policy, &task.sim, config.envs, threads, EnsembleSettings::default(), config.eval_episodes, |_| {
                        done += 1;
                        events(Event::Progress { done });
                    })?;
                    task_rates.push((task.sim.task.name().to_string(), result.success_rate));
                }
                write_json(&eval_path, &task_rates)?;
                let summary = task_rates.iter().map(|(t, r)| format!("{t} {:.1}%", r * 100.0)).collect::<Vec<_>>().join(", ");
                events(Event::StageDone { iteration: config.iterations, stage: &eval_stage, secs: started.elapsed().as_secs_f64(), summary });
                task_rates
            }
        };
        rates.push(variant_rates);
    }
    Ok(rates[0]
        .iter()
        .map(|(task, seeds_only)| TargetRow {
            task: task.clone(),
            seeds_only: *seeds_only,
            curated: rates[1].iter().find(|(t, _)| t == task).map_or(0.0, |(_, r)| *r),
        })
        .collect())
}
