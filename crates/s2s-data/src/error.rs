use std::path::PathBuf;

/// Everything that can go wrong reading or writing datasets, naming the file and the problem.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("video {path}: {message}")]
    Video { path: PathBuf, message: String },
    #[error("{path} is not a LeRobot dataset: {message}")]
    NotADataset { path: PathBuf, message: String },
    #[error("{path}: unsupported codebase_version '{found}' (this engine reads and writes v3.0)")]
    UnsupportedVersion { path: PathBuf, found: String },
    #[error("corrupt dataset file {path}: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error(
        "{path} has an unfinished append (meta/.s2s-journal); run `s2s data recover {path}` to finish or roll it back \
         (reading never changes a dataset)"
    )]
    PendingAppend { path: PathBuf },
    #[error("datasets do not match: {0}")]
    Mismatch(String),
    #[error("{0}")]
    Invalid(String),
}

impl DataError {
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> DataError {
        let path = path.into();
        move |source| DataError::Io { path, source }
    }
}
