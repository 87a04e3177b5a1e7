//! The shape of a dataset's frames: info.json's `features` and the Arrow schema of data files.

use std::path::Path;
use std::sync::Arc;

use arrow_schema::{DataType, Field, Schema};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::table::ELEMENT;
use crate::{DataError, Episode};

use super::CHUNKS_SIZE;

pub(crate) const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub(crate) const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

/// The scalar per-frame columns every lerobot dataset has.
pub(crate) const INDEX_FEATURES: [&str; 4] = ["frame_index", "episode_index", "index", "task_index"];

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
    /// Names of the world state the simulator knows (object and tool poses, the target),
    /// stored under [`DatasetFeatures::world_state`]'s key; empty when the dataset has none.
    pub environment_state_names: Vec<String>,
    /// Under which name the world state is stored.
    pub world_state: WorldStateKey,
}

/// Where our datasets keep the world state: beside the observations, under a name lerobot does
/// not hand its policies (it takes every `observation.*` feature as an input), so that a policy
/// trained on our data the ordinary way sees only what a robot sees.
pub const ENVIRONMENT_STATE: &str = "s2s.environment_state";

/// LeRobot's name for non-image state that is not the robot's own: a policy lerobot trains
/// takes it as an input. Datasets an older build wrote keep the world state there, and so do
/// privileged ones (`s2s data world-state --as observation`).
pub const OBSERVATION_ENVIRONMENT_STATE: &str = "observation.environment_state";

/// Under which of its two names a dataset stores the world state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WorldStateKey {
    /// [`ENVIRONMENT_STATE`]: not an observation, so no policy lerobot trains reads it.
    #[default]
    Hidden,
    /// [`OBSERVATION_ENVIRONMENT_STATE`]: an input of the policies lerobot trains (privileged).
    Observation,
}

impl WorldStateKey {
    /// The feature's name.
    pub fn key(self) -> &'static str {
        match self {
            WorldStateKey::Hidden => ENVIRONMENT_STATE,
            WorldStateKey::Observation => OBSERVATION_ENVIRONMENT_STATE,
        }
    }

    /// `hidden` or `observation`.
    pub fn name(self) -> &'static str {
        match self {
            WorldStateKey::Hidden => "hidden",
            WorldStateKey::Observation => "observation",
        }
    }
}

impl DatasetFeatures {
    /// One line: cameras, image size, state and action widths, rate.
    pub fn describe(&self) -> String {
        format!(
            "cameras [{}] at {}x{}, state/action {}/{}, environment state {}, {} fps",
            self.cameras.join(", "),
            self.image_width,
            self.image_height,
            self.state_names.len(),
            self.action_names.len(),
            self.environment_state_names.len(),
            self.fps
        )
    }

    pub fn camera_key(camera: &str) -> String {
        format!("observation.images.{camera}")
    }

    pub(crate) fn camera_keys(&self) -> Vec<String> {
        self.cameras.iter().map(|camera| Self::camera_key(camera)).collect()
    }

    /// The `features` object of info.json.
    pub(crate) fn to_json(&self) -> Map<String, Value> {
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
        if !self.environment_state_names.is_empty() {
            features.insert(
                self.world_state.key().into(),
                json!({"dtype": "float32", "shape": [self.environment_state_names.len()], "names": self.environment_state_names}),
            );
        }
        features.insert("action".into(), json!({"dtype": "float32", "shape": [self.action_names.len()], "names": self.action_names}));
        features.insert("timestamp".into(), json!({"dtype": "float32", "shape": [1], "names": null}));
        for name in INDEX_FEATURES {
            features.insert(name.into(), json!({"dtype": "int64", "shape": [1], "names": null}));
        }
        features
    }

    pub(crate) fn from_info(info: &Info, path: &Path) -> Result<DatasetFeatures, DataError> {
        let corrupt = |message: String| DataError::Corrupt { path: path.to_path_buf(), message };
        let mut cameras = Vec::new();
        let mut size: Option<(u32, u32)> = None;
        for (key, feature) in &info.features {
            if feature["dtype"] == "video" || feature["dtype"] == "image" {
                // The key names a directory under videos/: it must stay one plain path component.
                let name = key.strip_prefix("observation.images.").unwrap_or(key);
                let plain = |s: &str| !s.is_empty() && !s.starts_with('.') && s.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
                if !plain(key) || !plain(name) {
                    return Err(corrupt(format!(
                        "camera feature '{}' is not a plain name (letters, digits, '.', '_', '-')",
                        key.chars().take(80).collect::<String>()
                    )));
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
                    return Err(corrupt(format!(
                        "camera '{key}' is {height}x{width}, another camera a different size; cameras of different sizes are not supported"
                    )));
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
            .ok_or_else(|| corrupt(format!("features.{key}.shape {} is not [n] with n 1-{MAX_VECTOR_DIMS}", feature["shape"])))?
                as usize;
            let given: Option<Vec<String>> = feature["names"]
                .as_array()
                .filter(|names| names.len() == dims)
                .and_then(|names| names.iter().map(|n| n.as_str().map(str::to_string)).collect());
            Ok(given.unwrap_or_else(|| (0..dims).map(|i| format!("{key}_{i}")).collect()))
        };
        let world_state = match (info.features.contains_key(ENVIRONMENT_STATE), info.features.contains_key(OBSERVATION_ENVIRONMENT_STATE)) {
            (true, true) => {
                return Err(corrupt(format!("features hold both {ENVIRONMENT_STATE} and {OBSERVATION_ENVIRONMENT_STATE}: one world state")));
            }
            (false, true) => WorldStateKey::Observation,
            _ => WorldStateKey::Hidden,
        };
        Ok(DatasetFeatures {
            fps: info.fps,
            robot_type: info.robot_type.clone().unwrap_or_default(),
            cameras,
            image_height: height,
            image_width: width,
            state_names: names("observation.state")?,
            action_names: names("action")?,
            environment_state_names: if info.features.contains_key(world_state.key()) { names(world_state.key())? } else { Vec::new() },
            world_state,
        })
    }

    /// The arrow schema of the data files, with the `huggingface` metadata datasets writes.
    pub(crate) fn data_schema(&self) -> Arc<Schema> {
        let vector = |dims: usize| DataType::FixedSizeList(Arc::new(Field::new(ELEMENT, DataType::Float32, true)), dims as i32);
        let mut fields = vec![Field::new("observation.state", vector(self.state_names.len()), true)];
        if !self.environment_state_names.is_empty() {
            fields.push(Field::new(self.world_state.key(), vector(self.environment_state_names.len()), true));
        }
        fields.extend([
            Field::new("action", vector(self.action_names.len()), true),
            Field::new("timestamp", DataType::Float32, true),
            Field::new("frame_index", DataType::Int64, true),
            Field::new("episode_index", DataType::Int64, true),
            Field::new("index", DataType::Int64, true),
            Field::new("task_index", DataType::Int64, true),
        ]);
        let value = |dtype: &str| json!({"dtype": dtype, "_type": "Value"});
        let list = |dims: usize| json!({"feature": value("float32"), "length": dims, "_type": "List"});
        let mut hf = json!({"info": {"features": {
            "observation.state": list(self.state_names.len()),
            "action": list(self.action_names.len()),
            "timestamp": value("float32"),
            "frame_index": value("int64"),
            "episode_index": value("int64"),
            "index": value("int64"),
            "task_index": value("int64"),
        }}});
        if !self.environment_state_names.is_empty() {
            hf["info"]["features"][self.world_state.key()] = list(self.environment_state_names.len());
        }
        let metadata: std::collections::HashMap<String, String> = [("huggingface".to_string(), hf.to_string())].into_iter().collect();
        Arc::new(Schema::new(fields).with_metadata(metadata))
    }

    /// An episode's fps, cameras and rows fit the dataset (its images are not looked at).
    pub(crate) fn check_rows(&self, episode: &Episode) -> Result<(), DataError> {
        let mismatch = |what: String| DataError::Mismatch(format!("episode of task '{}' {what}", episode.task));
        if !self.image_width.is_multiple_of(2) || !self.image_height.is_multiple_of(2) {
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
            if frame.environment_state.len() != self.environment_state_names.len() {
                return Err(mismatch(format!(
                    "has an environment state of {} values, the dataset {} ({})",
                    frame.environment_state.len(),
                    self.environment_state_names.len(),
                    self.world_state.key()
                )));
            }
        }
        Ok(())
    }

    /// [`check_rows`](Self::check_rows), and one image per camera of the dataset's size in
    /// every frame.
    pub(crate) fn check_episode(&self, episode: &Episode) -> Result<(), DataError> {
        self.check_rows(episode)?;
        for frame in &episode.frames {
            if frame.images.len() != self.cameras.len()
                || frame.images.iter().any(|image| image.width != self.image_width || image.height != self.image_height)
            {
                return Err(DataError::Mismatch(format!(
                    "episode of task '{}' has images that are not {} x {}x{}",
                    episode.task,
                    self.cameras.len(),
                    self.image_width,
                    self.image_height
                )));
            }
        }
        Ok(())
    }
}

/// meta/info.json. Unknown keys (from other writers) are kept as they were.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Info {
    pub(crate) codebase_version: String,
    pub(crate) fps: u32,
    pub(crate) features: Map<String, Value>,
    pub(crate) total_episodes: u64,
    pub(crate) total_frames: u64,
    pub(crate) total_tasks: u64,
    #[serde(default = "default_chunks_size")]
    pub(crate) chunks_size: u64,
    #[serde(default = "default_data_mb")]
    pub(crate) data_files_size_in_mb: u64,
    #[serde(default = "default_video_mb")]
    pub(crate) video_files_size_in_mb: u64,
    pub(crate) data_path: String,
    pub(crate) video_path: Option<String>,
    pub(crate) robot_type: Option<String>,
    pub(crate) splits: Map<String, Value>,
    #[serde(flatten)]
    pub(crate) other: Map<String, Value>,
}

/// Largest image side, feature width and rate a dataset may declare.
pub const MAX_IMAGE_SIDE: u64 = 4096;
pub const MAX_VECTOR_DIMS: u64 = 4096;
pub const MAX_FPS: u32 = 1000;

impl Info {
    /// Rejects values that would divide by zero, overflow or make no sense, naming the key.
    pub(crate) fn validate(&self, path: &Path) -> Result<(), DataError> {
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

pub(crate) fn default_chunks_size() -> u64 {
    CHUNKS_SIZE
}
pub(crate) fn default_data_mb() -> u64 {
    100
}
pub(crate) fn default_video_mb() -> u64 {
    200
}
