//! End-to-end validation of a dataset on disk: metadata against data rows, indices, timestamps,
//! video frame counts, each video frame at its timestamp, and statistics.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::DataError;
use crate::lerobot::{DatasetFeatures, LeRobotDataset, TIMESTAMP_TOLERANCE_SECS};
use crate::video::{FRAME_TIME_TOLERANCE_SECS, first_frame_off_time, probe};

/// What `check` found: counts, and every problem (empty when the dataset is sound).
#[derive(Debug, Clone, serde::Serialize)]
pub struct CheckReport {
    pub episodes: u64,
    pub frames: u64,
    pub data_files: usize,
    pub video_files: usize,
    pub problems: Vec<String>,
}

impl CheckReport {
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }
}

/// Opens and validates the dataset at `root`. Errors opening it are returned as errors; every
/// inconsistency found after that is listed in the report.
pub fn check(root: &Path) -> Result<CheckReport, DataError> {
    let dataset = LeRobotDataset::open(root)?;
    let mut problems = Vec::new();
    let episodes = dataset.episodes();
    let fps = f64::from(dataset.fps());

    // Episode rows: contiguous global indices, lengths, tasks.
    let mut expected_from = 0;
    for episode in episodes {
        let label = format!("meta/episodes: episode {}", episode.episode_index);
        if episode.dataset_from_index != expected_from {
            problems.push(format!("{label}: dataset_from_index {} != {expected_from}", episode.dataset_from_index));
        }
        if episode.dataset_to_index.checked_sub(episode.dataset_from_index) != Some(episode.length) {
            problems.push(format!("{label}: index range does not match length {}", episode.length));
        }
        expected_from = episode.dataset_to_index;
        for task in &episode.tasks {
            if !dataset.tasks().contains(task) {
                problems.push(format!("{label}: task '{task}' is not in meta/tasks.parquet"));
            }
        }
    }
    if expected_from != dataset.total_frames() {
        problems.push(format!("episodes cover {expected_from} frames, info.json says {}", dataset.total_frames()));
    }

    // Data files: every row where its episode says, indices and timestamps consistent.
    let mut by_data_file: BTreeMap<(u64, u64), Vec<u64>> = BTreeMap::new();
    for episode in episodes {
        by_data_file.entry((episode.data_chunk_index, episode.data_file_index)).or_default().push(episode.episode_index);
    }
    let data_files = by_data_file.len();
    let on_disk = crate::lerobot::list_files(&root.join("data"), "parquet")?;
    if on_disk.len() != data_files {
        problems.push(format!("{} data files on disk, episodes refer to {data_files}", on_disk.len()));
    }
    for ((chunk, file), episode_indices) in &by_data_file {
        let frames = match dataset.read_data_file(*chunk, *file) {
            Ok(frames) => frames,
            Err(error) => {
                problems.push(error.to_string());
                continue;
            }
        };
        let found: BTreeSet<u64> = frames.keys().copied().collect();
        let expected: BTreeSet<u64> = episode_indices.iter().copied().collect();
        if found != expected {
            problems.push(format!("data file chunk {chunk} file {file} holds episodes {found:?}, metadata says {expected:?}"));
        }
        for index in episode_indices {
            let Some(episode_frames) = frames.get(index) else { continue };
            let meta = &episodes[*index as usize];
            let label = format!("data/chunk-{chunk:03}/file-{file:03}.parquet: episode {index}");
            if episode_frames.state.len() as u64 != meta.length {
                problems.push(format!("{label}: {} data rows, length {}", episode_frames.state.len(), meta.length));
            }
            if let Some((row, index)) =
                episode_frames.index.iter().enumerate().find(|(row, index)| **index != (meta.dataset_from_index + *row as u64) as i64)
            {
                problems
                    .push(format!("{label}: index {index} at frame {row}, dataset_from_index + frame is {}", meta.dataset_from_index + row as u64));
            }
            for (row, (&frame_index, &timestamp)) in episode_frames.frame_index.iter().zip(&episode_frames.timestamp).enumerate() {
                if frame_index != row as i64 {
                    problems.push(format!("{label}: frame_index {frame_index} at row {row}"));
                    break;
                }
                if (f64::from(timestamp) - row as f64 / fps).abs() > TIMESTAMP_TOLERANCE_SECS {
                    problems.push(format!("{label}: timestamp {timestamp} at frame {row} is not frame_index / fps"));
                    break;
                }
            }
            let task_indices: BTreeSet<i64> = episode_frames.task_index.iter().copied().collect();
            if task_indices.iter().any(|&t| t < 0 || t as usize >= dataset.tasks().len()) {
                problems.push(format!("{label}: task_index {task_indices:?} outside 0..{}", dataset.tasks().len()));
            }
        }
    }

    // Videos: frame counts per file equal the frames of the episodes in it; spans match lengths.
    let mut video_files = 0;
    for (camera, name) in dataset.features().cameras.iter().enumerate() {
        let key = DatasetFeatures::camera_key(name);
        let mut by_file: BTreeMap<(u64, u64), u64> = BTreeMap::new();
        for episode in episodes {
            let location = &episode.videos[camera];
            // Episodes of one file follow each other in it: each starts where the frames of the
            // ones before it in that file end.
            let before = by_file.get(&(location.chunk_index, location.file_index)).copied().unwrap_or(0);
            if (location.from_timestamp - before as f64 / fps).abs() > FRAME_TIME_TOLERANCE_SECS {
                problems.push(format!(
                    "meta/episodes: episode {} camera {name}: video starts at {:.4} s, the episodes before it in its file end at {:.4} s",
                    episode.episode_index,
                    location.from_timestamp,
                    before as f64 / fps
                ));
            }
            *by_file.entry((location.chunk_index, location.file_index)).or_default() += episode.length;
            let span = location.to_timestamp - location.from_timestamp;
            if (span - episode.length as f64 / fps).abs() > 1e-6 {
                problems.push(format!(
                    "meta/episodes: episode {} camera {name}: video span {span:.4} s for {} frames",
                    episode.episode_index, episode.length
                ));
            }
        }
        for ((chunk, file), expected_frames) in by_file {
            video_files += 1;
            let path = dataset.video_path(&key, chunk, file);
            match probe(&path) {
                Ok(video) => {
                    if video.frames != expected_frames {
                        problems.push(format!("{}: {} frames, episodes need {expected_frames}", path.display(), video.frames));
                    }
                    match first_frame_off_time(&path, dataset.fps(), FRAME_TIME_TOLERANCE_SECS) {
                        Ok(Some(off)) => problems.push(format!("{}: {off}", path.display())),
                        Ok(None) => {}
                        Err(error) => problems.push(error.to_string()),
                    }
                    let features = dataset.features();
                    if (video.width, video.height) != (features.image_width, features.image_height) {
                        problems.push(format!(
                            "{}: {}x{} video, info.json declares {}x{}",
                            path.display(),
                            video.width,
                            video.height,
                            features.image_width,
                            features.image_height
                        ));
                    }
                    if let Err(error) = crate::video::check_decodes(&path) {
                        problems.push(error.to_string());
                    }
                }
                Err(error) => problems.push(error.to_string()),
            }
        }
    }

    // Stats: present for every feature, counts adding up.
    let stats_path = root.join("meta/stats.json");
    match crate::fsutil::read_limited(&stats_path, 64 << 20).map(|bytes| serde_json::from_slice::<serde_json::Value>(&bytes)) {
        Ok(Ok(stats)) => {
            if !episodes.is_empty() {
                let mut names: Vec<String> = dataset.features().cameras.iter().map(|c| DatasetFeatures::camera_key(c)).collect();
                names.extend(["observation.state", "action", "timestamp", "frame_index", "episode_index", "index", "task_index"].map(String::from));
                if !dataset.features().environment_state_names.is_empty() {
                    names.push(dataset.features().world_state.key().into());
                }
                for name in names {
                    match stats[&name]["count"][0].as_u64() {
                        Some(count) if count == dataset.total_frames() => {}
                        Some(count) => problems.push(format!("stats.json: {name} count {count}, dataset has {} frames", dataset.total_frames())),
                        None => problems.push(format!("stats.json: no stats for {name}")),
                    }
                    let dims = match name.as_str() {
                        "observation.state" => Some(dataset.features().state_names.len()),
                        "action" => Some(dataset.features().action_names.len()),
                        n if n == dataset.features().world_state.key() => Some(dataset.features().environment_state_names.len()),
                        _ => None,
                    };
                    problems.extend(stats_problems(&name, &stats[&name], dims));
                }
            }
        }
        Ok(Err(error)) => problems.push(format!("{}: not JSON ({error})", stats_path.display())),
        Err(error) => problems.push(error.to_string()),
    }

    Ok(CheckReport { episodes: episodes.len() as u64, frames: dataset.total_frames(), data_files, video_files, problems })
}

/// What is wrong with one feature's entry of stats.json: `mean`, `std`, `min` and `max` of
/// `dims` values each (when the feature is a vector of known width), finite, `std` never
/// negative, and zero only where the feature does not vary (`min == max`).
fn stats_problems(name: &str, entry: &serde_json::Value, dims: Option<usize>) -> Vec<String> {
    fn flat(value: &serde_json::Value, out: &mut Vec<Option<f64>>) {
        match value {
            serde_json::Value::Array(items) => items.iter().for_each(|item| flat(item, out)),
            other => out.push(other.as_f64()),
        }
    }
    let mut problems = Vec::new();
    let mut columns = Vec::new();
    for key in ["mean", "std", "min", "max"] {
        let mut values = Vec::new();
        flat(&entry[key], &mut values);
        if values.iter().any(|v| !v.is_some_and(f64::is_finite)) || values.is_empty() {
            problems.push(format!("stats.json: {name} {key} is missing or holds a value that is not a finite number"));
            return problems;
        }
        if let Some(dims) = dims
            && values.len() != dims
        {
            problems.push(format!("stats.json: {name} {key} has {} values, the feature {dims}", values.len()));
            return problems;
        }
        columns.push(values.into_iter().flatten().collect::<Vec<f64>>());
    }
    let [_, std, min, max] = [&columns[0], &columns[1], &columns[2], &columns[3]];
    if std.len() != min.len() || min.len() != max.len() {
        problems.push(format!("stats.json: {name} mean, std, min and max differ in length"));
        return problems;
    }
    for (i, ((&std, &min), &max)) in std.iter().zip(min).zip(max).enumerate() {
        if std < 0.0 || (std == 0.0 && max > min) || min > max {
            problems.push(format!("stats.json: {name} value {i}: std {std} with min {min} and max {max} is impossible"));
            break;
        }
    }
    problems
}
