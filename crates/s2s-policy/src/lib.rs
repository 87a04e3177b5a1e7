//! seed2scale's policy layer: the SuperTiny collector (ResNet image features, a T5 text encoder,
//! a state MLP, a transformer decoder over learnable queries, an action-chunk head), its
//! training, checkpoints, batched inference and temporal ensembling.
//!
//! Must not know about MuJoCo: it sees observations (images, state, instruction) and returns
//! actions.

pub mod ensemble;
mod error;
pub mod samples;
pub mod text;

pub use ensemble::TemporalEnsembler;
pub use error::PolicyError;
pub use samples::{Normalizer, TrainingEpisode, TrainingSet};
pub use text::{T5Encoder, TextEncoder, UnigramTokenizer};
