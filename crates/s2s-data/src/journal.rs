//! The append journal (`meta/.s2s-journal/journal.json`) and recovery from it.
//!
//! A journal comes with the dataset, so it is as untrusted as the rest of it: someone else's
//! dataset can hold a journal that names `../victim.txt`, an absolute path, or the dataset's own
//! committed data. Nothing is touched until the whole journal has been validated:
//! - every file it names is a relative path below `data/` (`.parquet`), `videos/` (`.mp4`) or
//!   `meta/episodes/` (`.parquet`), with no `..`, no absolute or prefixed component and no
//!   symbolic link on the way;
//! - no committed episode (one of the `total_episodes` that info.json counts) refers to it;
//! - its episode count is after the committed one.
//!
//! A rollback then deletes only those files and rebuilds `tasks.parquet` and `stats.json` from
//! the committed metadata (appends only ever add tasks at the end), never from copies kept in
//! the journal; `info.json` is the commit point and is never rewritten by a rollback.
//!
//! An append that packs into the dataset's last files also names the files it replaces
//! (`replaced_files`, validated the same way). They are deleted only when the append has
//! committed: the dataset without them opens with the journal's episode count and no episode
//! refers to them. A rollback leaves them, as the committed episodes still use them.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::DataError;
use crate::lerobot::{LeRobotDataset, rename_synced, write_atomic};

pub(crate) const JOURNAL_DIR: &str = "meta/.s2s-journal";
const JOURNAL_FILE: &str = "journal.json";

/// Files one append will create, the files it replaces (an append that packs new episodes into
/// the dataset's last files writes them anew, with the new episodes, under new names), and the
/// episode count info.json has once it commits.
#[derive(Debug, Serialize, Deserialize)]
pub(crate) struct Journal {
    pub new_files: Vec<PathBuf>,
    #[serde(default)]
    pub replaced_files: Vec<PathBuf>,
    pub total_episodes_after: u64,
}

/// What [`LeRobotDataset::recover`] found and did.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "action", rename_all = "kebab-case")]
pub enum Recovery {
    /// There was no journal.
    Clean,
    /// The append had stopped before naming any file; the empty journal was removed.
    Discarded,
    /// The append had committed; only its journal was left, and was removed.
    Finished { episodes: u64 },
    /// The append had not committed: the files it had created were deleted and tasks and
    /// stats rebuilt from the committed episodes.
    RolledBack { removed_files: usize, episodes: u64 },
}

/// Whether `root` holds a journal (an append that did not finish).
pub fn pending(root: &Path) -> bool {
    std::fs::symlink_metadata(root.join(JOURNAL_DIR)).is_ok()
}

fn corrupt(path: PathBuf, message: impl Into<String>) -> DataError {
    DataError::Corrupt { path, message: message.into() }
}

/// The journal of `root`: `Ok(None)` when the directory holds no journal file yet.
fn read(root: &Path) -> Result<Option<Journal>, DataError> {
    let dir = root.join(JOURNAL_DIR);
    let meta = std::fs::symlink_metadata(&dir).map_err(DataError::io(&dir))?;
    if !meta.is_dir() {
        return Err(corrupt(dir, "the journal is not a directory (a link or a file); refusing to act on it"));
    }
    let path = dir.join(JOURNAL_FILE);
    match std::fs::symlink_metadata(&path) {
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(error) => return Err(DataError::Io { path, source: error }),
        Ok(meta) if !meta.is_file() => return Err(corrupt(path, "not a regular file")),
        Ok(meta) if meta.len() > 1 << 20 => return Err(corrupt(path, format!("{} bytes; a journal is a few hundred", meta.len()))),
        Ok(_) => {}
    }
    let bytes = std::fs::read(&path).map_err(DataError::io(&path))?;
    serde_json::from_slice(&bytes).map(Some).map_err(|error| corrupt(path, format!("not a journal: {error}")))
}

/// Checks that `file` (from a journal) may be deleted from `root`: relative, below the
/// directories an append writes to, with the extension it writes, and no link on the way.
pub(crate) fn validate_new_file(root: &Path, file: &Path) -> Result<(), String> {
    let mut parts = Vec::new();
    for component in file.components() {
        match component {
            Component::Normal(part) => parts.push(part.to_str().ok_or_else(|| format!("'{}' is not UTF-8", file.display()))?),
            _ => return Err(format!("'{}' is not a relative path inside the dataset", file.display())),
        }
    }
    let extension = file.extension().and_then(|e| e.to_str()).unwrap_or("");
    let allowed = match parts.as_slice() {
        ["data", _, _, ..] => extension == "parquet",
        ["videos", _, _, _, ..] => extension == "mp4",
        ["meta", "episodes", _, _, ..] => extension == "parquet",
        _ => false,
    };
    if !allowed || parts.iter().any(|p| p.starts_with('.')) {
        return Err(format!("'{}' is not a file an append creates (data/**.parquet, videos/**.mp4, meta/episodes/**.parquet)", file.display()));
    }
    let mut path = root.to_path_buf();
    for (i, part) in parts.iter().enumerate() {
        path.push(part);
        match std::fs::symlink_metadata(&path) {
            Ok(meta) if meta.file_type().is_symlink() => return Err(format!("'{}' goes through a symbolic link", file.display())),
            Ok(meta) if i + 1 == parts.len() && !meta.is_file() => return Err(format!("'{}' is not a regular file", file.display())),
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Ok(())
}

impl LeRobotDataset {
    /// Validates the journal of `root`, if any, and acts on it: finishes a committed append or
    /// rolls an uncommitted one back. A journal that fails validation is an error and nothing
    /// is touched.
    pub fn recover(root: &Path) -> Result<Recovery, DataError> {
        if !pending(root) {
            return Ok(Recovery::Clean);
        }
        crate::fsutil::refuse_links_below(root)?;
        let dir = root.join(JOURNAL_DIR);
        let journal_path = dir.join(JOURNAL_FILE);
        let Some(journal) = read(root)? else {
            remove_journal(root)?;
            return Ok(Recovery::Discarded);
        };
        let bad = |message: String| corrupt(journal_path.clone(), format!("{message}; nothing was changed"));
        if journal.new_files.len() + journal.replaced_files.len() > 4096 {
            return Err(bad(format!("names {} files; an append creates a handful", journal.new_files.len() + journal.replaced_files.len())));
        }
        let mut named = BTreeSet::new();
        for file in &journal.new_files {
            validate_new_file(root, file).map_err(&bad)?;
            named.insert(file.clone());
        }
        let mut replaced = BTreeSet::new();
        for file in &journal.replaced_files {
            validate_new_file(root, file).map_err(&bad)?;
            if named.contains(file) {
                return Err(bad(format!("it names '{}' as both new and replaced", file.display())));
            }
            replaced.insert(file.clone());
        }
        // A packing append committed if, without the files it replaced, the dataset opens with
        // its episode count and no episode refers to them: finish it by deleting them.
        if !replaced.is_empty()
            && let Ok(after) = LeRobotDataset::open_committed(root, &replaced)
            && after.info.total_episodes == journal.total_episodes_after
            && after.referenced_files().is_disjoint(&replaced)
        {
            for file in &replaced {
                let path = root.join(file);
                if std::fs::symlink_metadata(&path).is_ok() {
                    std::fs::remove_file(&path).map_err(DataError::io(&path))?;
                }
            }
            remove_journal(root)?;
            return Ok(Recovery::Finished { episodes: after.info.total_episodes });
        }
        // The committed dataset: info.json and the episode rows of files the journal does not name.
        let committed = LeRobotDataset::open_committed(root, &named)
            .map_err(|error| bad(format!("without the files it names the dataset does not open ({error})")))?;
        let committed_episodes = committed.info.total_episodes;
        if journal.total_episodes_after == committed_episodes && replaced.is_empty() {
            remove_journal(root)?;
            return Ok(Recovery::Finished { episodes: committed_episodes });
        }
        if journal.total_episodes_after < committed_episodes {
            return Err(bad(format!(
                "it ends at {} episodes, before the {committed_episodes} info.json has committed",
                journal.total_episodes_after
            )));
        }
        let referenced = committed.referenced_files();
        if let Some(file) = named.iter().find(|f| referenced.contains(*f)) {
            return Err(bad(format!("it names '{}', which committed episodes refer to", file.display())));
        }
        // The replaced files stay: the committed episodes still refer to them.
        // Validated: delete the uncommitted files, then rebuild tasks and stats.
        let mut removed = 0;
        for file in &named {
            let path = root.join(file);
            if std::fs::symlink_metadata(&path).is_ok() {
                std::fs::remove_file(&path).map_err(DataError::io(&path))?;
                removed += 1;
            }
        }
        let tasks_tmp = root.join("meta/tasks.parquet.restore");
        committed.write_tasks(&tasks_tmp)?;
        rename_synced(&tasks_tmp, &root.join("meta/tasks.parquet"))?;
        write_atomic(&root.join("meta/stats.json"), &serde_json::to_vec_pretty(&committed.dataset_stats_json()).expect("stats serialise"))?;
        remove_journal(root)?;
        Ok(Recovery::RolledBack { removed_files: removed, episodes: committed_episodes })
    }
}

/// Removes the journal directory (checked to be a real directory inside the dataset; removal
/// does not follow links inside it) and the temporary files an append leaves.
fn remove_journal(root: &Path) -> Result<(), DataError> {
    let dir = root.join(JOURNAL_DIR);
    if std::fs::symlink_metadata(&dir).is_ok_and(|m| m.is_dir()) {
        std::fs::remove_dir_all(&dir).map_err(DataError::io(&dir))?;
    }
    for stale in ["tasks.parquet.tmp", "stats.json.tmp", "info.json.tmp"] {
        let path = root.join("meta").join(stale);
        if std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_file() || m.file_type().is_symlink()) {
            let _ = std::fs::remove_file(path);
        }
    }
    Ok(())
}

/// Writes the journal of an append about to create `new_files` and, once committed, delete
/// `replaced_files` (relative to `root`).
pub(crate) fn begin(root: &Path, new_files: Vec<PathBuf>, replaced_files: Vec<PathBuf>, total_episodes_after: u64) -> Result<(), DataError> {
    let dir = root.join(JOURNAL_DIR);
    std::fs::create_dir_all(&dir).map_err(DataError::io(&dir))?;
    let journal = Journal { new_files, replaced_files, total_episodes_after };
    write_atomic(&dir.join(JOURNAL_FILE), &serde_json::to_vec_pretty(&journal).expect("journal serialises"))
}

/// Deletes the journal of a committed append.
pub(crate) fn end(root: &Path) -> Result<(), DataError> {
    let dir = root.join(JOURNAL_DIR);
    std::fs::remove_dir_all(&dir).map_err(DataError::io(&dir))
}
