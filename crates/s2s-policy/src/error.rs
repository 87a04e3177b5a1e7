use std::path::{Path, PathBuf};

/// Everything that can go wrong in the policy layer, naming what mismatched.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Dataset(#[from] s2s_data::DataError),
    #[error("training data: {0}")]
    Data(String),
    /// A training or inference setting out of range (the user's flag or config).
    #[error("training settings: {0}")]
    Config(String),
    /// Training ran and failed: the user's input was fine (exit 1, not 2).
    #[error("the loss diverged at step {step} ({loss}); try a lower learning rate")]
    Diverged { step: u64, loss: f32 },
    /// The model ran and failed (a backend error).
    #[error("inference: {0}")]
    Inference(String),
    #[error("weights: {0}")]
    Weights(String),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error("unknown preset '{0}' (known: paper, cpu)")]
    UnknownPreset(String),
}

impl PolicyError {
    pub fn io(path: &Path, source: std::io::Error) -> PolicyError {
        PolicyError::Io { path: path.to_path_buf(), source }
    }
}
