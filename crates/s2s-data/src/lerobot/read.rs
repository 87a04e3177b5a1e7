//! Reading frames and whole episodes back.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use super::{EpisodeMeta, LeRobotDataset};
use crate::table;
use crate::{DataError, Episode, Frame, Image, Origin, Provenance};

/// The per-frame arrays of one episode, read from its data file.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeFrames {
    pub state: Vec<Vec<f32>>,
    /// `s2s.environment_state` per frame (empty rows when the dataset has none).
    pub environment_state: Vec<Vec<f32>>,
    pub action: Vec<Vec<f32>>,
    pub timestamp: Vec<f32>,
    pub frame_index: Vec<i64>,
    /// The global `index` column (row of the dataset).
    pub index: Vec<i64>,
    pub task_index: Vec<i64>,
}

/// The last data file [`LeRobotDataset::read_frames`] parsed (data files are never rewritten
/// under the same name: an append that packs writes new ones).
#[derive(Debug, Default)]
pub(crate) struct DataFileMemo(Mutex<Option<((u64, u64), ParsedDataFile)>>);

/// A data file's frames, keyed by episode index.
type ParsedDataFile = Arc<BTreeMap<u64, EpisodeFrames>>;

impl LeRobotDataset {
    /// Reads the frames of the episodes in one data file, keyed by episode index.
    pub fn read_data_file(&self, chunk: u64, file: u64) -> Result<BTreeMap<u64, EpisodeFrames>, DataError> {
        let path = self.data_path(chunk, file);
        let mut out: BTreeMap<u64, EpisodeFrames> = BTreeMap::new();
        let mut rows_before = 0;
        for batch in table::read_parquet(&path)? {
            let to_f32 = |rows: Vec<Vec<f64>>| rows.into_iter().map(|r| r.into_iter().map(|v| v as f32).collect()).collect::<Vec<Vec<f32>>>();
            let state = to_f32(table::nested_f64_rows(&batch, "observation.state", &path)?);
            let action = to_f32(table::nested_f64_rows(&batch, "action", &path)?);
            let widths = (self.features.state_names.len(), self.features.action_names.len());
            if let Some(row) = (0..batch.num_rows()).find(|&r| (state[r].len(), action[r].len()) != widths) {
                return Err(DataError::Corrupt {
                    path: path.clone(),
                    message: format!(
                        "row {row} has state/action of {}/{} values, info.json says {}/{}",
                        state[row].len(),
                        action[row].len(),
                        widths.0,
                        widths.1
                    ),
                });
            }
            let environment_width = self.features.environment_state_names.len();
            let world_state = self.features.world_state.key();
            let environment = if environment_width > 0 {
                let rows = to_f32(table::nested_f64_rows(&batch, world_state, &path)?);
                if let Some(row) = rows.iter().position(|r| r.len() != environment_width) {
                    return Err(DataError::Corrupt {
                        path: path.clone(),
                        message: format!("row {row} has {} {world_state} values, info.json says {environment_width}", rows[row].len()),
                    });
                }
                rows
            } else {
                vec![Vec::new(); batch.num_rows()]
            };
            let timestamp = table::f64_values(&batch, "timestamp", &path)?;
            let frame_index = table::i64_values(&batch, "frame_index", &path)?;
            let episode_index = table::i64_values(&batch, "episode_index", &path)?;
            let task_index = table::i64_values(&batch, "task_index", &path)?;
            let index = table::i64_values(&batch, "index", &path)?;
            let bad_row =
                |row: usize, message: String| DataError::Corrupt { path: path.clone(), message: format!("row {}: {message}", rows_before + row) };
            for row in 0..batch.num_rows() {
                if episode_index[row] < 0 || frame_index[row] < 0 || task_index[row] < 0 {
                    return Err(bad_row(
                        row,
                        format!("negative index (episode {}, frame {}, task {})", episode_index[row], frame_index[row], task_index[row]),
                    ));
                }
                let values = [("observation.state", &state[row]), ("action", &action[row]), (world_state, &environment[row])];
                if let Some((name, _)) = values.iter().find(|(_, v)| v.iter().any(|x| !x.is_finite())) {
                    return Err(bad_row(row, format!("{name} holds a value that is not finite (NaN or infinite)")));
                }
                if !timestamp[row].is_finite() {
                    return Err(bad_row(row, format!("timestamp {} is not finite", timestamp[row])));
                }
            }
            for row in 0..batch.num_rows() {
                let frames = out.entry(episode_index[row] as u64).or_insert_with(|| EpisodeFrames {
                    state: Vec::new(),
                    environment_state: Vec::new(),
                    action: Vec::new(),
                    timestamp: Vec::new(),
                    frame_index: Vec::new(),
                    index: Vec::new(),
                    task_index: Vec::new(),
                });
                frames.state.push(state[row].clone());
                frames.environment_state.push(environment[row].clone());
                frames.action.push(action[row].clone());
                frames.timestamp.push(timestamp[row] as f32);
                frames.frame_index.push(frame_index[row]);
                frames.index.push(index[row]);
                frames.task_index.push(task_index[row]);
            }
            rows_before += batch.num_rows();
        }
        Ok(out)
    }

    /// The frames (state, action, timestamps) of one episode.
    pub fn read_frames(&self, episode_index: u64) -> Result<EpisodeFrames, DataError> {
        let meta = self.episode(episode_index)?;
        let key = (meta.data_chunk_index, meta.data_file_index);
        let mut memo = self.last_data_file.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let file = match memo.as_ref() {
            Some((seen, file)) if *seen == key => file.clone(),
            _ => {
                let file = Arc::new(self.read_data_file(key.0, key.1)?);
                *memo = Some((key, file.clone()));
                file
            }
        };
        file.get(&episode_index).cloned().ok_or_else(|| DataError::Corrupt {
            path: self.data_path(meta.data_chunk_index, meta.data_file_index),
            message: format!("no rows for episode {episode_index}"),
        })
    }

    pub fn episode(&self, episode_index: u64) -> Result<&EpisodeMeta, DataError> {
        self.episodes.get(episode_index as usize).ok_or_else(|| DataError::Invalid(format!("{} has no episode {episode_index}", self.root.display())))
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
                environment_state: frames.environment_state[i].clone(),
                action: frames.action[i].clone(),
                timestamp_secs: frames.timestamp[i],
            })
            .collect();
        let provenance = meta.provenance.clone().unwrap_or(Provenance {
            origin: Origin::Expert,
            iteration: None,
            rollout_index: 0,
            start_xy_m: [f64::NAN, f64::NAN],
            verdict_score: None,
            verdict_admitted: None,
            initial_state: None,
        });
        let instruction = meta.tasks.first().cloned().unwrap_or_default();
        Ok(Episode {
            // Datasets other writers made name no task: their instruction stands in for it.
            task: meta.task_name.clone().unwrap_or_else(|| instruction.clone()),
            instruction,
            fps: self.info.fps,
            cameras: self.features.cameras.clone(),
            frames: episode_frames,
            provenance,
            outcome: meta.outcome.clone(),
        })
    }
}
