//! `merge A B --out C`: the union of datasets with the same features, episodes and tasks
//! re-indexed, videos copied as they are (no re-encoding), statistics combined.

use std::collections::BTreeMap;
use std::path::Path;

use crate::lerobot::{DatasetFeatures, LeRobotDataset, data_batch, episodes_batch, placement_stats, rename_synced};
use crate::{DataError, table};

/// Writes the union of `sources` to `out` (which must not exist). Built in a temporary sibling
/// directory and renamed into place, so an interrupted merge leaves no partial `out`.
pub fn merge(sources: &[&Path], out: &Path) -> Result<LeRobotDataset, DataError> {
    if out.exists() {
        return Err(DataError::Invalid(format!("{} already exists; refusing to overwrite it", out.display())));
    }
    let datasets: Vec<LeRobotDataset> = sources.iter().map(|path| LeRobotDataset::open(path)).collect::<Result<_, _>>()?;
    let first = datasets.first().ok_or_else(|| DataError::Invalid("nothing to merge".into()))?;
    for (dataset, path) in datasets.iter().zip(sources).skip(1) {
        if dataset.features != first.features {
            return Err(DataError::Mismatch(format!(
                "{} has {}; {} has {}",
                path.display(),
                dataset.features.describe(),
                sources[0].display(),
                first.features.describe()
            )));
        }
    }
    let tmp = out.with_file_name(format!(".{}.merging-{}", out.file_name().and_then(|n| n.to_str()).unwrap_or("dataset"), std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(DataError::io(&tmp))?;
    }
    let built = (|| {
        let mut merged = LeRobotDataset::create(&tmp, first.features.clone())?;
        for source in &datasets {
            append_dataset(&mut merged, source)?;
        }
        merged.write_tasks(&tmp.join("meta/tasks.parquet"))?;
        crate::lerobot::write_atomic(
            &tmp.join("meta/stats.json"),
            &serde_json::to_vec_pretty(&merged.dataset_stats_json()).expect("stats serialise"),
        )?;
        merged.update_totals();
        crate::lerobot::write_atomic(&tmp.join("meta/info.json"), &serde_json::to_vec_pretty(&merged.info).expect("info serialises"))
    })();
    if let Err(error) = built {
        // Nothing of a failed merge is left behind (the sources were only read).
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(error);
    }
    rename_synced(&tmp, out)?;
    LeRobotDataset::open(out)
}

/// Copies every episode of `source` into `merged`'s files (the metadata totals are set after).
fn append_dataset(merged: &mut LeRobotDataset, source: &LeRobotDataset) -> Result<(), DataError> {
    let (mut data_counter, mut video_counters, meta_counter) = merged.next_counters();
    let episode_offset = merged.episodes.len() as u64;
    let frame_offset = merged.episodes.last().map_or(0, |e| e.dataset_to_index);
    let task_map: Vec<i64> = source
        .tasks
        .iter()
        .map(|task| match merged.tasks.iter().position(|t| t == task) {
            Some(i) => i as i64,
            None => {
                merged.tasks.push(task.clone());
                (merged.tasks.len() - 1) as i64
            }
        })
        .collect();
    let camera_keys: Vec<String> = source.features.cameras.iter().map(|c| DatasetFeatures::camera_key(c)).collect();
    let mut video_map: Vec<BTreeMap<(u64, u64), (u64, u64)>> = vec![BTreeMap::new(); camera_keys.len()];
    let mut data_map: BTreeMap<(u64, u64), (u64, u64)> = BTreeMap::new();
    let (meta_chunk, meta_file) = merged.chunk_file(meta_counter);
    let mut metas = Vec::new();
    for episode in &source.episodes {
        let data_key = (episode.data_chunk_index, episode.data_file_index);
        if let std::collections::btree_map::Entry::Vacant(e) = data_map.entry(data_key) {
            e.insert(merged.chunk_file(data_counter));
            data_counter += 1;
        }
        for (camera, location) in episode.videos.iter().enumerate() {
            let key = (location.chunk_index, location.file_index);
            if !video_map[camera].contains_key(&key) {
                let (chunk, file) = merged.chunk_file(video_counters[camera]);
                video_counters[camera] += 1;
                let from = source.video_path(&camera_keys[camera], key.0, key.1);
                let to = merged.video_path(&camera_keys[camera], chunk, file);
                crate::lerobot::create_parent(&to)?;
                // Copied as it is, so checked first: a readable MP4 holding the frames of every
                // episode the metadata places in it (a truncated or foreign file is refused).
                crate::fsutil::check_plain_file(&from)?;
                let probed = crate::video::probe(&from).map_err(|error| DataError::Corrupt { path: from.clone(), message: error.to_string() })?;
                let frames: u64 =
                    source.episodes.iter().filter(|e| (e.videos[camera].chunk_index, e.videos[camera].file_index) == key).map(|e| e.length).sum();
                if probed.frames != frames {
                    return Err(DataError::Corrupt { path: from, message: format!("{} frames, its episodes need {frames}", probed.frames) });
                }
                let (width, height) = (source.features.image_width, source.features.image_height);
                if (probed.width, probed.height) != (width, height) {
                    return Err(DataError::Corrupt {
                        path: from,
                        message: format!("{}x{} pictures, info.json says {width}x{height}", probed.width, probed.height),
                    });
                }
                crate::video::check_decodes(&from)?;
                // Each episode's span of the file: as long as its frames, and inside the file.
                let fps = f64::from(source.fps());
                for e in source.episodes.iter().filter(|e| (e.videos[camera].chunk_index, e.videos[camera].file_index) == key) {
                    let span = &e.videos[camera];
                    let beyond = probed.duration_secs.is_finite() && span.to_timestamp > probed.duration_secs + 1.0 / fps;
                    if (span.to_timestamp - span.from_timestamp - e.length as f64 / fps).abs() > 0.5 / fps || beyond {
                        return Err(DataError::Corrupt {
                            path: from,
                            message: format!(
                                "episode {} spans {}..{} s of it, not its {} frames at {fps} fps inside the file",
                                e.episode_index, span.from_timestamp, span.to_timestamp, e.length
                            ),
                        });
                    }
                }
                std::fs::copy(&from, &to).map_err(DataError::io(&from))?;
                video_map[camera].insert(key, (chunk, file));
            }
        }
    }
    // Rewrite each data file with the new indices.
    for (&(chunk, file), &(new_chunk, new_file)) in &data_map {
        let frames = source.read_data_file(chunk, file)?;
        check_rows_match_metadata(source, (chunk, file), &frames)?;
        let mut batches = Vec::new();
        for (episode_index, rows) in frames {
            let meta = source.episode(episode_index)?;
            let new_episode = episode_offset + episode_index;
            let new_from = frame_offset + meta.dataset_from_index;
            let task = rows.task_index.first().copied().unwrap_or(0);
            let new_task = task_map.get(task as usize).copied().ok_or_else(|| DataError::Corrupt {
                path: source.root.join("meta/tasks.parquet"),
                message: format!("task_index {task} of episode {episode_index} is not a task"),
            })?;
            let states: Vec<&Vec<f32>> = rows.state.iter().collect();
            let environment: Vec<&Vec<f32>> = rows.environment_state.iter().collect();
            let actions: Vec<&Vec<f32>> = rows.action.iter().collect();
            batches.push(data_batch(&merged.features, &states, &environment, &actions, new_episode, new_from, new_task)?);
            let mut new_meta = meta.clone();
            new_meta.episode_index = new_episode;
            new_meta.dataset_from_index = new_from;
            new_meta.dataset_to_index = new_from + meta.length;
            new_meta.data_chunk_index = new_chunk;
            new_meta.data_file_index = new_file;
            new_meta.meta_chunk_index = meta_chunk;
            new_meta.meta_file_index = meta_file;
            for (camera, location) in new_meta.videos.iter_mut().enumerate() {
                let (c, f) = video_map[camera][&(location.chunk_index, location.file_index)];
                location.chunk_index = c;
                location.file_index = f;
            }
            new_meta.stats.extend(placement_stats(meta.length as usize, new_episode, new_from, new_task));
            metas.push(new_meta);
        }
        let path = merged.data_path(new_chunk, new_file);
        crate::lerobot::create_parent(&path)?;
        table::write_parquet(&path, &batches)?;
    }
    metas.sort_by_key(|m| m.episode_index);
    let meta_path = merged.meta_path(meta_chunk, meta_file);
    crate::lerobot::create_parent(&meta_path)?;
    table::write_parquet(&meta_path, &[episodes_batch(&metas, &merged.features)?])?;
    merged.episodes.extend(metas);
    Ok(())
}

/// Checks that a data file holds rows for exactly the episodes the metadata places in it, each
/// as many as its length: a merge copies by the rows, and must not drop or add an episode.
fn check_rows_match_metadata(
    source: &LeRobotDataset,
    (chunk, file): (u64, u64),
    frames: &BTreeMap<u64, crate::lerobot::EpisodeFrames>,
) -> Result<(), DataError> {
    let corrupt = |message: String| DataError::Corrupt { path: source.data_path(chunk, file), message };
    let placed: Vec<_> = source.episodes.iter().filter(|e| (e.data_chunk_index, e.data_file_index) == (chunk, file)).collect();
    for meta in &placed {
        match frames.get(&meta.episode_index) {
            Some(rows) if rows.state.len() as u64 == meta.length => {}
            Some(rows) => {
                return Err(corrupt(format!(
                    "episode {} has {} rows, its metadata says length {}",
                    meta.episode_index,
                    rows.state.len(),
                    meta.length
                )));
            }
            None => return Err(corrupt(format!("no rows for episode {}, which the metadata places in this file", meta.episode_index))),
        }
    }
    if let Some(extra) = frames.keys().find(|index| !placed.iter().any(|meta| meta.episode_index == **index)) {
        return Err(corrupt(format!("rows of episode {extra}, which the metadata does not place in this file")));
    }
    Ok(())
}
