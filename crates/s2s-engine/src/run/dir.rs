//! The run directory: where each iteration's outputs live, its saved config, and resume.

use std::path::{Path, PathBuf};

use s2s_data::lerobot::write_atomic;
use serde::{Deserialize, Serialize};

use crate::EngineError;
use crate::config::RunConfig;

pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn dataset(&self) -> PathBuf {
        self.root.join("dataset")
    }
    pub fn iteration(&self, i: u32) -> PathBuf {
        self.root.join("iterations").join(format!("iter-{i:03}"))
    }
    pub fn checkpoint(&self, i: u32) -> PathBuf {
        self.iteration(i).join("checkpoint")
    }
    pub fn rollouts(&self, i: u32) -> PathBuf {
        self.iteration(i).join("rollouts")
    }
    pub fn eval(&self, i: u32) -> PathBuf {
        self.iteration(i).join("eval.json")
    }
    pub fn verdicts(&self, i: u32) -> PathBuf {
        self.iteration(i).join("verdicts.jsonl")
    }
    pub fn stage_times(&self, i: u32) -> PathBuf {
        self.iteration(i).join("stages.json")
    }
    /// The `learned` verifier's model, trained from D(0)'s seeds.
    pub fn learned_verifier(&self) -> PathBuf {
        self.root.join("learned-verifier.json")
    }
    /// The `vlm` verifier's answers by request hash (what makes a resumed run free).
    pub fn verifier_cache(&self) -> PathBuf {
        self.root.join("verifier-cache")
    }
}

/// Opens RUN_DIR for `config`: a new directory gets the config; an existing one must hold the
/// same config (else resuming would mix runs).
pub fn prepare(root: &Path, config: &RunConfig) -> Result<RunDir, EngineError> {
    let config_path = root.join("config.toml");
    if config_path.is_file() {
        let text = s2s_data::read_regular_text(&config_path, 1 << 20)
            .map_err(|e| EngineError::Config(format!("cannot read {}: {e}", config_path.display())))?;
        let saved = RunConfig::from_saved_toml(&text, &config_path.display().to_string())?;
        // How to reach the VLM server may change between sessions (a new host, more
        // concurrency), and so may the evaluations added after the loop (the compute-matched
        // baseline, the held-out figures of every iteration): neither changes what the loop
        // computes, so a finished run can gain them. What the VLM is asked, and everything
        // else, may not change.
        let comparable = RunConfig {
            vlm: saved.vlm.with_transport_of(&config.vlm),
            compute_matched_baseline: config.compute_matched_baseline,
            held_out_every_iteration: config.held_out_every_iteration,
            ..saved.clone()
        };
        if &comparable != config {
            return Err(EngineError::Config(format!(
                "{} was started with other settings; resume it with `s2s run --resume {}` or choose a new --out",
                root.display(),
                root.display()
            )));
        }
        if &saved != config {
            write_atomic(&config_path, config.to_toml().as_bytes())?;
        }
    } else {
        if std::fs::symlink_metadata(root).is_ok_and(|meta| !meta.is_dir()) {
            return Err(EngineError::Config(format!("{} exists and is not a directory; choose a new or empty --out", root.display())));
        }
        if std::fs::read_dir(root).is_ok_and(|mut entries| entries.next().is_some()) {
            return Err(EngineError::Config(format!(
                "{} exists and is not a run directory (no config.toml); choose a new or empty --out",
                root.display()
            )));
        }
        std::fs::create_dir_all(root).map_err(|e| EngineError::io(root, e))?;
        write_atomic(&config_path, config.to_toml().as_bytes())?;
    }
    Ok(RunDir { root: root.to_path_buf() })
}

/// Reads the config of an existing run directory (for `--resume`).
pub fn saved_config(root: &Path) -> Result<RunConfig, EngineError> {
    let path = root.join("config.toml");
    if !path.exists() {
        return Err(EngineError::Config(format!("{} is not a run directory (no config.toml)", root.display())));
    }
    let text = s2s_data::read_regular_text(&path, 1 << 20).map_err(|e| EngineError::Config(format!("cannot read {}: {e}", path.display())))?;
    RunConfig::from_saved_toml(&text, &path.display().to_string())
}

pub(crate) fn write_json(path: &Path, value: &impl Serialize) -> Result<(), EngineError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| EngineError::io(parent, e))?;
    }
    write_atomic(path, &serde_json::to_vec_pretty(value).expect("serialises"))?;
    Ok(())
}

pub(crate) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Option<T> {
    std::fs::read(path).ok().and_then(|bytes| serde_json::from_slice(&bytes).ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_may_gain_the_evaluations_after_the_loop_but_no_other_setting() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("run");
        let config = RunConfig::default();
        prepare(&root, &config).unwrap();
        let with_baseline = RunConfig { compute_matched_baseline: true, held_out_every_iteration: true, ..config.clone() };
        prepare(&root, &with_baseline).unwrap();
        assert_eq!(saved_config(&root).unwrap(), with_baseline, "config.toml records what the run now computes");
        let other = RunConfig { gamma: config.gamma + 1.0, ..with_baseline.clone() };
        let error = prepare(&root, &other).err().expect("another gamma is refused").to_string();
        assert!(error.contains("other settings"), "{error}");
        assert_eq!(saved_config(&root).unwrap(), with_baseline, "a refused config changes nothing");
    }
}
