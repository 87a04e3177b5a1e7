//! LeRobotDataset v3.0 on disk, as lerobot's own code writes and reads it:
//!
//! ```text
//! meta/info.json  meta/stats.json  meta/tasks.parquet
//! meta/episodes/chunk-XXX/file-YYY.parquet     one row per episode (+ s2s/ provenance columns)
//! data/chunk-XXX/file-YYY.parquet              frames of many episodes
//! videos/<camera key>/chunk-XXX/file-YYY.mp4   those episodes' frames back to back
//! ```
//!
//! Crash safety: an append only ever creates new files. Before it starts it writes a journal
//! (`meta/.s2s-journal/journal.json`, atomically) naming the files it will create; it replaces
//! tasks and stats, then commits by renaming the new `info.json` into place, then deletes the
//! journal. A journal is untrusted input like the rest of a dataset: [`LeRobotDataset::open`]
//! (what read-only commands use) never acts on one and reports it instead;
//! [`LeRobotDataset::open_for_append`] and [`LeRobotDataset::recover`] validate it first (it may
//! name only files under `data/`, `videos/` and `meta/episodes/` that no committed episode
//! refers to) and then finish a committed append or roll an uncommitted one back. The rollback
//! rebuilds tasks and stats from the committed metadata, never from copies in the journal.
//!
//! The module's files: `features` (info.json and the frame schema), `append` (writing
//! episodes), `episodes_table` (the meta/episodes codec), `read` (frames and episodes back),
//! `tasks` (meta/tasks.parquet); the journal is `crate::journal`, file helpers `crate::fsutil`.

mod append;
mod episodes_table;
mod features;
mod read;
mod tasks;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde_json::{Map, Value, json};

pub(crate) use crate::fsutil::{create_parent, read_limited, rename_synced};
pub use crate::fsutil::{list_files, refuse_links_below, write_atomic};
pub(crate) use append::{data_batch, placement_stats};
pub(crate) use episodes_table::episodes_batch;
pub use episodes_table::{EpisodeMeta, VideoLocation};
pub(crate) use features::Info;
pub use features::{DatasetFeatures, ENVIRONMENT_STATE, MAX_FPS, MAX_IMAGE_SIDE, MAX_VECTOR_DIMS, OBSERVATION_ENVIRONMENT_STATE, WorldStateKey};
pub use read::EpisodeFrames;

use crate::DataError;
use features::{DATA_PATH, VIDEO_PATH, default_data_mb, default_video_mb};
use tasks::read_tasks;

pub const CODEBASE_VERSION: &str = "v3.0";
pub const CHUNKS_SIZE: u64 = 1000;
/// Timestamps must agree with frame_index / fps to this many seconds (lerobot's tolerance).
pub const TIMESTAMP_TOLERANCE_SECS: f64 = 1e-4;

/// A LeRobotDataset v3.0 directory, open for reading and appending.
#[derive(Debug)]
pub struct LeRobotDataset {
    pub(crate) root: PathBuf,
    pub(crate) info: Info,
    pub(crate) features: DatasetFeatures,
    pub(crate) tasks: Vec<String>,
    pub(crate) episodes: Vec<EpisodeMeta>,
    /// The data file read last, parsed: reading the episodes of a packed file one after the
    /// other parses it once.
    pub(crate) last_data_file: read::DataFileMemo,
}

impl LeRobotDataset {
    /// Creates an empty dataset at `root` (which must not exist or be an empty directory).
    pub fn create(root: &Path, features: DatasetFeatures) -> Result<LeRobotDataset, DataError> {
        if root.join("meta/info.json").exists() {
            return Err(DataError::Invalid(format!("{} already holds a dataset; refusing to overwrite it", root.display())));
        }
        if root.is_dir() && std::fs::read_dir(root).map_err(DataError::io(root))?.next().is_some() {
            return Err(DataError::Invalid(format!("{} exists and is not empty; refusing to write a dataset into it", root.display())));
        }
        std::fs::create_dir_all(root.join("meta")).map_err(DataError::io(root))?;
        let info = Info {
            codebase_version: CODEBASE_VERSION.into(),
            fps: features.fps,
            features: features.to_json(),
            total_episodes: 0,
            total_frames: 0,
            total_tasks: 0,
            chunks_size: CHUNKS_SIZE,
            data_files_size_in_mb: default_data_mb(),
            video_files_size_in_mb: default_video_mb(),
            data_path: DATA_PATH.into(),
            video_path: Some(VIDEO_PATH.into()),
            robot_type: Some(features.robot_type.clone()),
            splits: Map::new(),
            other: Map::new(),
        };
        let dataset =
            LeRobotDataset { root: root.to_path_buf(), info, features, tasks: Vec::new(), episodes: Vec::new(), last_data_file: Default::default() };
        dataset.write_tasks(&dataset.root.join("meta/tasks.parquet"))?;
        write_atomic(&root.join("meta/stats.json"), b"{}")?;
        write_atomic(&root.join("meta/info.json"), &serde_json::to_vec_pretty(&dataset.info).expect("info serialises"))?;
        Ok(dataset)
    }

    /// Opens the dataset at `root` for reading. Never changes anything on disk: a dataset with an
    /// unfinished append (a journal) is an error that says how to finish or roll it back.
    pub fn open(root: &Path) -> Result<LeRobotDataset, DataError> {
        Self::require_info(root)?;
        if crate::journal::pending(root) {
            return Err(DataError::PendingAppend { path: root.to_path_buf() });
        }
        let dataset = Self::open_committed(root, &BTreeSet::new())?;
        if dataset.tasks.len() as u64 != dataset.info.total_tasks {
            return Err(DataError::Corrupt {
                path: root.join("meta/tasks.parquet"),
                message: format!("{} tasks, info.json says total_tasks {}", dataset.tasks.len(), dataset.info.total_tasks),
            });
        }
        Ok(dataset)
    }

    /// Opens the dataset at `root` to write to it: first validates and acts on a journal left by
    /// an interrupted append ([`recover`](Self::recover)).
    pub fn open_for_append(root: &Path) -> Result<LeRobotDataset, DataError> {
        Self::require_info(root)?;
        Self::recover(root)?;
        Self::open(root)
    }

    fn require_info(root: &Path) -> Result<(), DataError> {
        // A directory that is no dataset at all (`/etc`, `/`) is named as such, never walked.
        if std::fs::symlink_metadata(root.join("meta/info.json")).is_err() {
            return Err(DataError::NotADataset { path: root.to_path_buf(), message: "meta/info.json not found".into() });
        }
        crate::fsutil::refuse_links_below(root)?;
        if root.join("meta/info.json").is_file() {
            Ok(())
        } else {
            Err(DataError::NotADataset { path: root.to_path_buf(), message: "meta/info.json not found".into() })
        }
    }

    /// The committed dataset: info.json, the first `total_tasks` tasks, and the episode rows of
    /// every episodes file but those in `exclude` (relative paths an unfinished append created).
    pub(crate) fn open_committed(root: &Path, exclude: &BTreeSet<PathBuf>) -> Result<LeRobotDataset, DataError> {
        let info_path = root.join("meta/info.json");
        let bytes = read_limited(&info_path, 16 << 20)?;
        let raw: Value =
            serde_json::from_slice(&bytes).map_err(|error| DataError::Corrupt { path: info_path.clone(), message: format!("not JSON: {error}") })?;
        let version = raw["codebase_version"].as_str().unwrap_or("");
        if version != CODEBASE_VERSION {
            return Err(DataError::UnsupportedVersion { path: info_path, found: version.chars().take(40).collect() });
        }
        let info: Info = serde_json::from_value(raw).map_err(|error| DataError::Corrupt { path: info_path.clone(), message: error.to_string() })?;
        info.validate(&info_path)?;
        let features = DatasetFeatures::from_info(&info, &info_path)?;
        let tasks_path = root.join("meta/tasks.parquet");
        let mut tasks = read_tasks(&tasks_path)?;
        if (tasks.len() as u64) < info.total_tasks {
            return Err(DataError::Corrupt {
                path: tasks_path,
                message: format!("{} tasks, info.json says total_tasks {}", tasks.len(), info.total_tasks),
            });
        }
        tasks.truncate(info.total_tasks as usize);
        let mut dataset =
            LeRobotDataset { root: root.to_path_buf(), info, features, tasks, episodes: Vec::new(), last_data_file: Default::default() };
        dataset.episodes = dataset.read_episode_meta(exclude)?;
        if dataset.episodes.len() as u64 != dataset.info.total_episodes {
            return Err(DataError::Corrupt {
                path: dataset.root.join("meta/episodes"),
                message: format!("{} episode rows, info.json says {}", dataset.episodes.len(), dataset.info.total_episodes),
            });
        }
        for episode in &dataset.episodes {
            if episode.tasks.iter().any(|t| !dataset.tasks.contains(t)) {
                return Err(DataError::Corrupt {
                    path: dataset.root.join("meta/episodes"),
                    message: format!("episode {} has a task that meta/tasks.parquet does not list", episode.episode_index),
                });
            }
        }
        Ok(dataset)
    }

    /// Every file the episodes refer to, relative to the root.
    pub(crate) fn referenced_files(&self) -> BTreeSet<PathBuf> {
        let relative = |path: PathBuf| path.strip_prefix(&self.root).map(Path::to_path_buf).unwrap_or(path);
        let mut files = BTreeSet::new();
        for episode in &self.episodes {
            files.insert(relative(self.data_path(episode.data_chunk_index, episode.data_file_index)));
            files.insert(relative(self.meta_path(episode.meta_chunk_index, episode.meta_file_index)));
            for (key, video) in self.features.camera_keys().iter().zip(&episode.videos) {
                files.insert(relative(self.video_path(key, video.chunk_index, video.file_index)));
            }
        }
        files
    }

    /// Opens the dataset at `root`, or creates it with `features` if there is none.
    pub fn open_or_create(root: &Path, features: DatasetFeatures) -> Result<LeRobotDataset, DataError> {
        if root.join("meta/info.json").is_file() {
            let dataset = Self::open_for_append(root)?;
            if dataset.features != features {
                return Err(DataError::Mismatch(format!(
                    "{} holds {}, expected {}",
                    root.display(),
                    dataset.features.describe(),
                    features.describe()
                )));
            }
            Ok(dataset)
        } else {
            Self::create(root, features)
        }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn features(&self) -> &DatasetFeatures {
        &self.features
    }

    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }

    pub fn episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }

    /// Every feature of info.json as `{name, dtype, shape}`, in its order.
    pub fn feature_list(&self) -> Vec<Value> {
        self.info.features.iter().map(|(name, feature)| json!({"name": name, "dtype": feature["dtype"], "shape": feature["shape"]})).collect()
    }

    pub fn total_frames(&self) -> u64 {
        self.info.total_frames
    }

    pub fn fps(&self) -> u32 {
        self.info.fps
    }

    /// Sets info.json's totals and split from the episodes and tasks.
    pub(crate) fn update_totals(&mut self) {
        self.info.total_episodes = self.episodes.len() as u64;
        self.info.total_frames = self.episodes.last().map_or(0, |e| e.dataset_to_index);
        self.info.total_tasks = self.tasks.len() as u64;
        self.info.splits = [("train".to_string(), json!(format!("0:{}", self.info.total_episodes)))].into_iter().collect();
    }

    pub(crate) fn chunk_file(&self, counter: u64) -> (u64, u64) {
        (counter / self.info.chunks_size, counter % self.info.chunks_size)
    }

    pub(crate) fn data_path(&self, chunk: u64, file: u64) -> PathBuf {
        self.root.join(format!("data/chunk-{chunk:03}/file-{file:03}.parquet"))
    }

    pub fn video_path(&self, camera_key: &str, chunk: u64, file: u64) -> PathBuf {
        self.root.join(format!("videos/{camera_key}/chunk-{chunk:03}/file-{file:03}.mp4"))
    }

    pub(crate) fn meta_path(&self, chunk: u64, file: u64) -> PathBuf {
        self.root.join(format!("meta/episodes/chunk-{chunk:03}/file-{file:03}.parquet"))
    }

    /// The next unused file counter for data, each camera's videos, and episode metadata.
    pub(crate) fn next_counters(&self) -> (u64, Vec<u64>, u64) {
        let size = self.info.chunks_size;
        let next = |chunk: u64, file: u64| chunk * size + file + 1;
        let data = self.episodes.iter().map(|e| next(e.data_chunk_index, e.data_file_index)).max().unwrap_or(0);
        let videos = (0..self.features.cameras.len())
            .map(|c| self.episodes.iter().map(|e| next(e.videos[c].chunk_index, e.videos[c].file_index)).max().unwrap_or(0))
            .collect();
        let meta = self.episodes.iter().map(|e| next(e.meta_chunk_index, e.meta_file_index)).max().unwrap_or(0);
        (data, videos, meta)
    }
}
