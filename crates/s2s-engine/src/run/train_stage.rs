//! The training stage: the collector on D(i), warm-started from the previous iteration.

use std::time::Instant;

use s2s_data::DatasetFeatures;
use s2s_policy::{Checkpoint, EpisodeCache, TextEncoder, TrainConfig, TrainingSet, train};
use s2s_sim::Rng;

use super::{Event, RunDir, debug_pause};
use crate::EngineError;
use crate::config::{RunConfig, WarmNormalizer};

/// Trains iteration `iteration`'s checkpoint on the run's dataset; returns the seconds it took.
pub(super) fn train_stage(
    dir: &RunDir,
    config: &RunConfig,
    iteration: u32,
    features: &DatasetFeatures,
    text_encoder: &TextEncoder,
    cache: &mut EpisodeCache,
    events: &mut dyn FnMut(Event),
) -> Result<f64, EngineError> {
    let checkpoint_dir = dir.checkpoint(iteration);
    let started = Instant::now();
    let dataset_root = dir.dataset();
    let mut model = config.collector_model(features.cameras.len(), features.state_names.len(), features.action_names.len())?;
    model.text_dim = text_encoder.dim();
    // Every iteration of a run trains the same model, warm-started or not: a run begun with an
    // earlier preset is refused rather than continued with another trunk.
    let previous = dir.checkpoint(iteration.saturating_sub(1));
    if iteration > 0 && previous.join("checkpoint.json").is_file() {
        let meta = Checkpoint::read_meta(&previous)?;
        if meta.model != model {
            return Err(EngineError::BadInput(format!(
                "{}: iteration {}'s collector is another model than this build's '{}' preset ({}); this run was started by an \
                 earlier build and cannot be resumed by this one (start a new run directory)",
                previous.display(),
                iteration - 1,
                config.preset.as_str(),
                s2s_policy::train::model_differences(&meta.model, &model)
            )));
        }
    }
    // Episodes decoded for an earlier iteration come from memory; only the new ones are decoded.
    let decoded_before = cache.decoded();
    let mut set = TrainingSet::load_cached(&[dataset_root.as_path()], |_| true, cache, |_, _| {})?;
    let decoded = cache.decoded() - decoded_before;
    let warm = if config.warm_start && iteration > 0 {
        Some(Checkpoint::load(&dir.checkpoint(iteration - 1), &s2s_policy::train::device(), Some(config.preset.as_str()))?)
    } else {
        None
    };
    if let (Some(warm), WarmNormalizer::Keep) = (&warm, config.warm_normalizer) {
        set.state_norm = warm.meta.state_norm.clone();
        set.action_norm = warm.meta.action_norm.clone();
    }
    let steps = config.train_steps_for(iteration, set.frames());
    let train_config = TrainConfig {
        steps,
        batch_size: config.batch_size,
        learning_rate: config.learning_rate,
        seed: Rng::derive(&[config.seed, u64::from(iteration), 0x7A1E]),
        ..TrainConfig::default()
    };
    events(Event::Stage { iteration, stage: "train", total: steps });
    let checkpoint = train(&set, &model, text_encoder, &train_config, warm, |p| {
        events(Event::Progress { done: p.step + 1 });
        if p.step + 1 == steps / 2 {
            debug_pause("train");
        }
    })?;
    checkpoint.save(&checkpoint_dir)?;
    let secs = started.elapsed().as_secs_f64();
    events(Event::StageDone {
        iteration,
        stage: "train",
        secs,
        summary: format!(
            "{} episodes, {steps} steps ({decoded} decoded, {:.0} MiB of frames in memory), final loss {:.4}",
            set.episodes.len(),
            cache.image_bytes() as f64 / (1024.0 * 1024.0),
            checkpoint.meta.training.final_loss
        ),
    });
    Ok(secs)
}
