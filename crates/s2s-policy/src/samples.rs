//! Training data in memory: episodes decoded from LeRobot datasets, normalisation statistics,
//! and (frame, chunk) samples with ACT-style padding at episode ends.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use s2s_data::{DatasetFeatures, EpisodeMeta, LeRobotDataset};

use crate::PolicyError;

/// One episode ready for training: images per frame and camera, states, actions.
#[derive(Debug, Clone)]
pub struct TrainingEpisode {
    pub instruction: String,
    /// `[frame][camera]` RGB bytes, HWC.
    pub images: Vec<Vec<Vec<u8>>>,
    pub states: Vec<Vec<f32>>,
    pub actions: Vec<Vec<f32>>,
}

/// Mean and standard deviation per dimension (std floored so constant dims stay finite).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    const MIN_STD: f32 = 1e-2;

    pub fn fit<'a>(rows: impl Iterator<Item = &'a Vec<f32>>) -> Normalizer {
        let rows: Vec<&Vec<f32>> = rows.collect();
        let dims = rows.first().map_or(0, |r| r.len());
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0.0f64; dims];
        for row in &rows {
            for (m, &v) in mean.iter_mut().zip(row.iter()) {
                *m += f64::from(v) / n;
            }
        }
        let mut var = vec![0.0f64; dims];
        for row in &rows {
            for d in 0..dims {
                var[d] += (f64::from(row[d]) - mean[d]).powi(2) / n;
            }
        }
        Normalizer { mean: mean.iter().map(|&m| m as f32).collect(), std: var.iter().map(|&v| (v.sqrt() as f32).max(Self::MIN_STD)).collect() }
    }

    pub fn normalize(&self, row: &[f32]) -> Vec<f32> {
        row.iter().zip(&self.mean).zip(&self.std).map(|((v, m), s)| (v - m) / s).collect()
    }

    pub fn denormalize(&self, row: &[f32]) -> Vec<f32> {
        row.iter().zip(&self.mean).zip(&self.std).map(|((v, m), s)| v * s + m).collect()
    }
}

impl TrainingEpisode {
    /// Bytes of decoded images it holds.
    pub fn image_bytes(&self) -> usize {
        self.images.iter().flatten().map(Vec::len).sum()
    }
}

/// What identifies an episode's content in its dataset: length, first frame index, tasks.
type Fingerprint = (u64, u64, Vec<String>);

/// Episodes decoded by earlier loads, kept so that a loop training on a growing dataset decodes
/// each episode's videos once (RUN_DIR/dataset only ever gains episodes). An entry is used only
/// while the episode still has the length, first frame index and task it had when decoded.
#[derive(Debug, Default)]
pub struct EpisodeCache {
    entries: BTreeMap<(PathBuf, u64), (Fingerprint, Arc<TrainingEpisode>)>,
    decoded: usize,
}

impl EpisodeCache {
    /// Episodes held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Bytes of decoded images held.
    pub fn image_bytes(&self) -> usize {
        self.entries.values().map(|(_, episode)| episode.image_bytes()).sum()
    }

    /// Episodes decoded (not found in the cache) since it was made.
    pub fn decoded(&self) -> usize {
        self.decoded
    }

    fn get_or_decode(&mut self, root: &Path, dataset: &LeRobotDataset, meta: &EpisodeMeta) -> Result<Arc<TrainingEpisode>, PolicyError> {
        let key = (root.to_path_buf(), meta.episode_index);
        let fingerprint = (meta.length, meta.dataset_from_index, meta.tasks.clone());
        if let Some((seen, episode)) = self.entries.get(&key)
            && *seen == fingerprint
        {
            return Ok(episode.clone());
        }
        let episode = Arc::new(decode(dataset, meta)?);
        self.decoded += 1;
        self.entries.insert(key, (fingerprint, episode.clone()));
        Ok(episode)
    }
}

fn decode(dataset: &LeRobotDataset, meta: &EpisodeMeta) -> Result<TrainingEpisode, PolicyError> {
    let episode = dataset.read_episode(meta.episode_index, true)?;
    Ok(TrainingEpisode {
        instruction: episode.instruction.clone(),
        images: episode.frames.iter().map(|f| f.images.iter().map(|i| i.rgb.clone()).collect()).collect(),
        states: episode.frames.iter().map(|f| f.state.clone()).collect(),
        actions: episode.frames.iter().map(|f| f.action.clone()).collect(),
    })
}

/// Everything a training run reads.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    pub features: DatasetFeatures,
    /// Shared with an [`EpisodeCache`] when loaded through one.
    pub episodes: Vec<Arc<TrainingEpisode>>,
    pub state_norm: Normalizer,
    pub action_norm: Normalizer,
}

impl TrainingSet {
    /// Loads every episode of `datasets` (which must share features), decoding the videos.
    pub fn load(datasets: &[&Path], progress: impl FnMut(usize, usize)) -> Result<TrainingSet, PolicyError> {
        Self::load_where(datasets, |_| true, progress)
    }

    /// Loads the episodes of `datasets` that `keep` selects (e.g. only the seeds).
    pub fn load_where(
        datasets: &[&Path],
        keep: impl Fn(&s2s_data::EpisodeMeta) -> bool,
        progress: impl FnMut(usize, usize),
    ) -> Result<TrainingSet, PolicyError> {
        Self::load_cached(datasets, keep, &mut EpisodeCache::default(), progress)
    }

    /// [`TrainingSet::load_where`], decoding only the episodes `cache` does not hold (and
    /// keeping those it decodes there).
    pub fn load_cached(
        datasets: &[&Path],
        keep: impl Fn(&s2s_data::EpisodeMeta) -> bool,
        cache: &mut EpisodeCache,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<TrainingSet, PolicyError> {
        let opened: Vec<LeRobotDataset> = datasets.iter().map(|p| LeRobotDataset::open(p)).collect::<Result<_, _>>()?;
        let first = opened.first().ok_or_else(|| PolicyError::Data("no dataset given".into()))?;
        let features = first.features().clone();
        for (dataset, path) in opened.iter().zip(datasets) {
            if dataset.features().state_names.len() != features.state_names.len()
                || dataset.features().action_names.len() != features.action_names.len()
                || dataset.features().cameras != features.cameras
                || dataset.features().image_width != features.image_width
            {
                return Err(PolicyError::Data(format!(
                    "{} has state/action {}/{} and cameras {:?} at {}, the first dataset {}/{} and {:?} at {}",
                    path.display(),
                    dataset.features().state_names.len(),
                    dataset.features().action_names.len(),
                    dataset.features().cameras,
                    dataset.features().image_width,
                    features.state_names.len(),
                    features.action_names.len(),
                    features.cameras,
                    features.image_width
                )));
            }
        }
        let total: usize = opened.iter().map(|d| d.episodes().iter().filter(|m| keep(m)).count()).sum();
        let mut episodes = Vec::with_capacity(total);
        for (dataset, root) in opened.iter().zip(datasets) {
            for meta in dataset.episodes().iter().filter(|m| keep(m)) {
                episodes.push(cache.get_or_decode(root, dataset, meta)?);
                progress(episodes.len(), total);
            }
        }
        Self::from_shared(features, episodes)
    }

    pub fn from_episodes(features: DatasetFeatures, episodes: Vec<TrainingEpisode>) -> Result<TrainingSet, PolicyError> {
        Self::from_shared(features, episodes.into_iter().map(Arc::new).collect())
    }

    fn from_shared(features: DatasetFeatures, episodes: Vec<Arc<TrainingEpisode>>) -> Result<TrainingSet, PolicyError> {
        if episodes.is_empty() {
            return Err(PolicyError::Data("the training data has no episodes".into()));
        }
        if features.cameras.is_empty() {
            return Err(PolicyError::Data("the training data has no camera; the collector needs at least one".into()));
        }
        for (index, episode) in episodes.iter().enumerate() {
            let finite = |rows: &[Vec<f32>]| rows.iter().flatten().all(|v| v.is_finite());
            if episode.states.is_empty() || !finite(&episode.states) || !finite(&episode.actions) {
                return Err(PolicyError::Data(format!("episode {index} ('{}') has no frames or a non-finite state or action", episode.instruction)));
            }
        }
        let state_norm = Normalizer::fit(episodes.iter().flat_map(|e| e.states.iter()));
        let action_norm = Normalizer::fit(episodes.iter().flat_map(|e| e.actions.iter()));
        Ok(TrainingSet { features, episodes, state_norm, action_norm })
    }

    pub fn frames(&self) -> usize {
        self.episodes.iter().map(|e| e.states.len()).sum()
    }

    /// Every (episode, frame) pair, the sample space of an epoch.
    pub fn sample_index(&self) -> Vec<(usize, usize)> {
        self.episodes.iter().enumerate().flat_map(|(e, episode)| (0..episode.states.len()).map(move |t| (e, t))).collect()
    }

    pub fn instructions(&self) -> Vec<String> {
        let mut all: Vec<String> = self.episodes.iter().map(|e| e.instruction.clone()).collect();
        all.sort();
        all.dedup();
        all
    }

    /// The normalised target chunk from frame `t` of episode `e` (K x A, row-major) and its
    /// mask: steps past the episode's end repeat the last action and are masked out (ACT).
    pub fn chunk(&self, e: usize, t: usize, chunk_len: usize) -> (Vec<f32>, Vec<f32>) {
        let actions = &self.episodes[e].actions;
        let mut values = Vec::with_capacity(chunk_len * actions[0].len());
        let mut mask = Vec::with_capacity(chunk_len);
        for k in 0..chunk_len {
            let index = (t + k).min(actions.len() - 1);
            values.extend(self.action_norm.normalize(&actions[index]));
            mask.push(if t + k < actions.len() { 1.0 } else { 0.0 });
        }
        (values, mask)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_pad_with_the_last_action_and_mask_it() {
        let features = DatasetFeatures {
            fps: 15,
            robot_type: "t".into(),
            cameras: vec!["front".into()],
            image_height: 2,
            image_width: 2,
            state_names: vec!["s".into()],
            action_names: vec!["a".into()],
            environment_state_names: Vec::new(),
            world_state: Default::default(),
        };
        let episode = TrainingEpisode {
            instruction: "x".into(),
            images: vec![vec![]; 3],
            states: vec![vec![0.0], vec![1.0], vec![2.0]],
            actions: vec![vec![1.0], vec![2.0], vec![3.0]],
        };
        let set = TrainingSet::from_episodes(features, vec![episode]).unwrap();
        let (values, mask) = set.chunk(0, 1, 4);
        let raw: Vec<f32> = values.chunks(1).map(|v| set.action_norm.denormalize(v)[0]).collect();
        assert_eq!(raw.iter().map(|v| v.round()).collect::<Vec<_>>(), vec![2.0, 3.0, 3.0, 3.0]);
        assert_eq!(mask, vec![1.0, 1.0, 0.0, 0.0]);
        assert!((set.action_norm.mean[0] - 2.0).abs() < 1e-6);
    }
}
