//! Batched inference: one forward for every live environment, denormalised action chunks out.

use std::path::Path;

use burn::prelude::*;
use s2s_data::Image;

use crate::PolicyError;
use crate::checkpoint::Checkpoint;
use crate::model::SuperTinyConfig;
use crate::train::{SampleInput, build_input, device};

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
    /// Where it was loaded from (empty when built in memory), for messages.
    dir: std::path::PathBuf,
}

impl CollectorPolicy {
    pub fn load(dir: &Path) -> Result<CollectorPolicy, PolicyError> {
        let device = device();
        let mut checkpoint = Checkpoint::load(dir, &device, None)?;
        checkpoint.model = checkpoint.model.valid();
        Ok(CollectorPolicy { checkpoint, device, dir: dir.to_path_buf() })
    }

    pub fn from_checkpoint(checkpoint: Checkpoint) -> CollectorPolicy {
        let device = device();
        let model = checkpoint.model.valid().to_device(&device);
        CollectorPolicy { checkpoint: Checkpoint::new(checkpoint.meta, model), device, dir: Default::default() }
    }

    /// Whether this collector can act in an environment with `cameras` (in order), `state_dim`
    /// and `action_dim`: a clear error naming both sides if not.
    pub fn check_compatible(&self, cameras: &[&str], state_dim: usize, action_dim: usize) -> Result<(), PolicyError> {
        let meta = &self.checkpoint.meta;
        let ours: Vec<&str> = meta.camera_names.iter().map(String::as_str).collect();
        if ours != cameras || meta.model.state_dim != state_dim || meta.model.action_dim != action_dim {
            return Err(PolicyError::Checkpoint {
                path: self.dir.clone(),
                message: format!(
                    "it was trained on cameras [{}] with state/action {}/{}; this task has cameras [{}] with {state_dim}/{action_dim}",
                    ours.join(", "),
                    meta.model.state_dim,
                    meta.model.action_dim,
                    cameras.join(", ")
                ),
            });
        }
        Ok(())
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
            let (width, height) = (input.images[0].width, input.images[0].height);
            if input
                .images
                .iter()
                .any(|i| i.width != width || i.height != height || i.rgb.len() != (width * height * 3) as usize || width == 0 || height == 0)
            {
                return Err(PolicyError::Data(format!("an observation's images are not all {width}x{height} RGB")));
            }
            samples.push(SampleInput {
                images: input.images.iter().map(|i| i.rgb.as_slice()).collect(),
                source_width: width as usize,
                source_height: height as usize,
                state: meta.state_norm.normalize(input.state),
                text,
            });
        }
        let batch = build_input(&samples, config, &self.device, None);
        let output = self.checkpoint.model.forward(batch);
        let values: Vec<f32> = output.into_data().try_into_vec::<f32>().map_err(|e| PolicyError::Inference(format!("{e:?}")))?;
        let per_chunk = config.chunk_len * config.action_dim;
        Ok(values
            .chunks(per_chunk)
            .map(|chunk| chunk.chunks(config.action_dim).flat_map(|row| meta.action_norm.denormalize(row)).collect())
            .collect())
    }
}
