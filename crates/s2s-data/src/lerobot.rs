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

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{FixedSizeListBuilder, Float32Builder};
use arrow_array::{ArrayRef, Float32Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::stats::{FeatureStats, QUANTILES};
use crate::table::{self, ELEMENT};
use crate::video::VideoEncoder;
use crate::{DataError, Episode, Frame, Image, Origin, Outcome, Provenance};

pub const CODEBASE_VERSION: &str = "v3.0";
pub const CHUNKS_SIZE: u64 = 1000;
const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// Timestamps must agree with frame_index / fps to this many seconds (lerobot's tolerance).
pub const TIMESTAMP_TOLERANCE_SECS: f64 = 1e-4;

/// The scalar per-frame columns every lerobot dataset has.
const INDEX_FEATURES: [&str; 4] = ["frame_index", "episode_index", "index", "task_index"];

/// The shape of a dataset's frames.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetFeatures {
    pub fps: u32,
    pub robot_type: String,
    /// Camera names (`front`), stored under `observation.images.<name>`.
    pub cameras: Vec<String>,
    pub image_height: u32,
    pub image_width: u32,
    pub state_names: Vec<String>,
    pub action_names: Vec<String>,
}

impl DatasetFeatures {
    /// One line: cameras, image size, state and action widths, rate.
    pub fn describe(&self) -> String {
        format!(
            "cameras [{}] at {}x{}, state/action {}/{}, {} fps",
            self.cameras.join(", "),
            self.image_width,
            self.image_height,
            self.state_names.len(),
            self.action_names.len(),
            self.fps
        )
    }

    pub fn camera_key(camera: &str) -> String {
        format!("observation.images.{camera}")
    }

    fn camera_keys(&self) -> Vec<String> {
        self.cameras.iter().map(|camera| Self::camera_key(camera)).collect()
    }

    /// The `features` object of info.json.
    fn to_json(&self) -> Map<String, Value> {
        let mut features = Map::new();
        for key in self.camera_keys() {
            features.insert(
                key,
                json!({
                    "dtype": "video",
                    "shape": [self.image_height, self.image_width, 3],
                    "names": ["height", "width", "channels"],
                    "info": {
                        "video.height": self.image_height,
                        "video.width": self.image_width,
                        "video.codec": "h264",
                        "video.pix_fmt": "yuv420p",
                        "video.fps": self.fps,
                        "video.channels": 3,
                        "has_audio": false,
                        "is_depth_map": false,
                    }
                }),
            );
        }
        features.insert("observation.state".into(), json!({"dtype": "float32", "shape": [self.state_names.len()], "names": self.state_names}));
        features.insert("action".into(), json!({"dtype": "float32", "shape": [self.action_names.len()], "names": self.action_names}));
        features.insert("timestamp".into(), json!({"dtype": "float32", "shape": [1], "names": null}));
        for name in INDEX_FEATURES {
            features.insert(name.into(), json!({"dtype": "int64", "shape": [1], "names": null}));
        }
        features
    }

    fn from_info(info: &Info, path: &Path) -> Result<DatasetFeatures, DataError> {
        let corrupt = |message: String| DataError::Corrupt { path: path.to_path_buf(), message };
        let mut cameras = Vec::new();
        let mut size: Option<(u32, u32)> = None;
        for (key, feature) in &info.features {
            if feature["dtype"] == "video" || feature["dtype"] == "image" {
                // The key names a directory under videos/: it must stay one plain path component.
                let name = key.strip_prefix("observation.images.").unwrap_or(key);
                let plain = |s: &str| !s.is_empty() && !s.starts_with('.') && s.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
                if !plain(key) || !plain(name) {
                    return Err(corrupt(format!("camera feature '{}' is not a plain name (letters, digits, '.', '_', '-')", key.chars().take(80).collect::<String>())));
                }
                let shape = feature["shape"].as_array().map(|s| s.iter().map(Value::as_u64).collect::<Vec<_>>()).unwrap_or_default();
                let (height, width) = match shape.as_slice() {
                    [Some(h), Some(w), Some(3)] if (1..=MAX_IMAGE_SIDE).contains(h) && (1..=MAX_IMAGE_SIDE).contains(w) => (*h as u32, *w as u32),
                    _ => {
                        return Err(corrupt(format!(
                            "features.{key}.shape {} is not [height, width, 3] with sides 1-{MAX_IMAGE_SIDE}",
                            feature["shape"]
                        )));
                    }
                };
                if size.is_some_and(|s| s != (height, width)) {
                    return Err(corrupt(format!("camera '{key}' is {height}x{width}, another camera a different size; cameras of different sizes are not supported")));
                }
                size = Some((height, width));
                cameras.push(name.to_string());
            }
        }
        let (height, width) = size.unwrap_or((0, 0));
        let names = |key: &str| -> Result<Vec<String>, DataError> {
            let feature = info.features.get(key).ok_or_else(|| corrupt(format!("features lack '{key}'")))?;
            let dims = match feature["shape"].as_array().map(Vec::as_slice) {
                Some([dims]) => dims.as_u64().filter(|d| (1..=MAX_VECTOR_DIMS).contains(d)),
                _ => None,
            }
            .ok_or_else(|| corrupt(format!("features.{key}.shape {} is not [n] with n 1-{MAX_VECTOR_DIMS}", feature["shape"])))? as usize;
            let given: Option<Vec<String>> = feature["names"]
                .as_array()
                .filter(|names| names.len() == dims)
                .and_then(|names| names.iter().map(|n| n.as_str().map(str::to_string)).collect());
            Ok(given.unwrap_or_else(|| (0..dims).map(|i| format!("{key}_{i}")).collect()))
        };
        Ok(DatasetFeatures {
            fps: info.fps,
            robot_type: info.robot_type.clone().unwrap_or_default(),
            cameras,
            image_height: height,
            image_width: width,
            state_names: names("observation.state")?,
            action_names: names("action")?,
        })
    }

    /// The arrow schema of the data files, with the `huggingface` metadata datasets writes.
    fn data_schema(&self) -> Arc<Schema> {
        let vector = |dims: usize| DataType::FixedSizeList(Arc::new(Field::new(ELEMENT, DataType::Float32, true)), dims as i32);
        let fields = vec![
            Field::new("observation.state", vector(self.state_names.len()), true),
            Field::new("action", vector(self.action_names.len()), true),
            Field::new("timestamp", DataType::Float32, true),
            Field::new("frame_index", DataType::Int64, true),
            Field::new("episode_index", DataType::Int64, true),
            Field::new("index", DataType::Int64, true),
            Field::new("task_index", DataType::Int64, true),
        ];
        let value = |dtype: &str| json!({"dtype": dtype, "_type": "Value"});
        let list = |dims: usize| json!({"feature": value("float32"), "length": dims, "_type": "List"});
        let hf = json!({"info": {"features": {
            "observation.state": list(self.state_names.len()),
            "action": list(self.action_names.len()),
            "timestamp": value("float32"),
            "frame_index": value("int64"),
            "episode_index": value("int64"),
            "index": value("int64"),
            "task_index": value("int64"),
        }}});
        let metadata: std::collections::HashMap<String, String> = [("huggingface".to_string(), hf.to_string())].into_iter().collect();
        Arc::new(Schema::new(fields).with_metadata(metadata))
    }

    fn check_episode(&self, episode: &Episode) -> Result<(), DataError> {
        let mismatch = |what: String| DataError::Mismatch(format!("episode of task '{}' {what}", episode.task));
        if self.image_width % 2 != 0 || self.image_height % 2 != 0 {
            return Err(mismatch(format!("is to be stored as {}x{} video; H.264 (yuv420p) needs even sides", self.image_width, self.image_height)));
        }
        if episode.fps != self.fps {
            return Err(mismatch(format!("is at {} fps, the dataset at {}", episode.fps, self.fps)));
        }
        if episode.cameras != self.cameras {
            return Err(mismatch(format!("has cameras {:?}, the dataset {:?}", episode.cameras, self.cameras)));
        }
        if episode.is_empty() {
            return Err(mismatch("has no frames".into()));
        }
        for frame in &episode.frames {
            if frame.state.len() != self.state_names.len() || frame.action.len() != self.action_names.len() {
                return Err(mismatch(format!(
                    "has state/action of {}/{} values, the dataset {}/{}",
                    frame.state.len(),
                    frame.action.len(),
                    self.state_names.len(),
                    self.action_names.len()
                )));
            }
            if frame.images.len() != self.cameras.len()
                || frame.images.iter().any(|image| image.width != self.image_width || image.height != self.image_height)
            {
                return Err(mismatch(format!("has images that are not {} x {}x{}", self.cameras.len(), self.image_width, self.image_height)));
            }
        }
        Ok(())
    }
}

/// meta/info.json. Unknown keys (from other writers) are kept as they were.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Info {
    codebase_version: String,
    fps: u32,
    features: Map<String, Value>,
    pub(crate) total_episodes: u64,
    total_frames: u64,
    total_tasks: u64,
    #[serde(default = "default_chunks_size")]
    chunks_size: u64,
    #[serde(default = "default_data_mb")]
    data_files_size_in_mb: u64,
    #[serde(default = "default_video_mb")]
    video_files_size_in_mb: u64,
    data_path: String,
    video_path: Option<String>,
    robot_type: Option<String>,
    splits: Map<String, Value>,
    #[serde(flatten)]
    other: Map<String, Value>,
}

/// Largest image side, feature width and rate a dataset may declare.
pub const MAX_IMAGE_SIDE: u64 = 4096;
pub const MAX_VECTOR_DIMS: u64 = 4096;
pub const MAX_FPS: u32 = 1000;

impl Info {
    /// Rejects values that would divide by zero, overflow or make no sense, naming the key.
    fn validate(&self, path: &Path) -> Result<(), DataError> {
        let bad = |message: String| Err(DataError::Corrupt { path: path.to_path_buf(), message });
        if self.fps == 0 || self.fps > MAX_FPS {
            return bad(format!("fps {} is not within 1-{MAX_FPS}", self.fps));
        }
        if self.chunks_size == 0 || self.chunks_size > 1_000_000 {
            return bad(format!("chunks_size {} is not within 1-1000000", self.chunks_size));
        }
        if self.total_episodes > 100_000_000 || self.total_frames > 1 << 40 || self.total_tasks > 1_000_000 {
            return bad("total_episodes, total_frames or total_tasks is implausibly large".into());
        }
        if self.data_path != DATA_PATH {
            return bad(format!("data_path '{}' is not lerobot v3.0's '{DATA_PATH}'", self.data_path.chars().take(120).collect::<String>()));
        }
        let has_video = self.features.values().any(|f| f["dtype"] == "video");
        if has_video && self.video_path.as_deref() != Some(VIDEO_PATH) {
            return bad(format!("video_path {:?} is not lerobot v3.0's '{VIDEO_PATH}'", self.video_path));
        }
        Ok(())
    }
}

fn default_chunks_size() -> u64 {
    CHUNKS_SIZE
}
fn default_data_mb() -> u64 {
    100
}
fn default_video_mb() -> u64 {
    200
}

/// Where one camera's frames of an episode are.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoLocation {
    pub chunk_index: u64,
    pub file_index: u64,
    pub from_timestamp: f64,
    pub to_timestamp: f64,
}

/// One row of meta/episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMeta {
    pub episode_index: u64,
    pub tasks: Vec<String>,
    pub length: u64,
    pub data_chunk_index: u64,
    pub data_file_index: u64,
    pub dataset_from_index: u64,
    pub dataset_to_index: u64,
    /// One per camera, in the dataset's camera order.
    pub videos: Vec<VideoLocation>,
    pub meta_chunk_index: u64,
    pub meta_file_index: u64,
    /// Statistics keyed by feature name.
    pub stats: BTreeMap<String, FeatureStats>,
    /// seed2scale's own columns (absent in datasets other writers made).
    pub provenance: Option<Provenance>,
    pub outcome: Option<Outcome>,
}

/// The per-frame arrays of one episode, read from its data file.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeFrames {
    pub state: Vec<Vec<f32>>,
    pub action: Vec<Vec<f32>>,
    pub timestamp: Vec<f32>,
    pub frame_index: Vec<i64>,
    pub task_index: Vec<i64>,
}

/// A LeRobotDataset v3.0 directory, open for reading and appending.
#[derive(Debug)]
pub struct LeRobotDataset {
    pub(crate) root: PathBuf,
    pub(crate) info: Info,
    pub(crate) features: DatasetFeatures,
    pub(crate) tasks: Vec<String>,
    pub(crate) episodes: Vec<EpisodeMeta>,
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
        let dataset = LeRobotDataset { root: root.to_path_buf(), info, features, tasks: Vec::new(), episodes: Vec::new() };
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
        let raw: Value = serde_json::from_slice(&bytes)
            .map_err(|error| DataError::Corrupt { path: info_path.clone(), message: format!("not JSON: {error}") })?;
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
        let mut dataset = LeRobotDataset { root: root.to_path_buf(), info, features, tasks, episodes: Vec::new() };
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
        self.info
            .features
            .iter()
            .map(|(name, feature)| json!({"name": name, "dtype": feature["dtype"], "shape": feature["shape"]}))
            .collect()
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

    /// Appends `episodes` as new files, crash-safely; returns their episode indices.
    pub fn append(&mut self, episodes: &[Episode]) -> Result<Vec<u64>, DataError> {
        self.append_with_hook(episodes, &mut |_| {})
    }

    /// [`append`](Self::append) with a hook called between the steps (`"files"` after the new
    /// files, `"meta"` after tasks and stats, before the commit); tests use it to interrupt.
    pub fn append_with_hook(&mut self, episodes: &[Episode], hook: &mut dyn FnMut(&str)) -> Result<Vec<u64>, DataError> {
        if episodes.is_empty() {
            return Ok(Vec::new());
        }
        for episode in episodes {
            self.features.check_episode(episode)?;
        }
        let (data_counter, video_counters, meta_counter) = self.next_counters();
        let (data_chunk, data_file) = self.chunk_file(data_counter);
        let (meta_chunk, meta_file) = self.chunk_file(meta_counter);
        let camera_keys = self.features.camera_keys();
        let video_locations: Vec<(u64, u64)> = video_counters.iter().map(|&c| self.chunk_file(c)).collect();
        let data_path = self.data_path(data_chunk, data_file);
        let meta_path = self.meta_path(meta_chunk, meta_file);
        let video_paths: Vec<PathBuf> =
            camera_keys.iter().zip(&video_locations).map(|(key, (chunk, file))| self.video_path(key, *chunk, *file)).collect();
        let mut new_files = vec![data_path.clone(), meta_path.clone()];
        new_files.extend(video_paths.iter().cloned());
        for path in &new_files {
            if path.exists() {
                return Err(DataError::Corrupt { path: path.clone(), message: "file exists but no episode refers to it".into() });
            }
        }

        // Journal first: from here on, a crash leaves something `recover` can undo.
        crate::journal::begin(
            &self.root,
            new_files.iter().map(|p| p.strip_prefix(&self.root).unwrap_or(p).to_path_buf()).collect(),
            self.info.total_episodes + episodes.len() as u64,
        )?;

        // New tasks get the next indices.
        let mut tasks = self.tasks.clone();
        let mut task_index_of = |text: &str| -> i64 {
            match tasks.iter().position(|t| t == text) {
                Some(i) => i as i64,
                None => {
                    tasks.push(text.to_string());
                    (tasks.len() - 1) as i64
                }
            }
        };
        let mut next_index = self.info.total_frames;
        let mut next_episode = self.info.total_episodes;
        let mut metas = Vec::with_capacity(episodes.len());
        let mut batches = Vec::with_capacity(episodes.len());
        let mut video_offsets_secs = vec![0.0f64; camera_keys.len()];
        let fps = f64::from(self.info.fps);
        for episode in episodes {
            let task_index = task_index_of(&episode.instruction);
            let length = episode.len() as u64;
            batches.push(self.frames_batch(episode, next_episode, next_index, task_index)?);
            let videos = video_locations
                .iter()
                .zip(video_offsets_secs.iter_mut())
                .map(|((chunk, file), offset)| {
                    let from = *offset;
                    *offset += length as f64 / fps;
                    VideoLocation { chunk_index: *chunk, file_index: *file, from_timestamp: from, to_timestamp: *offset }
                })
                .collect();
            metas.push(EpisodeMeta {
                episode_index: next_episode,
                tasks: vec![episode.instruction.clone()],
                length,
                data_chunk_index: data_chunk,
                data_file_index: data_file,
                dataset_from_index: next_index,
                dataset_to_index: next_index + length,
                videos,
                meta_chunk_index: meta_chunk,
                meta_file_index: meta_file,
                stats: episode_stats(episode, &self.features, next_episode, next_index, task_index),
                provenance: Some(episode.provenance.clone()),
                outcome: episode.outcome.clone(),
            });
            next_index += length;
            next_episode += 1;
        }

        for (camera, path) in video_paths.iter().enumerate() {
            create_parent(path)?;
            let mut encoder = VideoEncoder::create(path, self.features.image_width, self.features.image_height, self.info.fps)?;
            for episode in episodes {
                for frame in &episode.frames {
                    encoder.push(&frame.images[camera])?;
                }
            }
            encoder.finish()?;
            sync_file(path)?;
        }
        create_parent(&data_path)?;
        table::write_parquet(&data_path, &batches)?;
        create_parent(&meta_path)?;
        table::write_parquet(&meta_path, &[episodes_batch(&metas, &self.features)?])?;
        for path in &new_files {
            if let Some(parent) = path.parent() {
                sync_dir(parent)?;
            }
        }
        hook("files");

        // Metadata: tasks and stats, then info.json (the commit point).
        let mut next = LeRobotDataset {
            root: self.root.clone(),
            info: self.info.clone(),
            features: self.features.clone(),
            tasks,
            episodes: self.episodes.iter().cloned().chain(metas).collect(),
        };
        next.update_totals();
        let tasks_tmp = self.root.join("meta/tasks.parquet.tmp");
        next.write_tasks(&tasks_tmp)?;
        rename_synced(&tasks_tmp, &self.root.join("meta/tasks.parquet"))?;
        write_atomic(&self.root.join("meta/stats.json"), &serde_json::to_vec_pretty(&next.dataset_stats_json()).expect("stats serialise"))?;
        hook("meta");
        write_atomic(&self.root.join("meta/info.json"), &serde_json::to_vec_pretty(&next.info).expect("info serialises"))?;
        crate::journal::end(&self.root)?;
        let indices = (self.info.total_episodes..next.info.total_episodes).collect();
        *self = next;
        Ok(indices)
    }

    fn frames_batch(&self, episode: &Episode, episode_index: u64, first_index: u64, task_index: i64) -> Result<RecordBatch, DataError> {
        let states: Vec<&Vec<f32>> = episode.frames.iter().map(|f| &f.state).collect();
        let actions: Vec<&Vec<f32>> = episode.frames.iter().map(|f| &f.action).collect();
        data_batch(&self.features, &states, &actions, episode_index, first_index, task_index)
    }
}

/// One episode's rows of a data file.
pub(crate) fn data_batch(
    features: &DatasetFeatures,
    states: &[&Vec<f32>],
    actions: &[&Vec<f32>],
    episode_index: u64,
    first_index: u64,
    task_index: i64,
) -> Result<RecordBatch, DataError> {
    {
        let vector = |dims: usize, rows: &mut dyn Iterator<Item = &Vec<f32>>| -> ArrayRef {
            let mut builder =
                FixedSizeListBuilder::new(Float32Builder::new(), dims as i32).with_field(Field::new(ELEMENT, DataType::Float32, true));
            for row in rows {
                builder.values().append_slice(row);
                builder.append(true);
            }
            Arc::new(builder.finish())
        };
        let n = states.len();
        let fps = features.fps as f32;
        let columns: Vec<ArrayRef> = vec![
            vector(features.state_names.len(), &mut states.iter().copied()),
            vector(features.action_names.len(), &mut actions.iter().copied()),
            // Timestamps are frame_index / fps exactly, so they line up with the video frames.
            Arc::new(Float32Array::from((0..n).map(|i| i as f32 / fps).collect::<Vec<_>>())),
            Arc::new(Int64Array::from((0..n as i64).collect::<Vec<_>>())),
            Arc::new(Int64Array::from(vec![episode_index as i64; n])),
            Arc::new(Int64Array::from((0..n as i64).map(|i| first_index as i64 + i).collect::<Vec<_>>())),
            Arc::new(Int64Array::from(vec![task_index; n])),
        ];
        RecordBatch::try_new(features.data_schema(), columns).map_err(|error| DataError::Invalid(error.to_string()))
    }
}

impl LeRobotDataset {
    pub(crate) fn write_tasks(&self, path: &Path) -> Result<(), DataError> {
        // pandas metadata makes `task` the index, as lerobot reads it back.
        let pandas = json!({
            "index_columns": ["task"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
                {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}
            ],
            "creator": {"library": "seed2scale", "version": env!("CARGO_PKG_VERSION")},
            "pandas_version": "2.2.3"
        });
        let schema = Schema::new(vec![Field::new("task_index", DataType::Int64, true), Field::new("task", DataType::Utf8, true)])
            .with_metadata([("pandas".to_string(), pandas.to_string())].into_iter().collect::<std::collections::HashMap<String, String>>());
        let batch = RecordBatch::try_new(
            Arc::new(schema),
            vec![
                Arc::new(Int64Array::from((0..self.tasks.len() as i64).collect::<Vec<_>>())),
                Arc::new(StringArray::from(self.tasks.clone())),
            ],
        )
        .map_err(|error| DataError::Invalid(error.to_string()))?;
        table::write_parquet(path, &[batch])
    }

    /// Dataset-wide statistics (stats.json), aggregated from the episodes'.
    pub fn dataset_stats(&self) -> BTreeMap<String, FeatureStats> {
        let mut names: Vec<String> = self.episodes.iter().flat_map(|e| e.stats.keys().cloned()).collect();
        names.sort();
        names.dedup();
        names
            .into_iter()
            .filter_map(|name| {
                let parts: Vec<&FeatureStats> = self.episodes.iter().filter_map(|e| e.stats.get(&name)).collect();
                FeatureStats::aggregate(&parts).map(|stats| (name, stats))
            })
            .collect()
    }

    pub(crate) fn dataset_stats_json(&self) -> Value {
        Value::Object(self.dataset_stats().into_iter().map(|(name, stats)| (name, stats.to_json())).collect())
    }

    fn read_episode_meta(&self, exclude: &BTreeSet<PathBuf>) -> Result<Vec<EpisodeMeta>, DataError> {
        let mut files = Vec::new();
        let dir = self.root.join("meta/episodes");
        if dir.is_dir() {
            collect_files(&dir, "parquet", &mut files)?;
        }
        files.sort();
        files.retain(|path| path.strip_prefix(&self.root).is_ok_and(|relative| !exclude.contains(relative)));
        let mut episodes = Vec::new();
        for path in files {
            for batch in table::read_parquet(&path)? {
                episodes.extend(parse_episode_rows(&batch, &path, &self.features)?);
            }
        }
        episodes.sort_by_key(|e| e.episode_index);
        for (expected, episode) in episodes.iter().enumerate() {
            if episode.episode_index != expected as u64 {
                return Err(DataError::Corrupt {
                    path: dir,
                    message: format!("episode indices are not 0..N (found {} at position {expected})", episode.episode_index),
                });
            }
        }
        Ok(episodes)
    }

    /// Reads the frames of the episodes in one data file, keyed by episode index.
    pub fn read_data_file(&self, chunk: u64, file: u64) -> Result<BTreeMap<u64, EpisodeFrames>, DataError> {
        let path = self.data_path(chunk, file);
        let mut out: BTreeMap<u64, EpisodeFrames> = BTreeMap::new();
        for batch in table::read_parquet(&path)? {
            let to_f32 = |rows: Vec<Vec<f64>>| rows.into_iter().map(|r| r.into_iter().map(|v| v as f32).collect()).collect::<Vec<Vec<f32>>>();
            let state = to_f32(table::nested_f64_rows(&batch, "observation.state", &path)?);
            let action = to_f32(table::nested_f64_rows(&batch, "action", &path)?);
            let widths = (self.features.state_names.len(), self.features.action_names.len());
            if let Some(row) = (0..batch.num_rows()).find(|&r| (state[r].len(), action[r].len()) != widths) {
                return Err(DataError::Corrupt {
                    path: path.clone(),
                    message: format!("row {row} has state/action of {}/{} values, info.json says {}/{}", state[row].len(), action[row].len(), widths.0, widths.1),
                });
            }
            let timestamp = table::f64_values(&batch, "timestamp", &path)?;
            let frame_index = table::i64_values(&batch, "frame_index", &path)?;
            let episode_index = table::i64_values(&batch, "episode_index", &path)?;
            let task_index = table::i64_values(&batch, "task_index", &path)?;
            for row in 0..batch.num_rows() {
                let frames = out.entry(episode_index[row] as u64).or_insert_with(|| EpisodeFrames {
                    state: Vec::new(),
                    action: Vec::new(),
                    timestamp: Vec::new(),
                    frame_index: Vec::new(),
                    task_index: Vec::new(),
                });
                frames.state.push(state[row].clone());
                frames.action.push(action[row].clone());
                frames.timestamp.push(timestamp[row] as f32);
                frames.frame_index.push(frame_index[row]);
                frames.task_index.push(task_index[row]);
            }
        }
        Ok(out)
    }

    /// The frames (state, action, timestamps) of one episode.
    pub fn read_frames(&self, episode_index: u64) -> Result<EpisodeFrames, DataError> {
        let meta = self.episode(episode_index)?;
        let mut file = self.read_data_file(meta.data_chunk_index, meta.data_file_index)?;
        file.remove(&episode_index).ok_or_else(|| DataError::Corrupt {
            path: self.data_path(meta.data_chunk_index, meta.data_file_index),
            message: format!("no rows for episode {episode_index}"),
        })
    }

    pub fn episode(&self, episode_index: u64) -> Result<&EpisodeMeta, DataError> {
        self.episodes
            .get(episode_index as usize)
            .ok_or_else(|| DataError::Invalid(format!("{} has no episode {episode_index}", self.root.display())))
    }

    /// Reads one whole episode back, decoding its video frames when `with_images`.
    pub fn read_episode(&self, episode_index: u64, with_images: bool) -> Result<Episode, DataError> {
        let meta = self.episode(episode_index)?.clone();
        let frames = self.read_frames(episode_index)?;
        if frames.state.len() as u64 != meta.length {
            return Err(DataError::Corrupt {
                path: self.data_path(meta.data_chunk_index, meta.data_file_index),
                message: format!("episode {episode_index} has {} rows, its metadata says length {}", frames.state.len(), meta.length),
            });
        }
        let mut images: Vec<Vec<Image>> = Vec::new();
        if with_images {
            for (camera, location) in self.features.camera_keys().iter().zip(&meta.videos) {
                let path = self.video_path(camera, location.chunk_index, location.file_index);
                images.push(crate::video::decode_frames(
                    &path,
                    location.from_timestamp,
                    meta.length,
                    self.features.image_width,
                    self.features.image_height,
                )?);
            }
        }
        let episode_frames = (0..meta.length as usize)
            .map(|i| Frame {
                images: images.iter().map(|camera| camera[i].clone()).collect(),
                state: frames.state[i].clone(),
                action: frames.action[i].clone(),
                timestamp_secs: frames.timestamp[i],
            })
            .collect();
        let provenance = meta.provenance.clone().unwrap_or(Provenance {
            origin: Origin::Expert,
            iteration: None,
            rollout_seed: 0,
            start_xy_m: [f64::NAN, f64::NAN],
            verdict_score: None,
            verdict_admitted: None,
        });
        Ok(Episode {
            task: meta.tasks.first().cloned().unwrap_or_default(),
            instruction: meta.tasks.first().cloned().unwrap_or_default(),
            fps: self.info.fps,
            cameras: self.features.cameras.clone(),
            frames: episode_frames,
            provenance,
            outcome: meta.outcome.clone(),
        })
    }
}

/// Per-episode stats of every feature.
fn episode_stats(episode: &Episode, features: &DatasetFeatures, episode_index: u64, first_index: u64, task_index: i64) -> BTreeMap<String, FeatureStats> {
    let n = episode.len();
    let rows_of = |values: &mut dyn Iterator<Item = f64>| values.map(|v| vec![v]).collect::<Vec<_>>();
    let mut stats = BTreeMap::new();
    for (camera, key) in features.camera_keys().iter().enumerate() {
        stats.insert(key.clone(), FeatureStats::of_images(episode.frames.iter().map(|f| f.images[camera].rgb.as_slice())));
    }
    let to_f64 = |rows: &mut dyn Iterator<Item = &Vec<f32>>| rows.map(|r| r.iter().map(|&v| f64::from(v)).collect()).collect::<Vec<Vec<f64>>>();
    stats.insert("observation.state".into(), FeatureStats::of_rows(&to_f64(&mut episode.frames.iter().map(|f| &f.state))));
    stats.insert("action".into(), FeatureStats::of_rows(&to_f64(&mut episode.frames.iter().map(|f| &f.action))));
    let fps = f64::from(episode.fps);
    stats.insert("timestamp".into(), FeatureStats::of_rows(&rows_of(&mut (0..n).map(|i| f64::from(i as f32 / fps as f32)))));
    stats.insert("frame_index".into(), FeatureStats::of_rows(&rows_of(&mut (0..n).map(|i| i as f64))));
    stats.extend(placement_stats(n, episode_index, first_index, task_index));
    stats
}

/// Stats of the columns that depend on where an episode sits in its dataset.
pub(crate) fn placement_stats(n: usize, episode_index: u64, first_index: u64, task_index: i64) -> [(String, FeatureStats); 3] {
    let rows_of = |values: &mut dyn Iterator<Item = f64>| values.map(|v| vec![v]).collect::<Vec<_>>();
    [
        ("episode_index".into(), FeatureStats::of_rows(&rows_of(&mut (0..n).map(|_| episode_index as f64)))),
        ("index".into(), FeatureStats::of_rows(&rows_of(&mut (0..n).map(|i| (first_index + i as u64) as f64)))),
        ("task_index".into(), FeatureStats::of_rows(&rows_of(&mut (0..n).map(|_| task_index as f64)))),
    ]
}

/// The meta/episodes record batch for `metas`.
pub(crate) fn episodes_batch(metas: &[EpisodeMeta], features: &DatasetFeatures) -> Result<RecordBatch, DataError> {
    let mut fields: Vec<Field> = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    let mut push = |name: String, array: ArrayRef| {
        fields.push(Field::new(name, array.data_type().clone(), true));
        columns.push(array);
    };
    let ints = |f: &dyn Fn(&EpisodeMeta) -> u64| -> ArrayRef { Arc::new(Int64Array::from(metas.iter().map(|m| f(m) as i64).collect::<Vec<_>>())) };
    push("episode_index".into(), ints(&|m| m.episode_index));
    push("tasks".into(), table::list_str(&metas.iter().map(|m| m.tasks.clone()).collect::<Vec<_>>()));
    push("length".into(), ints(&|m| m.length));
    push("data/chunk_index".into(), ints(&|m| m.data_chunk_index));
    push("data/file_index".into(), ints(&|m| m.data_file_index));
    push("dataset_from_index".into(), ints(&|m| m.dataset_from_index));
    push("dataset_to_index".into(), ints(&|m| m.dataset_to_index));
    for (camera, key) in features.camera_keys().iter().enumerate() {
        push(format!("videos/{key}/chunk_index"), ints(&|m| m.videos[camera].chunk_index));
        push(format!("videos/{key}/file_index"), ints(&|m| m.videos[camera].file_index));
        let floats = |f: &dyn Fn(&VideoLocation) -> f64| -> ArrayRef {
            Arc::new(arrow_array::Float64Array::from(metas.iter().map(|m| f(&m.videos[camera])).collect::<Vec<_>>()))
        };
        push(format!("videos/{key}/from_timestamp"), floats(&|v| v.from_timestamp));
        push(format!("videos/{key}/to_timestamp"), floats(&|v| v.to_timestamp));
    }
    let mut stat_names: Vec<String> = features.camera_keys();
    stat_names.extend(["observation.state", "action", "timestamp"].map(String::from));
    stat_names.extend(INDEX_FEATURES.map(String::from));
    for name in &stat_names {
        let per_episode: Vec<&FeatureStats> = metas
            .iter()
            .map(|m| m.stats.get(name).ok_or_else(|| DataError::Invalid(format!("episode {} lacks stats of {name}", m.episode_index))))
            .collect::<Result<_, _>>()?;
        let image = per_episode[0].image;
        let values = |pick: &dyn Fn(&FeatureStats) -> Vec<f64>| -> ArrayRef {
            let rows: Vec<Vec<f64>> = per_episode.iter().map(|s| pick(s)).collect();
            if image { table::list3_f64(&rows) } else { table::list_f64(&rows) }
        };
        push(format!("stats/{name}/min"), values(&|s| s.min.clone()));
        push(format!("stats/{name}/max"), values(&|s| s.max.clone()));
        push(format!("stats/{name}/mean"), values(&|s| s.mean.clone()));
        push(format!("stats/{name}/std"), values(&|s| s.std.clone()));
        push(format!("stats/{name}/count"), table::list_i64(&per_episode.iter().map(|s| vec![s.count as i64]).collect::<Vec<_>>()));
        for (q, (key, _)) in QUANTILES.iter().enumerate() {
            push(format!("stats/{name}/{key}"), values(&|s| s.quantiles[q].clone()));
        }
    }
    push("meta/episodes/chunk_index".into(), ints(&|m| m.meta_chunk_index));
    push("meta/episodes/file_index".into(), ints(&|m| m.meta_file_index));
    // seed2scale's provenance and outcome columns; lerobot ignores columns it does not know.
    let provenance = |f: &dyn Fn(&Provenance) -> Option<f64>| table::opt_f64(&metas.iter().map(|m| m.provenance.as_ref().and_then(f)).collect::<Vec<_>>());
    push(
        "s2s/origin".into(),
        Arc::new(StringArray::from(metas.iter().map(|m| m.provenance.as_ref().map(|p| p.origin.as_str())).collect::<Vec<_>>())),
    );
    push("s2s/iteration".into(), table::opt_i64(&metas.iter().map(|m| m.provenance.as_ref().and_then(|p| p.iteration.map(i64::from))).collect::<Vec<_>>()));
    push(
        "s2s/rollout_seed".into(),
        Arc::new(StringArray::from(metas.iter().map(|m| m.provenance.as_ref().map(|p| p.rollout_seed.to_string())).collect::<Vec<_>>())),
    );
    push("s2s/start_x_m".into(), provenance(&|p| Some(p.start_xy_m[0])));
    push("s2s/start_y_m".into(), provenance(&|p| Some(p.start_xy_m[1])));
    push("s2s/verdict_score".into(), provenance(&|p| p.verdict_score.map(f64::from)));
    push("s2s/verdict_admitted".into(), table::opt_bool(&metas.iter().map(|m| m.provenance.as_ref().and_then(|p| p.verdict_admitted)).collect::<Vec<_>>()));
    let outcome = |f: &dyn Fn(&Outcome) -> Option<f64>| table::opt_f64(&metas.iter().map(|m| m.outcome.as_ref().and_then(f)).collect::<Vec<_>>());
    push("s2s/success".into(), table::opt_bool(&metas.iter().map(|m| m.outcome.as_ref().map(|o| o.success)).collect::<Vec<_>>()));
    push("s2s/dropped".into(), table::opt_bool(&metas.iter().map(|m| m.outcome.as_ref().map(|o| o.dropped)).collect::<Vec<_>>()));
    for axis in 0..3 {
        push(format!("s2s/final_object_pos_m/{axis}"), outcome(&|o| Some(o.final_object_pos_m[axis])));
        push(format!("s2s/target_pos_m/{axis}"), outcome(&|o| Some(o.target_pos_m[axis])));
    }
    push("s2s/table_contact_steps".into(), table::opt_i64(&metas.iter().map(|m| m.outcome.as_ref().map(|o| i64::from(o.table_contact_steps))).collect::<Vec<_>>()));
    push("s2s/success_step".into(), table::opt_i64(&metas.iter().map(|m| m.outcome.as_ref().and_then(|o| o.success_step.map(i64::from))).collect::<Vec<_>>()));
    RecordBatch::try_new(Arc::new(Schema::new(fields)), columns).map_err(|error| DataError::Invalid(error.to_string()))
}

fn parse_episode_rows(batch: &RecordBatch, path: &Path, features: &DatasetFeatures) -> Result<Vec<EpisodeMeta>, DataError> {
    // Indices and counts: non-negative and small enough that sums and file names cannot overflow.
    let ints = |name: &str| -> Result<Vec<i64>, DataError> {
        let values = table::i64_values(batch, name, path)?;
        if let Some(bad) = values.iter().find(|v| !(0..=1 << 40).contains(*v)) {
            return Err(DataError::Corrupt { path: path.to_path_buf(), message: format!("column '{name}' holds {bad}, not an index 0-2^40") });
        }
        Ok(values)
    };
    let episode_index = ints("episode_index")?;
    let tasks = table::str_list_rows(batch, "tasks", path)?;
    let length = ints("length")?;
    let data_chunk = ints("data/chunk_index")?;
    let data_file = ints("data/file_index")?;
    let from_index = ints("dataset_from_index")?;
    let to_index = ints("dataset_to_index")?;
    let meta_chunk = ints("meta/episodes/chunk_index")?;
    let meta_file = ints("meta/episodes/file_index")?;
    let mut videos_per_camera = Vec::new();
    for key in features.camera_keys() {
        videos_per_camera.push((
            ints(&format!("videos/{key}/chunk_index"))?,
            ints(&format!("videos/{key}/file_index"))?,
            table::f64_values(batch, &format!("videos/{key}/from_timestamp"), path)?,
            table::f64_values(batch, &format!("videos/{key}/to_timestamp"), path)?,
        ));
    }
    let mut stats_columns: BTreeMap<String, Vec<FeatureStats>> = BTreeMap::new();
    let feature_names: Vec<String> = batch
        .schema()
        .fields()
        .iter()
        .filter_map(|f| f.name().strip_prefix("stats/").and_then(|rest| rest.strip_suffix("/mean")).map(String::from))
        .collect();
    for name in feature_names {
        let read = |stat: &str| table::nested_f64_rows(batch, &format!("stats/{name}/{stat}"), path);
        let (min, max, mean, std, count) = (read("min")?, read("max")?, read("mean")?, read("std")?, read("count")?);
        let quantiles: Vec<Vec<Vec<f64>>> = QUANTILES.iter().map(|(key, _)| read(key)).collect::<Result<_, _>>()?;
        let image = features.camera_keys().contains(&name);
        let rows = (0..batch.num_rows())
            .map(|r| FeatureStats {
                min: min[r].clone(),
                max: max[r].clone(),
                mean: mean[r].clone(),
                std: std[r].clone(),
                count: count[r].first().copied().unwrap_or(0.0) as u64,
                quantiles: std::array::from_fn(|q| quantiles[q][r].clone()),
                image,
            })
            .collect();
        stats_columns.insert(name, rows);
    }
    let has_s2s = table::has_column(batch, "s2s/origin");
    let (origin, iteration, seed, start_x, start_y, score, admitted) = if has_s2s {
        (
            table::str_values(batch, "s2s/origin", path)?,
            table::opt_i64_values(batch, "s2s/iteration", path)?,
            table::str_values(batch, "s2s/rollout_seed", path)?,
            table::f64_values(batch, "s2s/start_x_m", path)?,
            table::f64_values(batch, "s2s/start_y_m", path)?,
            table::opt_f64_values(batch, "s2s/verdict_score", path)?,
            table::opt_bool_values(batch, "s2s/verdict_admitted", path)?,
        )
    } else {
        Default::default()
    };
    let (success, dropped, contacts, success_step) = if has_s2s {
        (
            table::opt_bool_values(batch, "s2s/success", path)?,
            table::opt_bool_values(batch, "s2s/dropped", path)?,
            table::opt_i64_values(batch, "s2s/table_contact_steps", path)?,
            table::opt_i64_values(batch, "s2s/success_step", path)?,
        )
    } else {
        Default::default()
    };
    let mut final_pos = Vec::new();
    let mut target_pos = Vec::new();
    if has_s2s {
        for axis in 0..3 {
            final_pos.push(table::f64_values(batch, &format!("s2s/final_object_pos_m/{axis}"), path)?);
            target_pos.push(table::f64_values(batch, &format!("s2s/target_pos_m/{axis}"), path)?);
        }
    }
    for (from, to) in videos_per_camera.iter().flat_map(|(_, _, from, to)| from.iter().zip(to)) {
        if !(from.is_finite() && to.is_finite() && *from >= 0.0 && to >= from) {
            return Err(DataError::Corrupt { path: path.to_path_buf(), message: format!("video timestamps {from}..{to} are not a span of time") });
        }
    }
    for r in 0..batch.num_rows() {
        if to_index[r] - from_index[r] != length[r] || length[r] == 0 {
            return Err(DataError::Corrupt {
                path: path.to_path_buf(),
                message: format!("episode {}: length {} does not match dataset_from_index..dataset_to_index {}..{}", episode_index[r], length[r], from_index[r], to_index[r]),
            });
        }
    }
    let mut metas = Vec::with_capacity(batch.num_rows());
    for r in 0..batch.num_rows() {
        let provenance = if has_s2s {
            origin[r].as_deref().and_then(Origin::parse).map(|origin| Provenance {
                origin,
                iteration: iteration[r].map(|i| i as u32),
                rollout_seed: seed[r].as_deref().and_then(|s| s.parse().ok()).unwrap_or(0),
                start_xy_m: [start_x[r], start_y[r]],
                verdict_score: score[r].map(|s| s as f32),
                verdict_admitted: admitted[r],
            })
        } else {
            None
        };
        let outcome = if has_s2s {
            success[r].map(|success| Outcome {
                success,
                final_object_pos_m: [final_pos[0][r], final_pos[1][r], final_pos[2][r]],
                target_pos_m: [target_pos[0][r], target_pos[1][r], target_pos[2][r]],
                dropped: dropped[r].unwrap_or(false),
                table_contact_steps: contacts[r].unwrap_or(0) as u32,
                success_step: success_step[r].map(|s| s as u32),
            })
        } else {
            None
        };
        metas.push(EpisodeMeta {
            episode_index: episode_index[r] as u64,
            tasks: tasks[r].clone(),
            length: length[r] as u64,
            data_chunk_index: data_chunk[r] as u64,
            data_file_index: data_file[r] as u64,
            dataset_from_index: from_index[r] as u64,
            dataset_to_index: to_index[r] as u64,
            videos: videos_per_camera
                .iter()
                .map(|(chunk, file, from, to)| VideoLocation {
                    chunk_index: chunk[r] as u64,
                    file_index: file[r] as u64,
                    from_timestamp: from[r],
                    to_timestamp: to[r],
                })
                .collect(),
            meta_chunk_index: meta_chunk[r] as u64,
            meta_file_index: meta_file[r] as u64,
            stats: stats_columns.iter().map(|(name, rows)| (name.clone(), rows[r].clone())).collect(),
            provenance,
            outcome,
        });
    }
    Ok(metas)
}

fn read_tasks(path: &Path) -> Result<Vec<String>, DataError> {
    if !path.is_file() {
        return Err(DataError::Corrupt { path: path.to_path_buf(), message: "missing".into() });
    }
    let mut tasks: Vec<(i64, String)> = Vec::new();
    for batch in table::read_parquet(path)? {
        let indices = table::i64_values(&batch, "task_index", path)?;
        let texts = table::str_values(&batch, "task", path)?;
        tasks.extend(indices.into_iter().zip(texts.into_iter().map(Option::unwrap_or_default)));
    }
    tasks.sort();
    for (expected, (index, _)) in tasks.iter().enumerate() {
        if *index != expected as i64 {
            return Err(DataError::Corrupt { path: path.to_path_buf(), message: "task indices are not 0..N".into() });
        }
    }
    Ok(tasks.into_iter().map(|(_, text)| text).collect())
}

/// Files of `extension` below `dir`; symbolic links to directories are not followed (a dataset
/// is read within its own directory, and a link loop must not hang the reader).
fn collect_files(dir: &Path, extension: &str, out: &mut Vec<PathBuf>) -> Result<(), DataError> {
    for entry in std::fs::read_dir(dir).map_err(DataError::io(dir))? {
        let entry = entry.map_err(DataError::io(dir))?;
        let path = entry.path();
        let file_type = entry.file_type().map_err(DataError::io(&path))?;
        if file_type.is_symlink() {
            continue;
        }
        if file_type.is_dir() {
            collect_files(&path, extension, out)?;
        } else if path.extension().is_some_and(|e| e == extension) {
            out.push(path);
        }
    }
    Ok(())
}

/// All files of `extension` under `dir`, sorted.
pub fn list_files(dir: &Path, extension: &str) -> Result<Vec<PathBuf>, DataError> {
    let mut files = Vec::new();
    if dir.is_dir() {
        collect_files(dir, extension, &mut files)?;
    }
    files.sort();
    Ok(files)
}

pub(crate) fn create_parent(path: &Path) -> Result<(), DataError> {
    let parent = path.parent().expect("dataset files have parents");
    std::fs::create_dir_all(parent).map_err(DataError::io(parent))
}

pub(crate) fn sync_file(path: &Path) -> Result<(), DataError> {
    std::fs::File::open(path).and_then(|f| f.sync_all()).map_err(DataError::io(path))
}

fn sync_dir(path: &Path) -> Result<(), DataError> {
    std::fs::File::open(path).and_then(|f| f.sync_all()).map_err(DataError::io(path))
}

pub(crate) fn rename_synced(from: &Path, to: &Path) -> Result<(), DataError> {
    sync_file(from)?;
    std::fs::rename(from, to).map_err(DataError::io(to))?;
    sync_dir(to.parent().expect("dataset files have parents"))
}

/// Reads `path`, refusing files larger than `limit` bytes (metadata files are small; a huge one
/// is not ours to load into memory).
pub(crate) fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>, DataError> {
    let meta = std::fs::metadata(path).map_err(DataError::io(path))?;
    if meta.len() > limit {
        return Err(DataError::Corrupt { path: path.to_path_buf(), message: format!("{} bytes, more than the {limit} a metadata file may have", meta.len()) });
    }
    std::fs::read(path).map_err(DataError::io(path))
}

/// Writes `bytes` to `path` atomically: a temporary file, fsync, rename, fsync the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    std::fs::write(&tmp, bytes).map_err(DataError::io(&tmp))?;
    rename_synced(&tmp, path)
}
