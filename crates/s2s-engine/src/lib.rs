//! seed2scale's engine: the self-evolving loop (`run`), its run directory, resume, and reports.
//! It orchestrates the simulation, data, policy and verification crates without knowing their
//! internals.

pub mod collector;
pub mod config;
pub mod evaluation;
pub mod experiment;
pub mod html;
pub mod mimicgen;
pub mod policy_ensemble;
pub mod replay;
pub mod report;
pub mod run;
pub mod seeds;
pub mod starts;
pub mod sweep;

pub use config::RunConfig;
pub use report::Report;
pub use run::{Event, run};

use std::path::{Path, PathBuf};

/// What can stop a run, naming the stage's input.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("run config: {0}")]
    Config(String),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Sim(#[from] s2s_sim::SimError),
    #[error(transparent)]
    Data(#[from] s2s_data::DataError),
    #[error(transparent)]
    Policy(#[from] s2s_policy::PolicyError),
    /// Input the user gave (a dataset, a flag) that cannot be used, naming why.
    #[error("{0}")]
    BadInput(String),
    #[error("verifier: {0}")]
    Verifier(String),
    #[error(transparent)]
    Other(#[from] anyhow::Error),
}

impl EngineError {
    pub fn io(path: &Path, source: std::io::Error) -> EngineError {
        EngineError::Io { path: path.to_path_buf(), source }
    }
}
