//! seed2scale's policy layer: the SuperTiny collector (ResNet image features, a T5 text encoder,
//! a state MLP, a transformer decoder over learnable queries, an action-chunk head), its
//! training, checkpoints, batched inference and temporal ensembling.
//!
//! Must not know about MuJoCo: it sees observations (images, state, instruction) and returns
//! actions.

pub mod checkpoint;
pub mod ensemble;
mod error;
pub mod model;
pub mod policy;
pub mod samples;
pub mod text;
pub mod train;

pub use checkpoint::{Checkpoint, CheckpointMeta, PolicyFamily};
pub use ensemble::TemporalEnsembler;
pub use error::PolicyError;
pub use model::{Preset, SuperTiny, SuperTinyConfig};
pub use policy::{CollectorPolicy, Policy, PolicyInput, load_policy};
pub use samples::{Normalizer, TrainingEpisode, TrainingSet};
pub use text::{T5Encoder, TextEncoder, UnigramTokenizer};
pub use train::{TrainConfig, TrainProgress, train};

use burn::module::Module;

/// Parameters of a model built from `config` (trainable and buffers), without building weights
/// on a real device for long: counts come from the module tree.
pub fn parameter_count(config: &SuperTinyConfig) -> usize {
    config.init(&train::device()).num_params()
}
