//! The meta/episodes table: one row per episode (where its frames and videos are, its
//! statistics, and seed2scale's `s2s/` provenance and outcome columns).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, Int64Array, RecordBatch, StringArray};
use arrow_schema::{Field, Schema};

use super::features::INDEX_FEATURES;
use super::{DatasetFeatures, LeRobotDataset};
use crate::fsutil::collect_files;
use crate::stats::{FeatureStats, QUANTILES};
use crate::table;
use crate::{DataError, Origin, Outcome, Provenance};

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
    /// The task's name (`s2s/task`, e.g. `cylinder-to-box`); `tasks` holds its instruction.
    pub task_name: Option<String>,
    pub outcome: Option<Outcome>,
}

impl LeRobotDataset {
    pub(crate) fn read_episode_meta(&self, exclude: &BTreeSet<PathBuf>) -> Result<Vec<EpisodeMeta>, DataError> {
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
    stat_names.push("observation.state".into());
    if !features.environment_state_names.is_empty() {
        stat_names.push(features.world_state.key().into());
    }
    stat_names.extend(["action", "timestamp"].map(String::from));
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
    let provenance =
        |f: &dyn Fn(&Provenance) -> Option<f64>| table::opt_f64(&metas.iter().map(|m| m.provenance.as_ref().and_then(f)).collect::<Vec<_>>());
    push(
        "s2s/origin".into(),
        Arc::new(StringArray::from(metas.iter().map(|m| m.provenance.as_ref().map(|p| p.origin.as_str())).collect::<Vec<_>>())),
    );
    push(
        "s2s/iteration".into(),
        table::opt_i64(&metas.iter().map(|m| m.provenance.as_ref().and_then(|p| p.iteration.map(i64::from))).collect::<Vec<_>>()),
    );
    push("s2s/task".into(), Arc::new(StringArray::from(metas.iter().map(|m| m.task_name.clone()).collect::<Vec<_>>())));
    push(
        "s2s/rollout_index".into(),
        table::opt_i64(&metas.iter().map(|m| m.provenance.as_ref().map(|p| p.rollout_index as i64)).collect::<Vec<_>>()),
    );
    // The simulator's state at the start (empty lists when not recorded).
    let initial = |pick: &dyn Fn(&crate::InitialState) -> Vec<f64>| {
        table::list_f64(
            &metas.iter().map(|m| m.provenance.as_ref().and_then(|p| p.initial_state.as_ref()).map(pick).unwrap_or_default()).collect::<Vec<_>>(),
        )
    };
    push("s2s/initial_qpos".into(), initial(&|s| s.qpos.clone()));
    push("s2s/initial_qvel".into(), initial(&|s| s.qvel.clone()));
    push("s2s/start_x_m".into(), provenance(&|p| Some(p.start_xy_m[0])));
    push("s2s/start_y_m".into(), provenance(&|p| Some(p.start_xy_m[1])));
    push("s2s/verdict_score".into(), provenance(&|p| p.verdict_score.map(f64::from)));
    push(
        "s2s/verdict_admitted".into(),
        table::opt_bool(&metas.iter().map(|m| m.provenance.as_ref().and_then(|p| p.verdict_admitted)).collect::<Vec<_>>()),
    );
    let outcome = |f: &dyn Fn(&Outcome) -> Option<f64>| table::opt_f64(&metas.iter().map(|m| m.outcome.as_ref().and_then(f)).collect::<Vec<_>>());
    push("s2s/success".into(), table::opt_bool(&metas.iter().map(|m| m.outcome.as_ref().map(|o| o.success)).collect::<Vec<_>>()));
    push("s2s/dropped".into(), table::opt_bool(&metas.iter().map(|m| m.outcome.as_ref().map(|o| o.dropped)).collect::<Vec<_>>()));
    for axis in 0..3 {
        push(format!("s2s/final_object_pos_m/{axis}"), outcome(&|o| Some(o.final_object_pos_m[axis])));
        push(format!("s2s/target_pos_m/{axis}"), outcome(&|o| Some(o.target_pos_m[axis])));
    }
    push(
        "s2s/table_contact_steps".into(),
        table::opt_i64(&metas.iter().map(|m| m.outcome.as_ref().map(|o| i64::from(o.table_contact_steps))).collect::<Vec<_>>()),
    );
    push(
        "s2s/success_step".into(),
        table::opt_i64(&metas.iter().map(|m| m.outcome.as_ref().and_then(|o| o.success_step.map(i64::from))).collect::<Vec<_>>()),
    );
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
            rollout_indices(batch, path)?,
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
    let task_names = if table::has_column(batch, "s2s/task") { table::str_values(batch, "s2s/task", path)? } else { vec![None; batch.num_rows()] };
    let initial_states = initial_states(batch, path)?;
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
                message: format!(
                    "episode {}: length {} does not match dataset_from_index..dataset_to_index {}..{}",
                    episode_index[r], length[r], from_index[r], to_index[r]
                ),
            });
        }
    }
    if has_s2s {
        let mut reals = vec!["s2s/start_x_m".to_string(), "s2s/start_y_m".into(), "s2s/verdict_score".into()];
        for axis in 0..3 {
            reals.extend([format!("s2s/final_object_pos_m/{axis}"), format!("s2s/target_pos_m/{axis}")]);
        }
        check_engine_columns(
            batch,
            path,
            &episode_index,
            &[("iteration", &iteration), ("table_contact_steps", &contacts), ("success_step", &success_step)],
            &reals,
        )?;
    }
    let mut metas = Vec::with_capacity(batch.num_rows());
    for r in 0..batch.num_rows() {
        let provenance = if has_s2s {
            origin[r].as_deref().and_then(Origin::parse).map(|origin| Provenance {
                origin,
                iteration: iteration[r].map(|i| i as u32),
                rollout_index: seed[r],
                start_xy_m: [start_x[r], start_y[r]],
                verdict_score: score[r].map(|s| s as f32),
                verdict_admitted: admitted[r],
                initial_state: initial_states[r].clone(),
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
            task_name: task_names[r].clone(),
            outcome,
        });
    }
    Ok(metas)
}

/// The engine's own columns (`s2s/...`): counts and steps within 0..2^32 (they are kept as u32),
/// positions and scores finite.
fn check_engine_columns(
    batch: &RecordBatch,
    path: &Path,
    episode_index: &[i64],
    counts: &[(&str, &Vec<Option<i64>>)],
    reals: &[String],
) -> Result<(), DataError> {
    let corrupt = |message: String| DataError::Corrupt { path: path.to_path_buf(), message };
    for (name, values) in counts {
        if let Some((row, value)) = values.iter().enumerate().find_map(|(r, v)| v.filter(|v| !(0..=i64::from(u32::MAX)).contains(v)).map(|v| (r, v)))
        {
            let episode = episode_index.get(row).copied().unwrap_or(-1);
            return Err(corrupt(format!("episode {episode}: s2s/{name} is {value}, not a count 0-{}", u32::MAX)));
        }
    }
    for name in reals {
        // Null where an episode has no provenance or outcome; a value present must be finite.
        if let Some(value) = table::opt_f64_values(batch, name, path)?.into_iter().flatten().find(|v| !v.is_finite()) {
            return Err(corrupt(format!("{name} holds {value}, not a finite number")));
        }
    }
    Ok(())
}

/// `s2s/rollout_index`, or in datasets written before it was named so, `s2s/rollout_seed` (which
/// held the same index as text).
fn rollout_indices(batch: &RecordBatch, path: &Path) -> Result<Vec<u64>, DataError> {
    let values: Vec<Option<i64>> = if table::has_column(batch, "s2s/rollout_index") {
        table::opt_i64_values(batch, "s2s/rollout_index", path)?
    } else if table::has_column(batch, "s2s/rollout_seed") {
        table::str_values(batch, "s2s/rollout_seed", path)?.into_iter().map(|s| s.and_then(|s| s.parse().ok())).collect()
    } else {
        vec![None; batch.num_rows()]
    };
    values
        .into_iter()
        .map(|v| match v {
            Some(v) if !(0..=1 << 40).contains(&v) => {
                Err(DataError::Corrupt { path: path.to_path_buf(), message: format!("s2s/rollout_index {v} is not an index 0-2^40") })
            }
            v => Ok(v.unwrap_or(0) as u64),
        })
        .collect()
}

/// Largest simulator state a dataset may record (values of qpos or qvel).
const MAX_STATE_VALUES: usize = 100_000;

/// `s2s/initial_qpos` and `s2s/initial_qvel`: finite, of plausible size; none when both are empty
/// or the columns are absent.
fn initial_states(batch: &RecordBatch, path: &Path) -> Result<Vec<Option<crate::InitialState>>, DataError> {
    if !table::has_column(batch, "s2s/initial_qpos") {
        return Ok(vec![None; batch.num_rows()]);
    }
    let qpos = table::nested_f64_rows(batch, "s2s/initial_qpos", path)?;
    let qvel = table::nested_f64_rows(batch, "s2s/initial_qvel", path)?;
    qpos.into_iter()
        .zip(qvel)
        .enumerate()
        .map(|(row, (qpos, qvel))| {
            if qpos.is_empty() && qvel.is_empty() {
                return Ok(None);
            }
            if qpos.len() > MAX_STATE_VALUES || qvel.len() > MAX_STATE_VALUES || qpos.iter().chain(&qvel).any(|v| !v.is_finite()) {
                return Err(DataError::Corrupt {
                    path: path.to_path_buf(),
                    message: format!("row {row}: s2s/initial_qpos or s2s/initial_qvel is not a finite state of at most {MAX_STATE_VALUES} values"),
                });
            }
            Ok(Some(crate::InitialState { qpos, qvel }))
        })
        .collect()
}
