//! Appending episodes: new files first, the journal around them, info.json last.
//!
//! Episodes are packed the way lerobot packs its own: while the dataset's last data, episodes
//! and video files are under info.json's `data_files_size_in_mb` and `video_files_size_in_mb`,
//! an append writes them anew under the next names with the new episodes after their own (the
//! rows rebuilt, the videos joined by stream copy, so nothing is encoded twice), commits, and
//! then deletes the old ones. A crash at any point leaves a journal that `recover` finishes or
//! rolls back.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use arrow_array::builder::{FixedSizeListBuilder, Float32Builder};
use arrow_array::{ArrayRef, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field};
use serde_json::Value;

use super::episodes_table::{EpisodeMeta, VideoLocation, episodes_batch};
use super::{DatasetFeatures, LeRobotDataset};
use crate::fsutil::{create_parent, rename_synced, sync_dir, sync_file, write_atomic};
use crate::stats::FeatureStats;
use crate::table::{self, ELEMENT};
use crate::video::{PacketIndex, VideoEncoder};
use crate::{DataError, Episode};

impl LeRobotDataset {
    /// Appends `episodes`, crash-safely, packed into the last files while they are under the size
    /// limits (see the module docs); returns their episode indices.
    pub fn append(&mut self, episodes: &[Episode]) -> Result<Vec<u64>, DataError> {
        self.append_with_hook(episodes, &mut |_| {})
    }

    /// [`append`](Self::append) with a hook called between the steps (`"files"` after the new
    /// files, `"meta"` after tasks and stats, before the commit, `"commit"` after it, before the
    /// replaced files are deleted); tests use it to interrupt.
    pub fn append_with_hook(&mut self, episodes: &[Episode], hook: &mut dyn FnMut(&str)) -> Result<Vec<u64>, DataError> {
        for episode in episodes {
            self.features.check_episode(episode)?;
        }
        self.append_inner(episodes, None, hook)
    }

    /// Appends episodes whose pictures another dataset already holds: each `(index, episode)`
    /// takes its rows from `episode` and its videos from the first `episode.len()` frames of
    /// `source`'s episode `index`, copied without decoding or encoding them again (as the run
    /// admits a rollout into D, perhaps cut after its success). `episode` needs no images, and
    /// its rows must be that episode's (the caller's contract). The image statistics are those of
    /// the whole source episode, counted over the frames copied: an estimate of the prefix's,
    /// the way lerobot's own come from a sample of frames.
    ///
    /// Refused, with nothing written, where [`can_copy_from`](Self::can_copy_from) says no.
    pub fn append_copied(&mut self, source: &LeRobotDataset, episodes: &[(u64, Episode)]) -> Result<Vec<u64>, DataError> {
        self.try_append_copied(source, episodes)?.ok_or_else(|| {
            let listed: Vec<String> = episodes.iter().map(|(index, episode)| format!("episode {index} ({} frames)", episode.len())).collect();
            DataError::Mismatch(format!(
                "the pictures of {} of {} cannot be copied into {} without encoding them again",
                listed.join(", "),
                source.root.display(),
                self.root.display()
            ))
        })
    }

    /// [`append_copied`](Self::append_copied), or `None` (nothing written) where the pictures
    /// cannot be copied, for a caller that then decodes and encodes them instead.
    pub fn try_append_copied(&mut self, source: &LeRobotDataset, episodes: &[(u64, Episode)]) -> Result<Option<Vec<u64>>, DataError> {
        for (_, episode) in episodes {
            self.features.check_rows(episode)?;
        }
        let picks: Vec<(u64, u64)> = episodes.iter().map(|(index, episode)| (*index, episode.len() as u64)).collect();
        let Some(packets) = self.copy_plan(source, &picks)? else { return Ok(None) };
        let metas = picks.iter().map(|(index, _)| source.episode(*index).cloned()).collect::<Result<Vec<_>, _>>()?;
        let rows: Vec<Episode> = episodes.iter().map(|(_, episode)| episode.clone()).collect();
        self.append_inner(&rows, Some(Copies { source, episodes: metas, packets }), &mut |_| {}).map(Some)
    }

    /// Whether the first `frames` frames of each `(index, frames)` of `source`'s episodes can go
    /// into this dataset by stream copy: the same cameras, image size, fps and codec, and videos
    /// that start each episode at a keyframe (as this library writes them since it forces one
    /// there).
    pub fn can_copy_from(&self, source: &LeRobotDataset, picks: &[(u64, u64)]) -> Result<bool, DataError> {
        Ok(self.copy_plan(source, picks)?.is_some())
    }

    /// The packets of every source video the picks are in, when they can all be copied.
    fn copy_plan(&self, source: &LeRobotDataset, picks: &[(u64, u64)]) -> Result<Option<BTreeMap<PathBuf, PacketIndex>>, DataError> {
        let (ours, theirs) = (&self.features, &source.features);
        let codec = |dataset: &LeRobotDataset, key: &String| dataset.info.features.get(key).map(|f| f["info"]["video.codec"].clone());
        let same = ours.cameras == theirs.cameras
            && (ours.image_width, ours.image_height, ours.fps) == (theirs.image_width, theirs.image_height, theirs.fps)
            && ours.camera_keys().iter().all(|key| codec(self, key).is_some_and(|c| c == "h264") && codec(source, key) == codec(self, key));
        if !same {
            return Ok(None);
        }
        let mut packets: BTreeMap<PathBuf, PacketIndex> = BTreeMap::new();
        for &(index, frames) in picks {
            let meta = source.episode(index)?;
            if frames == 0 || frames > meta.length {
                return Ok(None);
            }
            for (key, video) in theirs.camera_keys().iter().zip(&meta.videos) {
                let path = source.video_path(key, video.chunk_index, video.file_index);
                if !packets.contains_key(&path) {
                    let read = PacketIndex::of(&path, source.info.fps)?;
                    packets.insert(path.clone(), read);
                }
                if !packets[&path].can_copy(frame_offset(video.from_timestamp, source.info.fps), frames) {
                    return Ok(None);
                }
            }
        }
        Ok(Some(packets))
    }

    fn append_inner(&mut self, episodes: &[Episode], copies: Option<Copies>, hook: &mut dyn FnMut(&str)) -> Result<Vec<u64>, DataError> {
        if episodes.is_empty() {
            return Ok(Vec::new());
        }
        // Checked again at the write: a link made since the open must not be written through.
        crate::fsutil::refuse_links_below(&self.root)?;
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
        // Pack into the last files while they are under info.json's size limits (as lerobot
        // does): they are written anew, with the new episodes after their own, under the new
        // names, and deleted once the append has committed.
        let tail = self.packable_tail();
        let replaced: Vec<PathBuf> = tail.as_ref().map(|t| t.files(self)).unwrap_or_default();
        let relative = |paths: &[PathBuf]| paths.iter().map(|p| p.strip_prefix(&self.root).unwrap_or(p).to_path_buf()).collect::<Vec<_>>();

        // Journal first: from here on, a crash leaves something `recover` can undo.
        crate::journal::begin(&self.root, relative(&new_files), relative(&replaced), self.info.total_episodes + episodes.len() as u64)?;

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
        let mut metas = Vec::with_capacity(episodes.len());
        let mut batches = Vec::with_capacity(episodes.len());
        // The tail's episodes move to the new files: same rows, new file indices.
        let mut kept_metas: Vec<EpisodeMeta> = Vec::new();
        if let Some(tail) = &tail {
            let mut frames = self.read_data_file(tail.data.0, tail.data.1)?;
            for meta in &self.episodes[tail.episodes.clone()] {
                let rows = frames.remove(&meta.episode_index).ok_or_else(|| DataError::Corrupt {
                    path: self.data_path(tail.data.0, tail.data.1),
                    message: format!("no rows for episode {}", meta.episode_index),
                })?;
                let states: Vec<&Vec<f32>> = rows.state.iter().collect();
                let environment: Vec<&Vec<f32>> = rows.environment_state.iter().collect();
                let actions: Vec<&Vec<f32>> = rows.action.iter().collect();
                let task_index = rows.task_index.first().copied().unwrap_or(0);
                batches.push(data_batch(&self.features, &states, &environment, &actions, meta.episode_index, meta.dataset_from_index, task_index)?);
                let mut moved = meta.clone();
                (moved.data_chunk_index, moved.data_file_index) = (data_chunk, data_file);
                (moved.meta_chunk_index, moved.meta_file_index) = (meta_chunk, meta_file);
                for (video, (chunk, file)) in moved.videos.iter_mut().zip(&video_locations) {
                    (video.chunk_index, video.file_index) = (*chunk, *file);
                }
                kept_metas.push(moved);
            }
        }
        let mut video_offsets_secs: Vec<f64> = match &tail {
            Some(tail) => tail.video_end_secs.clone(),
            None => vec![0.0; camera_keys.len()],
        };
        let fps = f64::from(self.info.fps);
        for (offset, episode) in episodes.iter().enumerate() {
            let next_episode = self.info.total_episodes + offset as u64;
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
                stats: episode_stats(episode, copies.as_ref().map(|c| &c.episodes[offset]), &self.features, (next_episode, next_index, task_index)),
                provenance: Some(episode.provenance.clone()),
                task_name: Some(episode.task.clone()),
                outcome: episode.outcome.clone(),
            });
            next_index += length;
        }

        let journal_dir = self.root.join(crate::journal::JOURNAL_DIR);
        // One camera's video file: its new episodes encoded (or copied), joined to the tail's.
        let write_camera = |camera: usize, path: &PathBuf| -> Result<(), DataError> {
            create_parent(path)?;
            // Packing: the new episodes are encoded on their own, then joined to the tail's
            // video by stream copy (nothing already encoded is encoded again).
            // packable_tail checked that the old file holds the tail's frames.
            let mut parts: Vec<(PathBuf, u64)> = match &tail {
                Some(tail) => vec![(
                    self.video_path(&camera_keys[camera], tail.videos[camera].0, tail.videos[camera].1),
                    self.episodes[tail.episodes.clone()].iter().map(|e| e.length).sum(),
                )],
                None => Vec::new(),
            };
            match &copies {
                None => {
                    let target = if tail.is_some() { journal_dir.join(format!("segment-{camera}.mp4")) } else { path.clone() };
                    // A keyframe at every episode's start, so that its frames can be copied out.
                    let starts: Vec<u64> = metas.iter().scan(0, |at, meta| Some(std::mem::replace(at, *at + meta.length))).collect();
                    let (width, height) = (self.features.image_width, self.features.image_height);
                    let mut encoder = VideoEncoder::create_with_keyframes(&target, width, height, self.info.fps, &starts)?;
                    for episode in episodes {
                        for frame in &episode.frames {
                            encoder.push(&frame.images[camera])?;
                        }
                    }
                    encoder.finish()?;
                    parts.push((target, metas.iter().map(|e| e.length).sum()));
                }
                Some(copies) => {
                    // One stream copy per run of episodes that follow each other in one source file.
                    let key = &camera_keys[camera];
                    let mut runs: Vec<(PathBuf, Vec<(u64, u64)>)> = Vec::new();
                    for (from, episode) in copies.episodes.iter().zip(episodes) {
                        let video = &from.videos[camera];
                        let source = copies.source.video_path(key, video.chunk_index, video.file_index);
                        let range = (frame_offset(video.from_timestamp, self.info.fps), episode.len() as u64);
                        match runs.last_mut() {
                            Some((file, ranges)) if *file == source && ranges.last().is_some_and(|(a, n)| a + n <= range.0) => ranges.push(range),
                            _ => runs.push((source, vec![range])),
                        }
                    }
                    let direct = tail.is_none() && runs.len() == 1;
                    for (i, (source, ranges)) in runs.iter().enumerate() {
                        let part = if direct { path.clone() } else { journal_dir.join(format!("copy-{camera}-{i}.mp4")) };
                        crate::video::copy_frames(&copies.packets[source], ranges, self.info.fps, &part)?;
                        parts.push((part, ranges.iter().map(|(_, n)| n).sum()));
                    }
                }
            }
            if parts.len() > 1 || parts[0].0 != *path {
                let list = journal_dir.join(format!("segment-{camera}.txt"));
                let parts: Vec<(&std::path::Path, u64)> = parts.iter().map(|(p, n)| (p.as_path(), *n)).collect();
                crate::video::concat_copy(&parts, self.info.fps, path, &list)?;
            }
            sync_file(path)
        };
        // The cameras' files at the same time: each is its own ffmpeg processes (one encoder
        // keeps about one core busy at these frame sizes), and each file's bytes are what a
        // camera written alone gives.
        for_each_camera(&video_paths, write_camera)?;
        create_parent(&data_path)?;
        table::write_parquet(&data_path, &batches)?;
        create_parent(&meta_path)?;
        let all_metas: Vec<EpisodeMeta> = kept_metas.iter().cloned().chain(metas.iter().cloned()).collect();
        table::write_parquet(&meta_path, &[episodes_batch(&all_metas, &self.features)?])?;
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
            episodes: match &tail {
                Some(tail) => self.episodes[..tail.episodes.start].iter().cloned().chain(kept_metas).chain(metas).collect(),
                None => self.episodes.iter().cloned().chain(metas).collect(),
            },
            last_data_file: Default::default(),
        };
        next.update_totals();
        let tasks_tmp = self.root.join("meta/tasks.parquet.tmp");
        next.write_tasks(&tasks_tmp)?;
        rename_synced(&tasks_tmp, &self.root.join("meta/tasks.parquet"))?;
        write_atomic(&self.root.join("meta/stats.json"), &serde_json::to_vec_pretty(&next.dataset_stats_json()).expect("stats serialise"))?;
        hook("meta");
        write_atomic(&self.root.join("meta/info.json"), &serde_json::to_vec_pretty(&next.info).expect("info serialises"))?;
        hook("commit");
        for path in &replaced {
            std::fs::remove_file(path).map_err(DataError::io(path))?;
        }
        for path in &replaced {
            if let Some(parent) = path.parent() {
                sync_dir(parent)?;
            }
        }
        crate::journal::end(&self.root)?;
        let indices = (self.info.total_episodes..next.info.total_episodes).collect();
        *self = next;
        Ok(indices)
    }

    /// The episodes of the last episodes file, when an append may pack into their files: they
    /// alone use the last data, episodes and video files, the videos are this library's H.264,
    /// and every file is under info.json's size limit. Otherwise an append starts new files.
    fn packable_tail(&self) -> Option<Tail> {
        let last = self.episodes.last()?;
        let start = self
            .episodes
            .iter()
            .rposition(|e| (e.meta_chunk_index, e.meta_file_index) != (last.meta_chunk_index, last.meta_file_index))
            .map_or(0, |i| i + 1);
        let tail = &self.episodes[start..];
        let data = (last.data_chunk_index, last.data_file_index);
        let videos: Vec<(u64, u64)> = last.videos.iter().map(|v| (v.chunk_index, v.file_index)).collect();
        let same_files = |e: &EpisodeMeta| {
            (e.data_chunk_index, e.data_file_index) == data && e.videos.iter().map(|v| (v.chunk_index, v.file_index)).eq(videos.iter().copied())
        };
        let elsewhere = |e: &EpisodeMeta| {
            (e.data_chunk_index, e.data_file_index) == data || e.videos.iter().zip(&videos).any(|(v, w)| (v.chunk_index, v.file_index) == *w)
        };
        if !tail.iter().all(same_files) || self.episodes[..start].iter().any(elsewhere) {
            return None;
        }
        let ours = self.features.camera_keys().iter().all(|key| self.info.features.get(key).is_some_and(|f| f["info"]["video.codec"] == "h264"));
        let mib = |path: PathBuf| std::fs::metadata(path).map(|m| m.len() as f64 / (1024.0 * 1024.0)).ok();
        let under = |path: PathBuf, limit: u64| mib(path).is_some_and(|size| size < limit as f64);
        if !ours
            || !under(self.data_path(data.0, data.1), self.info.data_files_size_in_mb)
            || !under(self.meta_path(last.meta_chunk_index, last.meta_file_index), self.info.data_files_size_in_mb)
            || !self
                .features
                .camera_keys()
                .iter()
                .zip(&videos)
                .all(|(key, (chunk, file))| under(self.video_path(key, *chunk, *file), self.info.video_files_size_in_mb))
        {
            return None;
        }
        // The new episodes start where the tail's end, so each video must hold exactly the tail's
        // frames, each at its timestamp (a file with more, an unreadable one, or one whose frames
        // an older build's joins moved off their timestamps, is not packed into).
        let frames: u64 = tail.iter().map(|e| e.length).sum();
        let keys = self.features.camera_keys();
        let holds_tail = |camera: usize, &(chunk, file): &(u64, u64)| {
            let path = self.video_path(keys.get(camera).ok_or(())?, chunk, file);
            crate::video::holds_frames_in_place(&path, frames, self.info.fps).unwrap_or(false).then_some(()).ok_or(())
        };
        if for_each_camera(&videos, holds_tail).is_err() {
            return None;
        }
        // Where each tail video ends: the new episodes start there.
        let video_end_secs = (0..videos.len()).map(|c| tail.iter().map(|e| e.videos[c].to_timestamp).fold(0.0, f64::max)).collect();
        Some(Tail { episodes: start..self.episodes.len(), data, meta: (last.meta_chunk_index, last.meta_file_index), videos, video_end_secs })
    }

    /// Puts every frame of every video back at its timestamp ([`crate::video::retime`]): for a
    /// dataset an older build packed, whose joins moved frames off them. Rewrites only the files
    /// that need it, each replaced atomically once checked; returns them. Open the dataset with
    /// [`LeRobotDataset::open`] first (which refuses one with an interrupted append).
    pub fn retime_videos(&self) -> Result<Vec<PathBuf>, DataError> {
        let mut files = std::collections::BTreeSet::new();
        for episode in &self.episodes {
            for (key, video) in self.features.camera_keys().iter().zip(&episode.videos) {
                files.insert(self.video_path(key, video.chunk_index, video.file_index));
            }
        }
        let mut retimed = Vec::new();
        for path in files {
            if crate::video::retime(&path, self.info.fps)? {
                retimed.push(path);
            }
        }
        Ok(retimed)
    }

    fn frames_batch(&self, episode: &Episode, episode_index: u64, first_index: u64, task_index: i64) -> Result<RecordBatch, DataError> {
        let states: Vec<&Vec<f32>> = episode.frames.iter().map(|f| &f.state).collect();
        let environment: Vec<&Vec<f32>> = episode.frames.iter().map(|f| &f.environment_state).collect();
        let actions: Vec<&Vec<f32>> = episode.frames.iter().map(|f| &f.action).collect();
        data_batch(&self.features, &states, &environment, &actions, episode_index, first_index, task_index)
    }
}

/// The episodes of another dataset whose frames an append copies ([`LeRobotDataset::append_copied`]).
struct Copies<'a> {
    source: &'a LeRobotDataset,
    episodes: Vec<EpisodeMeta>,
    /// The packets of every source video, read once.
    packets: BTreeMap<PathBuf, PacketIndex>,
}

/// `work` for every camera's item at once, a thread each (cameras are few); the first camera's
/// error in camera order when any fails.
fn for_each_camera<T: Sync, E: Send>(items: &[T], work: impl Fn(usize, &T) -> Result<(), E> + Sync) -> Result<(), E> {
    if items.len() <= 1 {
        return items.iter().enumerate().try_for_each(|(camera, item)| work(camera, item));
    }
    let work = &work;
    std::thread::scope(|scope| {
        let running: Vec<_> = items.iter().enumerate().map(|(camera, item)| scope.spawn(move || work(camera, item))).collect();
        let results: Vec<Result<(), E>> =
            running.into_iter().map(|thread| thread.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))).collect();
        results.into_iter().collect()
    })
}

/// The index of the frame at `secs` into a video at `fps`.
fn frame_offset(secs: f64, fps: u32) -> u64 {
    (secs * f64::from(fps)).round().max(0.0) as u64
}

/// The last episodes of a dataset and the files only they use, which an append packs into.
struct Tail {
    episodes: std::ops::Range<usize>,
    data: (u64, u64),
    meta: (u64, u64),
    videos: Vec<(u64, u64)>,
    video_end_secs: Vec<f64>,
}

impl Tail {
    /// The files an append that packs replaces.
    fn files(&self, dataset: &LeRobotDataset) -> Vec<PathBuf> {
        let mut files = vec![dataset.data_path(self.data.0, self.data.1), dataset.meta_path(self.meta.0, self.meta.1)];
        files.extend(dataset.features.camera_keys().iter().zip(&self.videos).map(|(key, (chunk, file))| dataset.video_path(key, *chunk, *file)));
        files
    }
}

/// One episode's rows of a data file.
pub(crate) fn data_batch(
    features: &DatasetFeatures,
    states: &[&Vec<f32>],
    environment_states: &[&Vec<f32>],
    actions: &[&Vec<f32>],
    episode_index: u64,
    first_index: u64,
    task_index: i64,
) -> Result<RecordBatch, DataError> {
    {
        let vector = |dims: usize, rows: &mut dyn Iterator<Item = &Vec<f32>>| -> ArrayRef {
            let mut builder = FixedSizeListBuilder::new(Float32Builder::new(), dims as i32).with_field(Field::new(ELEMENT, DataType::Float32, true));
            for row in rows {
                builder.values().append_slice(row);
                builder.append(true);
            }
            Arc::new(builder.finish())
        };
        let n = states.len();
        let fps = features.fps as f32;
        let mut columns: Vec<ArrayRef> = vec![vector(features.state_names.len(), &mut states.iter().copied())];
        if !features.environment_state_names.is_empty() {
            columns.push(vector(features.environment_state_names.len(), &mut environment_states.iter().copied()));
        }
        columns.extend([
            vector(features.action_names.len(), &mut actions.iter().copied()),
            // Timestamps are frame_index / fps exactly, so they line up with the video frames.
            Arc::new(Float32Array::from((0..n).map(|i| i as f32 / fps).collect::<Vec<_>>())),
            Arc::new(Int64Array::from((0..n as i64).collect::<Vec<_>>())),
            Arc::new(Int64Array::from(vec![episode_index as i64; n])),
            Arc::new(Int64Array::from((0..n as i64).map(|i| first_index as i64 + i).collect::<Vec<_>>())),
            Arc::new(Int64Array::from(vec![task_index; n])) as ArrayRef,
        ]);
        RecordBatch::try_new(features.data_schema(), columns).map_err(|error| DataError::Invalid(error.to_string()))
    }
}

impl LeRobotDataset {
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
}

/// Per-episode stats of every feature. The images' come from the episode's own frames, or for
/// an episode whose pictures were copied (`copied_from`), from the source episode's statistics,
/// counted over the episode's frames.
fn episode_stats(
    episode: &Episode,
    copied_from: Option<&EpisodeMeta>,
    features: &DatasetFeatures,
    placement: (u64, u64, i64),
) -> BTreeMap<String, FeatureStats> {
    let (episode_index, first_index, task_index) = placement;
    let mut stats = rows_stats(episode, features, episode_index, first_index, task_index);
    for (camera, key) in features.camera_keys().iter().enumerate() {
        let images = match copied_from {
            None => Some(FeatureStats::of_images(episode.frames.iter().map(|f| f.images[camera].rgb.as_slice()))),
            Some(source) => source.stats.get(key).map(|images| FeatureStats { count: episode.len() as u64, ..images.clone() }),
        };
        if let Some(images) = images {
            stats.insert(key.clone(), images);
        }
    }
    stats
}

/// Per-episode stats of every feature but the images.
fn rows_stats(
    episode: &Episode,
    features: &DatasetFeatures,
    episode_index: u64,
    first_index: u64,
    task_index: i64,
) -> BTreeMap<String, FeatureStats> {
    let n = episode.len();
    let rows_of = |values: &mut dyn Iterator<Item = f64>| values.map(|v| vec![v]).collect::<Vec<_>>();
    let mut stats = BTreeMap::new();
    let to_f64 = |rows: &mut dyn Iterator<Item = &Vec<f32>>| rows.map(|r| r.iter().map(|&v| f64::from(v)).collect()).collect::<Vec<Vec<f64>>>();
    stats.insert("observation.state".into(), FeatureStats::of_rows(&to_f64(&mut episode.frames.iter().map(|f| &f.state))));
    stats.insert("action".into(), FeatureStats::of_rows(&to_f64(&mut episode.frames.iter().map(|f| &f.action))));
    if !features.environment_state_names.is_empty() {
        stats.insert(features.world_state.key().into(), FeatureStats::of_rows(&to_f64(&mut episode.frames.iter().map(|f| &f.environment_state))));
    }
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
