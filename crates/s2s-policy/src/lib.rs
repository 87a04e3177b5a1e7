//! seed2scale's policy layer: the SuperTiny collector (ResNet image features, a T5 text encoder,
//! a state MLP, a transformer decoder over learnable queries, an action-chunk head), its
//! training, checkpoints, batched inference and temporal ensembling.
//!
//! Must not know about MuJoCo: it sees observations (images, state, instruction) and returns
//! actions.

pub mod checkpoint;
mod ema;
pub mod ensemble;
mod error;
pub mod flex_kernels;
pub mod flow;
pub mod model;
mod parallel;
pub mod policy;
pub mod samples;
pub mod settings;
pub mod target;
pub mod text;
pub mod train;

pub use checkpoint::{Checkpoint, CheckpointMeta, PolicyFamily};
pub use ensemble::TemporalEnsembler;
pub use error::PolicyError;
pub use model::{NormKind, Preset, SuperTiny, SuperTinyConfig};
pub use policy::{CollectorPolicy, Policy, PolicyInput, load_policy};
pub use samples::{EpisodeCache, Normalizer, TrainingEpisode, TrainingSet};
pub use target::{FlowCheckpoint, TargetPolicy, train_target, train_target_keeping_last};
pub use text::{T5Encoder, TextEncoder, UnigramTokenizer};
pub use train::{TrainConfig, TrainProgress, train};

use burn::module::Module;

/// Parameters of a model built from `config` (trainable and buffers), without building weights
/// on a real device for long: counts come from the module tree.
pub fn parameter_count(config: &SuperTinyConfig) -> usize {
    config.init(&train::device()).num_params()
}

/// Parameters of a target model (the text encoder not included).
pub fn flow_parameter_count(config: &flow::FlowConfig) -> usize {
    config.init(&train::device()).num_params()
}
