//! Batched inference: one forward for every live environment, denormalised action chunks out.

use std::path::Path;

use burn::prelude::*;
use s2s_data::Image;

use crate::checkpoint::Checkpoint;
use crate::model::SuperTinyConfig;
use crate::train::{SampleInput, build_input, device};
use crate::PolicyError;

/// What the collector sees of one environment at one step.
pub struct PolicyInput<'a> {
    /// One image per camera, in the checkpoint's camera order.
    pub images: &'a [Image],
    /// Raw (unnormalised) state.
    pub state: &'a [f32],
    pub instruction: &'a str,
}

/// A trained collector ready to act.
pub struct CollectorPolicy {
    checkpoint: Checkpoint,
    device: Device,
}

impl CollectorPolicy {
    pub fn load(dir: &Path) -> Result<CollectorPolicy, PolicyError> {
        let device = device();
        let mut checkpoint = Checkpoint::load(dir, &device, None)?;
        checkpoint.model = checkpoint.model.valid();
        Ok(CollectorPolicy { checkpoint, device })
    }

    pub fn from_checkpoint(checkpoint: Checkpoint) -> CollectorPolicy {
        let device = device();
        let model = checkpoint.model.valid().to_device(&device);
        CollectorPolicy { checkpoint: Checkpoint::new(checkpoint.meta, model), device }
    }

    pub fn config(&self) -> &SuperTinyConfig {
        &self.checkpoint.meta.model
    }

    pub fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Predicts one chunk (K x A values, row-major, denormalised) per input, in one forward.
    pub fn predict(&self, inputs: &[PolicyInput]) -> Result<Vec<Vec<f32>>, PolicyError> {
        if inputs.is_empty() {
            return Ok(Vec::new());
        }
        let meta = &self.checkpoint.meta;
        let config = &meta.model;
        let texts: Vec<Vec<Vec<f32>>> = inputs.iter().map(|i| self.checkpoint.instruction_tokens(i.instruction)).collect::<Result<_, _>>()?;
        let mut samples = Vec::with_capacity(inputs.len());
        for (input, text) in inputs.iter().zip(&texts) {
            if input.images.len() != config.cameras || input.state.len() != config.state_dim {
                return Err(PolicyError::Data(format!(
                    "an observation has {} images and {} state values; the checkpoint expects {} and {}",
                    input.images.len(),
                    input.state.len(),
                    config.cameras,
                    config.state_dim
                )));
            }
            samples.push(SampleInput {
                images: input.images.iter().map(|i| i.rgb.as_slice()).collect(),
                source_size: input.images[0].width as usize,
                state: meta.state_norm.normalize(input.state),
                text,
            });
        }
        let batch = build_input(&samples, config, &self.device, None);
        let output = self.checkpoint.model.forward(batch);
        let values: Vec<f32> = output.into_data().try_into_vec::<f32>().map_err(|e| PolicyError::Data(format!("{e:?}")))?;
        let per_chunk = config.chunk_len * config.action_dim;
        Ok(values
            .chunks(per_chunk)
            .map(|chunk| chunk.chunks(config.action_dim).flat_map(|row| meta.action_norm.denormalize(row)).collect())
            .collect())
    }
}
