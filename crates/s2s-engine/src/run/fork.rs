//! A run started from another run's first iterations (`s2s run --fork RUN --fork-at K`): an
//! ablation of the verifier or of gamma that shares everything before the part that differs.
//!
//! The new run directory gets RUN's iterations before K whole (checkpoints, grid and held-out
//! figures, rollouts with their verdicts), iteration K's checkpoint and figures, and RUN's seed
//! episodes in a dataset of its own (their pictures copied, not encoded again). The loop then
//! resumes it as it resumes any interrupted run: D(K) is rebuilt by admitting the copied
//! rollouts by their recorded verdicts, and iteration K's rollouts are made again (the same
//! episodes: same checkpoint, same seeds) and judged by the new run's verifier. RUN is only read.

use std::path::{Path, PathBuf};

use s2s_data::{LeRobotDataset, Origin};
use serde::{Deserialize, Serialize};

use super::held_out::{HeldOutRow, collector_model, held_out_path};
use super::{RunDir, read_json, saved_config, write_json};
use crate::EngineError;
use crate::config::RunConfig;

/// Where a forked run came from (its `fork.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForkOrigin {
    /// The run it was forked from (absolute, links resolved).
    pub from: PathBuf,
    /// The iteration whose rollouts the fork made again.
    pub at: u32,
}

/// The settings a fork may change: what judges and admits rollouts, how many iterations follow,
/// and what is trained and evaluated after the loop. Everything else decides iterations up to K's
/// training, which the fork copies.
const MAY_DIFFER: [&str; 11] = [
    "verifier",
    "learned",
    "gamma",
    "vlm",
    "noisy-oracle",
    "oracle",
    "iterations",
    "target",
    "target-model",
    "held-out-every-iteration",
    "compute-matched-baseline",
];

/// The fork record of a run directory, if it is a fork.
pub fn fork_origin(root: &Path) -> Option<ForkOrigin> {
    read_json(&root.join("fork.json"))
}

/// The top-level keys (or `section.key`) whose values differ between two configs.
fn config_table(config: &RunConfig) -> Result<toml::Table, EngineError> {
    match toml::Value::try_from(config) {
        Ok(toml::Value::Table(table)) => Ok(table),
        Ok(_) => Err(EngineError::Config("a run config is not a table".into())),
        Err(e) => Err(EngineError::Config(format!("a run config cannot be written as TOML: {e}"))),
    }
}

/// The value of `key` (`name` or `table.name`) in a config's table, as TOML writes it.
fn value_at(table: &toml::Table, key: &str) -> Option<String> {
    let value = match key.split_once('.') {
        Some((outer, inner)) => table.get(outer)?.as_table()?.get(inner)?,
        None => table.get(key)?,
    };
    Some(value.to_string().chars().take(80).collect())
}

fn differing_keys(a: &RunConfig, b: &RunConfig) -> Result<Vec<String>, EngineError> {
    let (a, b) = (config_table(a)?, config_table(b)?);
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort_unstable();
    keys.dedup();
    let mut out = Vec::new();
    for key in keys {
        match (a.get(key), b.get(key)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) if x != y => {
                let mut inner: Vec<&String> = x.keys().chain(y.keys()).filter(|k| x.get(*k) != y.get(*k)).collect();
                inner.sort_unstable();
                inner.dedup();
                out.extend(inner.into_iter().map(|k| format!("{key}.{k}")));
            }
            (x, y) if x != y => out.push(key.clone()),
            _ => {}
        }
    }
    Ok(out)
}

/// Copies a directory tree of plain files and directories (a link or anything else in it is
/// refused: RUN is untrusted and nothing outside it is followed).
fn copy_tree(from: &Path, to: &Path) -> Result<(), EngineError> {
    real_dir(from)?;
    std::fs::create_dir_all(to).map_err(|e| EngineError::io(to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| EngineError::io(from, e))? {
        let entry = entry.map_err(|e| EngineError::io(from, e))?;
        let path = entry.path();
        let kind = std::fs::symlink_metadata(&path).map_err(|e| EngineError::io(&path, e))?.file_type();
        let target = to.join(entry.file_name());
        if kind.is_dir() {
            copy_tree(&path, &target)?;
        } else if kind.is_file() {
            std::fs::copy(&path, &target).map_err(|e| EngineError::io(&path, e))?;
        } else {
            return Err(EngineError::BadInput(format!("{} is a link or a special file; a run to fork holds only files", path.display())));
        }
    }
    Ok(())
}

/// Refuses a path of RUN that is not a directory of its own (a link is not followed).
fn real_dir(path: &Path) -> Result<(), EngineError> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_dir() => Ok(()),
        Ok(_) => Err(EngineError::BadInput(format!("{} is a link or not a directory; a run to fork holds only files", path.display()))),
        Err(e) => Err(EngineError::io(path, e)),
    }
}

/// A small JSON file of RUN (a plain file of at most 16 MiB), or `None` where there is none.
fn read_small_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Option<T>, EngineError> {
    let Ok(meta) = std::fs::symlink_metadata(path) else { return Ok(None) };
    if !meta.file_type().is_file() || meta.len() > 16 << 20 {
        return Err(EngineError::BadInput(format!("{} is not a plain JSON file of at most 16 MiB", path.display())));
    }
    Ok(read_json(path))
}

fn copy_file(from: &Path, to: &Path) -> Result<(), EngineError> {
    match std::fs::symlink_metadata(from) {
        Ok(meta) if meta.file_type().is_file() => std::fs::copy(from, to).map(|_| ()).map_err(|e| EngineError::io(from, e)),
        Ok(_) => Err(EngineError::BadInput(format!("{} is not a plain file", from.display()))),
        Err(e) => Err(EngineError::io(from, e)),
    }
}

/// Makes `root` a fork of the run `from` at iteration `at` for `config` (see the module's
/// documentation), or, where `root` is already that fork, leaves it to be resumed. RUN must not
/// be running meanwhile (its appends repack the files the fork reads).
pub fn fork(from: &Path, at: u32, root: &Path, config: &RunConfig) -> Result<(), EngineError> {
    // Everything the run would refuse is refused before anything is written.
    config.validate()?;
    super::check_verifier(config)?;
    super::text_encoder(config)?;
    super::task_models(config)?;
    let from = from.canonicalize().map_err(|_| EngineError::Config(format!("{} is not a run directory (no config.toml)", from.display())))?;
    if from.to_str().is_none() {
        return Err(EngineError::BadInput(format!("{} is not a UTF-8 path", from.display())));
    }
    if root.join("config.toml").is_file() {
        return match fork_origin(root) {
            Some(origin) if origin.at == at && same_place(&origin.from, &from) => Ok(()),
            Some(origin) => Err(EngineError::BadInput(format!(
                "{} is a fork of {} at iteration {}, not of {} at {at}; choose a new --out",
                root.display(),
                origin.from.display(),
                origin.at,
                from.display()
            ))),
            None => Err(EngineError::BadInput(format!("{} holds a run that is not a fork; choose a new --out", root.display()))),
        };
    }
    if std::fs::read_dir(root).is_ok_and(|mut entries| entries.next().is_some()) {
        return Err(EngineError::BadInput(format!("{} exists and is not a run directory; choose a new or empty --out", root.display())));
    }
    let source = RunDir { root: from.clone() };
    let old = saved_config(&from)?;
    let differ: Vec<String> =
        differing_keys(&old, config)?.into_iter().filter(|k| !MAY_DIFFER.contains(&k.split('.').next().unwrap_or_default())).collect();
    if !differ.is_empty() {
        // Each key with both values, so that the fix (e.g. `--seed 1`) is in the message.
        let (there, here) = (config_table(&old)?, config_table(config)?);
        let shown: Vec<String> = differ
            .iter()
            .map(|key| match (value_at(&there, key), value_at(&here, key)) {
                (Some(a), Some(b)) => format!("{key} ({a} there, {b} here)"),
                _ => key.clone(),
            })
            .collect();
        return Err(EngineError::BadInput(format!(
            "a fork of {} may change only {}; this config also changes {}",
            from.display(),
            MAY_DIFFER.join(", "),
            shown.join(", ")
        )));
    }
    if at >= old.iterations || at >= config.iterations {
        return Err(EngineError::BadInput(format!(
            "--fork-at {at} must be an iteration of both runs ({} has {}, the new config {})",
            from.display(),
            old.iterations,
            config.iterations
        )));
    }
    // Iteration K trained and evaluated; every one before it rolled out to its end.
    real_dir(&from.join("iterations"))?;
    for i in 0..=at {
        real_dir(&source.iteration(i))?;
        let stages: Vec<(String, f64)> = read_small_json(&source.stage_times(i))?.unwrap_or_default();
        let done = |name: &str| stages.iter().any(|(n, _)| n == name);
        let trained = source.checkpoint(i).join("checkpoint.json").is_file() && source.eval(i).is_file();
        if !trained || (i < at && !(done("rollouts") && source.rollouts(i).join("meta/info.json").is_file())) {
            return Err(EngineError::BadInput(format!(
                "{} has not finished iteration {i}'s {} yet; resume it first, or fork at an earlier iteration",
                from.display(),
                if trained { "rollouts" } else { "training and evaluation" }
            )));
        }
    }
    // The checkpoint the fork goes on from must load: a damaged one would leave a fork that
    // fails at once and, being a fork, refuses any other in its place.
    s2s_policy::load_policy(&source.checkpoint(at))
        .map_err(|error| EngineError::BadInput(format!("{}: iteration {at}'s checkpoint cannot be forked from: {error}", from.display())))?;
    let name = root.file_name().and_then(|n| n.to_str()).ok_or_else(|| EngineError::BadInput(format!("{} names no directory", root.display())))?;
    let staging = root.with_file_name(format!(".{name}.fork-partial"));
    if staging.canonicalize().is_ok_and(|s| from.starts_with(&s)) {
        return Err(EngineError::BadInput(format!("{} would be replaced by the fork's staging directory; choose another --out", from.display())));
    }
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| EngineError::io(&staging, e))?;
    }
    let new = RunDir { root: staging.clone() };
    let last = config.iterations - 1;
    for i in 0..=at {
        std::fs::create_dir_all(new.iteration(i)).map_err(|e| EngineError::io(&new.iteration(i), e))?;
        copy_tree(&source.checkpoint(i), &new.checkpoint(i))?;
        copy_file(&source.eval(i), &new.eval(i))?;
        let mut stages: Vec<(String, f64)> = read_small_json(&source.stage_times(i))?.unwrap_or_default();
        if i == at {
            stages.retain(|(n, _)| n == "train" || n == "eval");
        } else {
            copy_tree(&source.rollouts(i), &new.rollouts(i))?;
            copy_file(&source.verdicts(i), &new.verdicts(i))?;
        }
        write_json(&new.stage_times(i), &stages)?;
        // Held-out figures under the names this run gives its collectors (the last is `collector`).
        if let Some(mut rows) = read_small_json::<Vec<HeldOutRow>>(&held_out_path(&source.checkpoint(i)))? {
            rows.iter_mut().for_each(|r| r.model = collector_model(i, last));
            write_json(&held_out_path(&new.checkpoint(i)), &rows)?;
        }
    }
    // A VLM's answers by request hash: what it said of the copied rollouts, and of iteration K's
    // where the prompt is the same.
    if std::fs::symlink_metadata(source.verifier_cache()).is_ok() {
        copy_tree(&source.verifier_cache(), &new.verifier_cache())?;
    }
    // D(0): the run's seed episodes, pictures copied as they are (refused where they cannot be).
    real_dir(&source.dataset())?;
    let old_dataset = LeRobotDataset::open(&source.dataset())?;
    let seeds: Vec<(u64, s2s_data::Episode)> = old_dataset
        .episodes()
        .iter()
        .filter(|meta| meta.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed))
        .map(|meta| Ok((meta.episode_index, old_dataset.read_episode(meta.episode_index, false)?)))
        .collect::<Result<_, EngineError>>()?;
    if seeds.is_empty() {
        return Err(EngineError::BadInput(format!("{} holds no seed episodes", source.dataset().display())));
    }
    let mut dataset = LeRobotDataset::create(&new.dataset(), old_dataset.features().clone())?;
    dataset.append_copied(&old_dataset, &seeds)?;
    write_json(&staging.join("fork.json"), &ForkOrigin { from: from.clone(), at })?;
    s2s_data::lerobot::write_atomic(&staging.join("config.toml"), config.to_toml().as_bytes())?;
    // The new run appears whole or not at all.
    if root.is_dir() {
        std::fs::remove_dir(root).map_err(|e| EngineError::io(root, e))?;
    }
    std::fs::rename(&staging, root).map_err(|e| EngineError::io(root, e))
}

/// Whether two paths name the same directory (through links where they exist).
fn same_place(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_what_judges_rollouts_or_follows_the_loop_may_differ() {
        let base = RunConfig::default();
        let ablation = RunConfig { verifier: s2s_verify::VerifierKind::None, gamma: 3.0, iterations: 2, ..base.clone() };
        let keys = differing_keys(&base, &ablation).unwrap();
        assert_eq!(keys, ["gamma", "iterations", "verifier"]);
        assert!(keys.iter().all(|k| MAY_DIFFER.contains(&k.as_str())));
        let mut target = base.clone();
        target.target.steps += 1;
        target.train_steps += 1;
        assert_eq!(differing_keys(&base, &target).unwrap(), ["target.steps", "train-steps"]);
    }
}
