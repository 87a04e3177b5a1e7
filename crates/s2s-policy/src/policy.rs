//! The policy seam: [`Policy`] is "a trained policy" to the engine, the evaluation and `s2s eval`
//! (its cameras, image size, state and action sizes, chunk length, a batched predict), whatever
//! family it is. [`load_policy`] opens a checkpoint of any family; [`CollectorPolicy`] is the
//! SuperTiny collector (one forward for every live environment, denormalised chunks out).

use std::path::Path;

use burn::prelude::*;
use s2s_data::Image;

use crate::PolicyError;
use crate::checkpoint::{Checkpoint, PolicyFamily};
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

/// A trained policy, ready to act, of any family.
pub trait Policy {
    fn family(&self) -> PolicyFamily;
    /// Its checkpoint.json (every family keeps one; the accessors below read it).
    fn meta(&self) -> &crate::checkpoint::CheckpointMeta;
    /// Camera names, in the order `PolicyInput::images` must follow.
    fn camera_names(&self) -> &[String] {
        &self.meta().camera_names
    }
    /// (width, height) of the images it was trained on: what environments must render.
    fn image_size(&self) -> (u32, u32) {
        self.meta().source_size()
    }
    fn state_dim(&self) -> usize {
        self.meta().model.state_dim
    }
    fn action_dim(&self) -> usize {
        self.meta().model.action_dim
    }
    /// Actions per predicted chunk.
    fn chunk_len(&self) -> usize {
        self.meta().model.chunk_len
    }
    /// One chunk (`chunk_len` x `action_dim` values, row-major, in the dataset's units) per
    /// input, in one batched forward.
    fn predict(&self, inputs: &[PolicyInput]) -> Result<Vec<Vec<f32>>, PolicyError>;
    /// Where it was loaded from (empty when built in memory), for messages.
    fn source(&self) -> &Path;
    /// `Some(n)`: execute the first n actions of each chunk, then predict again (receding
    /// horizon, the target model); `None`: predict as often as the caller asks and blend the
    /// overlapping chunks (temporal ensembling, the collector).
    fn receding_horizon(&self) -> Option<usize> {
        None
    }

    /// Whether this policy can act in an environment with `cameras` (in order), `state_dim`
    /// and `action_dim`: a clear error naming both sides if not.
    fn check_compatible(&self, cameras: &[&str], state_dim: usize, action_dim: usize) -> Result<(), PolicyError> {
        let ours: Vec<&str> = self.camera_names().iter().map(String::as_str).collect();
        if ours != cameras || self.state_dim() != state_dim || self.action_dim() != action_dim {
            return Err(PolicyError::Checkpoint {
                path: self.source().to_path_buf(),
                message: format!(
                    "it was trained on cameras [{}] with state/action {}/{}; this task has cameras [{}] with {state_dim}/{action_dim}",
                    ours.join(", "),
                    self.state_dim(),
                    self.action_dim(),
                    cameras.join(", ")
                ),
            });
        }
        Ok(())
    }
}

/// Opens the checkpoint in `dir`, whichever family `checkpoint.json` names (one written before
/// families were named holds a SuperTiny collector).
pub fn load_policy(dir: &Path) -> Result<Box<dyn Policy>, PolicyError> {
    match crate::checkpoint::read_family(dir)? {
        PolicyFamily::SuperTiny => Ok(Box::new(CollectorPolicy::load(dir)?)),
        PolicyFamily::FlowMatching => Ok(Box::new(crate::target::TargetPolicy::load(dir)?)),
    }
}

/// Refuses observations that do not fit: the number of images and state values, and images
/// that are not all one size of RGB.
pub(crate) fn check_inputs(inputs: &[PolicyInput], cameras: usize, state_dim: usize) -> Result<(), PolicyError> {
    for input in inputs {
        if input.images.len() != cameras || input.state.len() != state_dim || cameras == 0 {
            return Err(PolicyError::Data(format!(
                "an observation has {} images and {} state values; the checkpoint expects {cameras} and {state_dim}",
                input.images.len(),
                input.state.len(),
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
    }
    Ok(())
}

/// A trained SuperTiny collector ready to act.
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

    pub fn config(&self) -> &SuperTinyConfig {
        &self.checkpoint.meta.model
    }

    pub fn checkpoint(&self) -> &Checkpoint {
        &self.checkpoint
    }

    /// Predicts one chunk (K x A values, row-major, denormalised) per input, in one forward.
    pub fn predict_chunks(&self, inputs: &[PolicyInput]) -> Result<Vec<Vec<f32>>, PolicyError> {
        if inputs.is_empty() {
            return Ok(Vec::new());
        }
        let meta = &self.checkpoint.meta;
        let config = &meta.model;
        let texts: Vec<Vec<Vec<f32>>> = inputs.iter().map(|i| self.checkpoint.instruction_tokens(i.instruction)).collect::<Result<_, _>>()?;
        let mut samples = Vec::with_capacity(inputs.len());
        check_inputs(inputs, config.cameras, config.state_dim)?;
        for (input, text) in inputs.iter().zip(&texts) {
            let (width, height) = (input.images[0].width, input.images[0].height);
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

impl Policy for CollectorPolicy {
    fn family(&self) -> PolicyFamily {
        PolicyFamily::SuperTiny
    }

    fn meta(&self) -> &crate::checkpoint::CheckpointMeta {
        &self.checkpoint.meta
    }

    fn predict(&self, inputs: &[PolicyInput]) -> Result<Vec<Vec<f32>>, PolicyError> {
        self.predict_chunks(inputs)
    }

    fn source(&self) -> &Path {
        &self.dir
    }
}
