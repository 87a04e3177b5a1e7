//! The `learned` verifier: scores a rollout 0-10 from its camera frames alone, with a model
//! trained on what a user of the engine has: the task's seed videos and, optionally, a few
//! rollouts a person marked success or failure.
//!
//! What it sees is a [`Sight`]: the instruction and the camera frames, nothing else. The
//! episode's world state, its recorded outcome and its actions never reach the model, by
//! construction: [`LearnedVerifier::verify`] turns the episode into a `Sight` first and scores
//! only that.
//!
//! The model, per task (instruction): each camera's picture averaged down to `grid` x `grid`
//! colour cells over the last `tail-secs` of the rollout, and its distance (root mean square over
//! the cells) from the seeds' final look, the mean of the seeds' own last windows. A success ends
//! looking like the seeds' ends: the object where they put it, nowhere else on the table.
//!
//! How far is too far comes from the seeds as well: every window of a seed that ends before
//! `unfinished-before` (two thirds) of it (reaching, grasping, carrying to above the target, the
//! box still empty) is a failure, and with `scale = "unfinished"` a camera's threshold is
//! `margin` (0.9) times the smallest distance of any of them: the admission sits where marked
//! failures put it, at 0.9 times the closest known one. With `scale = "change"` it is `margin`
//! times the distance of the seeds' first window from their final look instead.
//! A rollout's ratio is the largest over cameras of distance / threshold; the score is
//! `10 sigmoid(sharpness ln(1 / ratio) + logit(0.6))`, so a ratio of 1 scores 6 (the default
//! gamma), a smaller one more, a larger one less. Success = score >= 6.
//!
//! Rollouts a person marked move the ratio the admission is made at: below 0.9 times the
//! smallest ratio of a rollout marked as failed, so no marked failure would be admitted, and
//! never above 20. Deterministic: there is no randomness in it.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use s2s_data::{Episode, Image};
use serde::{Deserialize, Serialize};

use crate::{Judgement, Verdict, Verifier};

/// What the learned verifier may see of a rollout: the instruction and the camera frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Sight {
    pub instruction: String,
    pub fps: u32,
    pub cameras: Vec<String>,
    /// Per frame, one image per camera (in the order of `cameras`).
    pub frames: Vec<Vec<Image>>,
}

impl Sight {
    /// The frames and instruction of `episode`, and nothing else of it. Fails when the episode
    /// carries no pictures (read without its videos), or pictures that do not fit its cameras.
    pub fn of(episode: &Episode) -> Result<Sight, String> {
        if episode.frames.is_empty() {
            return Err("the rollout has no frames".into());
        }
        if episode.cameras.is_empty() || episode.frames.iter().any(|f| f.images.len() != episode.cameras.len()) {
            return Err("the rollout carries no camera images (read it with its videos)".into());
        }
        let size = |i: &Image| (i.width, i.height);
        let first: Vec<(u32, u32)> = episode.frames[0].images.iter().map(size).collect();
        let fits = |i: &Image| i.width > 0 && i.height > 0 && i.rgb.len() == (i.width * i.height * 3) as usize;
        if episode.frames.iter().any(|f| f.images.iter().map(size).collect::<Vec<_>>() != first || !f.images.iter().all(fits)) {
            return Err("the rollout's images change size or do not hold their pixels".into());
        }
        Ok(Sight {
            instruction: episode.instruction.clone(),
            fps: episode.fps,
            cameras: episode.cameras.clone(),
            frames: episode.frames.iter().map(|f| f.images.clone()).collect(),
        })
    }
}

/// `[learned]`: how the learned verifier is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct LearnedSettings {
    /// Cells per side each camera's picture is averaged down to (4-32). Default 8.
    #[serde(default = "default_grid")]
    pub grid: u32,
    /// The window at the end of a rollout that is judged (s). Default 0.5.
    #[serde(default = "default_tail_secs")]
    pub tail_secs: f64,
    /// A camera's threshold as a share of the smallest distance of a seed's unfinished window
    /// (0-1). Default 0.9, the share a marked failure's distance gets.
    #[serde(default = "default_margin")]
    pub margin: f64,
    /// How fast the score falls as the ratio grows (> 0). Default 4.
    #[serde(default = "default_sharpness")]
    pub sharpness: f64,
    /// What a camera's threshold is a share (`margin`) of: `unfinished`, the smallest distance of
    /// a seed's window ending before `unfinished-before` of it, or `change`, the distance of the
    /// seeds' first window from their final look (how much the task changes the picture).
    #[serde(default)]
    pub scale: Scale,
    /// The share of a seed's length before which its windows count as unfinished (0.2-0.9).
    /// Default 2/3.
    #[serde(default = "default_unfinished_before")]
    pub unfinished_before: f64,
    /// Rollouts a person marked, to learn from beside the seeds: a dataset ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labelled_data: Option<std::path::PathBuf>,
    /// ... and its labels file (JSON lines `{"episode_index": N, "success": true}`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<std::path::PathBuf>,
}

fn default_grid() -> u32 {
    8
}
fn default_tail_secs() -> f64 {
    0.5
}
fn default_margin() -> f64 {
    0.9
}
fn default_sharpness() -> f64 {
    4.0
}
fn default_unfinished_before() -> f64 {
    2.0 / 3.0
}

/// The distance a learned threshold is a share of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scale {
    /// The closest of the seeds' unfinished windows.
    #[default]
    Unfinished,
    /// The seeds' first window: the whole change the task makes to the picture.
    Change,
}

impl Default for LearnedSettings {
    fn default() -> Self {
        LearnedSettings {
            grid: default_grid(),
            tail_secs: default_tail_secs(),
            margin: default_margin(),
            sharpness: default_sharpness(),
            scale: Scale::default(),
            unfinished_before: default_unfinished_before(),
            labelled_data: None,
            labels: None,
        }
    }
}

impl LearnedSettings {
    pub fn validate(&self) -> Result<(), String> {
        if !(4..=32).contains(&self.grid) {
            return Err(format!("learned.grid must be 4-32, got {}", self.grid));
        }
        if !(self.tail_secs.is_finite() && self.tail_secs > 0.0 && self.tail_secs <= 10.0) {
            return Err(format!("learned.tail-secs must be within (0, 10], got {}", self.tail_secs));
        }
        if !(self.margin.is_finite() && self.margin > 0.0 && self.margin <= 1.0) {
            return Err(format!("learned.margin must be within (0, 1], got {}", self.margin));
        }
        if !(self.sharpness.is_finite() && self.sharpness > 0.0 && self.sharpness <= 100.0) {
            return Err(format!("learned.sharpness must be within (0, 100], got {}", self.sharpness));
        }
        if !(self.unfinished_before.is_finite() && (0.2..=0.9).contains(&self.unfinished_before)) {
            return Err(format!("learned.unfinished-before must be within [0.2, 0.9], got {}", self.unfinished_before));
        }
        if self.labelled_data.is_some() != self.labels.is_some() {
            return Err("learned.labelled-data and learned.labels go together: the dataset of the rollouts and the file of their marks".into());
        }
        Ok(())
    }
}

/// A rollout a person marked: its sight and whether it succeeded.
#[derive(Debug, Clone)]
pub struct Labelled {
    pub sight: Sight,
    pub success: bool,
}

/// One task's model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct TaskModel {
    pub cameras: Vec<String>,
    /// Frames in the judged window at the seeds' rate.
    pub window: usize,
    /// The seeds' final look: per camera, `grid` x `grid` x 3 cells in [0, 1].
    pub final_look: Vec<f32>,
    /// Per camera, the distance at which the ratio is 1.
    pub thresholds: Vec<f32>,
    /// The ratio a rollout is admitted at (score 6): 1 from the seeds alone, moved by labels.
    pub admit_ratio: f32,
    pub training: TrainingSummary,
}

/// What a task's model was made from.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct TrainingSummary {
    pub seeds: usize,
    /// Unfinished seed windows the thresholds come from.
    pub seed_windows: usize,
    pub labelled: usize,
    pub labelled_successes: usize,
}

/// The learned verifier's model: one classifier per instruction, saved as JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedModel {
    pub format: String,
    pub settings: LearnedSettings,
    pub tasks: BTreeMap<String, TaskModel>,
}

const FORMAT: &str = "s2s-learned-verifier/1";
/// The highest ratio marked failures may move the admission to: a guard against one far
/// failure opening the admission wide, loose enough for a task whose successes sit well above
/// the seeds' unfinished windows and its failures far above them (can-stacking's: 2.2-3.6
/// against 9.7 and more).
const MAX_ADMIT_RATIO: f64 = 20.0;
/// Largest model file read (a few hundred kB at the default grid).
const MAX_MODEL_BYTES: u64 = 64 << 20;

impl LearnedModel {
    /// Trains a classifier per instruction of `seeds` (successful demonstrations, with their
    /// pictures), with `labelled` rollouts of the same instructions added. Deterministic for
    /// given inputs and settings.
    pub fn train(seeds: &[Sight], labelled: &[Labelled], settings: &LearnedSettings) -> Result<LearnedModel, String> {
        settings.validate()?;
        let mut instructions: Vec<&str> = seeds.iter().map(|s| s.instruction.as_str()).collect();
        instructions.sort_unstable();
        instructions.dedup();
        if instructions.is_empty() {
            return Err("the learned verifier needs at least one seed episode with pictures to learn from".into());
        }
        if let Some(orphan) = labelled.iter().find(|l| !instructions.contains(&l.sight.instruction.as_str())) {
            return Err(format!("a labelled rollout is of '{}', a task with no seed episode", orphan.sight.instruction));
        }
        let mut tasks = BTreeMap::new();
        for instruction in instructions {
            let task_seeds: Vec<&Sight> = seeds.iter().filter(|s| s.instruction == instruction).collect();
            let task_labelled: Vec<&Labelled> = labelled.iter().filter(|l| l.sight.instruction == instruction).collect();
            tasks.insert(instruction.to_string(), train_task(&task_seeds, &task_labelled, settings)?);
        }
        Ok(LearnedModel { format: FORMAT.into(), settings: settings.clone(), tasks })
    }

    pub fn save(&self, path: &Path) -> Result<(), String> {
        let bytes = serde_json::to_vec(self).map_err(|e| format!("the learned verifier's model does not serialise: {e}"))?;
        s2s_data::lerobot::write_atomic(path, &bytes).map_err(|e| e.to_string())
    }

    /// Loads a model saved by [`LearnedModel::save`], checking that it can score what it claims.
    pub fn load(path: &Path) -> Result<LearnedModel, String> {
        let bytes = s2s_data::read_regular_file(path, MAX_MODEL_BYTES).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let model: LearnedModel = serde_json::from_slice(&bytes).map_err(|e| format!("{} is not a learned verifier's model: {e}", path.display()))?;
        if model.format != FORMAT {
            return Err(format!("{} has format '{}', not {FORMAT}", path.display(), model.format.chars().take(60).collect::<String>()));
        }
        model.settings.validate().map_err(|e| format!("{}: {e}", path.display()))?;
        for (instruction, task) in &model.tasks {
            let cells = task.cameras.len() * (model.settings.grid * model.settings.grid * 3) as usize;
            let finite = task.final_look.iter().chain(&task.thresholds).all(|v| v.is_finite());
            if task.final_look.len() != cells
                || task.thresholds.len() != task.cameras.len()
                || task.cameras.is_empty()
                || !finite
                || task.thresholds.iter().any(|&t| t <= 0.0)
                || !(task.admit_ratio.is_finite() && task.admit_ratio > 0.0)
                || task.window == 0
            {
                return Err(format!("{}: the model of '{instruction}' does not fit its own settings", path.display()));
            }
        }
        Ok(model)
    }

    /// The score (0-10) the model gives `sight` and its ratio, or why it cannot say.
    pub fn score(&self, sight: &Sight) -> Result<(f64, f64), String> {
        let task = self.tasks.get(&sight.instruction).ok_or_else(|| format!("the learned verifier was not trained on '{}'", sight.instruction))?;
        if sight.cameras != task.cameras {
            return Err(format!("the rollout's cameras ({}) are not the ones it learned ({})", sight.cameras.join(", "), task.cameras.join(", ")));
        }
        let end = sight.frames.len();
        let look = look_of(sight, end.saturating_sub(task.window), end, self.settings.grid);
        let ratio = camera_distances(&look, &task.final_look, task.cameras.len())
            .iter()
            .zip(&task.thresholds)
            .map(|(d, t)| d / f64::from(*t))
            .fold(0.0, f64::max)
            / f64::from(task.admit_ratio);
        Ok((score_of(ratio.max(1e-9), self.settings.sharpness), ratio * f64::from(task.admit_ratio)))
    }
}

/// 10 sigmoid(sharpness ln(1 / ratio) + logit(0.6)): 6 at a ratio of 1.
fn score_of(ratio: f64, sharpness: f64) -> f64 {
    let logit = (0.6f64 / 0.4).ln();
    10.0 / (1.0 + (-(sharpness * (1.0 / ratio).ln() + logit)).exp())
}

/// Per camera, the root mean square difference of two looks.
fn camera_distances(look: &[f32], reference: &[f32], cameras: usize) -> Vec<f64> {
    let per_camera = look.len() / cameras.max(1);
    (0..cameras)
        .map(|camera| {
            let range = camera * per_camera..(camera + 1) * per_camera;
            let sum: f64 = look[range.clone()].iter().zip(&reference[range]).map(|(a, b)| f64::from(a - b).powi(2)).sum();
            (sum / per_camera as f64).sqrt()
        })
        .collect()
}

/// The mean of `image`'s pixels over each of `grid` x `grid` cells, in [0, 1].
fn cells(image: &Image, grid: u32) -> Vec<f32> {
    let (w, h) = (image.width as usize, image.height as usize);
    let g = grid as usize;
    let mut out = Vec::with_capacity(g * g * 3);
    for cy in 0..g {
        let (y0, y1) = (cy * h / g, ((cy + 1) * h / g).max(cy * h / g + 1).min(h));
        for cx in 0..g {
            let (x0, x1) = (cx * w / g, ((cx + 1) * w / g).max(cx * w / g + 1).min(w));
            let mut sum = [0u64; 3];
            for y in y0..y1 {
                for x in x0..x1 {
                    let at = (y * w + x) * 3;
                    for c in 0..3 {
                        sum[c] += u64::from(image.rgb[at + c]);
                    }
                }
            }
            let count = ((y1 - y0) * (x1 - x0)).max(1) as f64;
            for value in sum {
                out.push((value as f64 / count / 255.0) as f32);
            }
        }
    }
    out
}

/// The look of frames `start..end`: every camera's cells, averaged over the frames.
fn look_of(sight: &Sight, start: usize, end: usize, grid: u32) -> Vec<f32> {
    let per_camera = (grid * grid * 3) as usize;
    let mut look = vec![0f32; sight.cameras.len() * per_camera];
    for frame in &sight.frames[start..end] {
        for (camera, image) in frame.iter().enumerate() {
            for (sum, value) in look[camera * per_camera..(camera + 1) * per_camera].iter_mut().zip(cells(image, grid)) {
                *sum += value;
            }
        }
    }
    let frames = (end - start).max(1) as f32;
    look.iter_mut().for_each(|v| *v /= frames);
    look
}

/// Frames per judged window at `fps`.
fn window_frames(fps: u32, tail_secs: f64) -> usize {
    ((f64::from(fps.max(1)) * tail_secs).round() as usize).max(2)
}

fn train_task(seeds: &[&Sight], labelled: &[&Labelled], settings: &LearnedSettings) -> Result<TaskModel, String> {
    let cameras = seeds[0].cameras.clone();
    if let Some(other) = seeds.iter().map(|s| &s.cameras).chain(labelled.iter().map(|l| &l.sight.cameras)).find(|c| **c != cameras) {
        return Err(format!("the seeds' and labelled rollouts' cameras differ ({} against {})", cameras.join(", "), other.join(", ")));
    }
    let window = window_frames(seeds[0].fps, settings.tail_secs);
    let grid = settings.grid;
    let mut final_look = vec![0f32; cameras.len() * (grid * grid * 3) as usize];
    for seed in seeds {
        let n = seed.frames.len();
        if n < 3 * window {
            return Err(format!("a seed of '{}' has {n} frames, too few to learn from (at least {})", seed.instruction, 3 * window));
        }
        for (sum, value) in final_look.iter_mut().zip(look_of(seed, n - window, n, grid)) {
            *sum += value / seeds.len() as f32;
        }
    }
    // Every window of a seed that ends before `unfinished-before` of it: not done yet.
    let mut nearest = vec![f64::INFINITY; cameras.len()];
    let mut seed_windows = 0;
    for seed in seeds {
        // (The epsilon keeps 2/3 of 150 frames at 100, not 99.)
        let cut = ((seed.frames.len() as f64 * settings.unfinished_before + 1e-9).floor() as usize).max(window);
        for end in window..=cut {
            seed_windows += 1;
            let distances = camera_distances(&look_of(seed, end - window, end, grid), &final_look, cameras.len());
            for (best, d) in nearest.iter_mut().zip(distances) {
                *best = best.min(d);
            }
        }
    }
    if nearest.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
        return Err(format!("the seeds of '{}' look the same before and at their end: nothing to tell a success by", seeds[0].instruction));
    }
    let scale = match settings.scale {
        Scale::Unfinished => nearest,
        Scale::Change => {
            let mut change = vec![0f64; cameras.len()];
            for seed in seeds {
                for (sum, d) in change.iter_mut().zip(camera_distances(&look_of(seed, 0, window, grid), &final_look, cameras.len())) {
                    *sum += d / seeds.len() as f64;
                }
            }
            if change.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
                return Err(format!(
                    "the seeds of '{}' look the same at their start and their end: nothing to tell a success by",
                    seeds[0].instruction
                ));
            }
            change
        }
    };
    let thresholds: Vec<f32> = scale.iter().map(|d| (d * settings.margin) as f32).collect();
    let mut task = TaskModel {
        cameras,
        window,
        final_look,
        thresholds,
        admit_ratio: 1.0,
        training: TrainingSummary {
            seeds: seeds.len(),
            seed_windows,
            labelled: labelled.len(),
            labelled_successes: labelled.iter().filter(|l| l.success).count(),
        },
    };
    // Marked failures move the admission below the closest of them.
    let model = LearnedModel { format: FORMAT.into(), settings: settings.clone(), tasks: BTreeMap::new() };
    let mut closest_failure = f64::INFINITY;
    for item in labelled.iter().filter(|l| !l.success) {
        let single = LearnedModel { tasks: [(item.sight.instruction.clone(), task.clone())].into_iter().collect(), ..model.clone() };
        closest_failure = closest_failure.min(single.score(&item.sight)?.1);
    }
    if closest_failure.is_finite() {
        task.admit_ratio = (0.9 * closest_failure).clamp(0.05, MAX_ADMIT_RATIO) as f32;
    }
    Ok(task)
}

/// Scores rollouts with a [`LearnedModel`], from their frames alone.
#[derive(Debug, Clone)]
pub struct LearnedVerifier {
    pub model: LearnedModel,
    /// Pass each rollout's pictures through the dataset's video codec before judging them: for
    /// rollouts straight from the simulator, whose pictures are not yet compressed, while the
    /// seeds the model learned from were read from a dataset. Judged as the dataset will keep
    /// them, raw and stored pictures score alike.
    pub as_stored: bool,
}

/// `sight` with every camera's frames encoded as a dataset encodes them and decoded again.
fn through_codec(sight: &Sight) -> Result<Sight, String> {
    let dir = tempfile::Builder::new().prefix("s2s-learned-").tempdir().map_err(|e| format!("cannot make a temporary directory: {e}"))?;
    let mut frames: Vec<Vec<Image>> = vec![Vec::with_capacity(sight.cameras.len()); sight.frames.len()];
    for camera in 0..sight.cameras.len() {
        let first = &sight.frames[0][camera];
        let path = dir.path().join(format!("camera-{camera}.mp4"));
        let mut encoder = s2s_data::video::VideoEncoder::create(&path, first.width, first.height, sight.fps.max(1)).map_err(|e| e.to_string())?;
        for frame in &sight.frames {
            encoder.push(&frame[camera]).map_err(|e| e.to_string())?;
        }
        encoder.finish().map_err(|e| e.to_string())?;
        let decoded = s2s_data::video::decode_frames(&path, 0.0, sight.frames.len() as u64, first.width, first.height).map_err(|e| e.to_string())?;
        for (frame, image) in frames.iter_mut().zip(decoded) {
            frame.push(image);
        }
    }
    Ok(Sight { frames, ..sight.clone() })
}

impl LearnedVerifier {
    /// Judges what a camera saw: the only way this verifier looks at a rollout.
    pub fn judge(&self, sight: &Sight) -> Judgement {
        let started = Instant::now();
        let stored;
        let sight = if self.as_stored {
            match through_codec(sight) {
                Ok(decoded) => {
                    stored = decoded;
                    &stored
                }
                Err(reason) => return Judgement::Unscored { reason: format!("the rollout's pictures cannot be encoded: {reason}") },
            }
        } else {
            sight
        };
        match self.model.score(sight) {
            Ok((score, ratio)) if score.is_finite() => Judgement::Scored(Verdict {
                score: score as f32,
                success: score >= 6.0,
                rationale: format!(
                    "the last {:.1} s look {ratio:.2} times as far from the seeds' ends as a threshold",
                    self.model.settings.tail_secs
                ),
                raw_response: serde_json::json!({"ratio": ratio}).to_string(),
                latency_secs: started.elapsed().as_secs_f64(),
            }),
            Ok((score, _)) => Judgement::Unscored { reason: format!("the learned verifier gave {score}") },
            Err(reason) => Judgement::Unscored { reason },
        }
    }
}

impl Verifier for LearnedVerifier {
    fn name(&self) -> &str {
        "learned"
    }

    /// The reference seed is not used: the model learned from every seed of the task.
    fn verify(&self, rollout: &Episode, _reference: &Episode) -> Judgement {
        match Sight::of(rollout) {
            Ok(sight) => self.judge(&sight),
            Err(reason) => Judgement::Unscored { reason },
        }
    }

    fn needs_images(&self) -> bool {
        true
    }
}

/// One line of a labels file: `{"episode_index": N, "success": true}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Label {
    pub episode_index: u64,
    pub success: bool,
}

/// Reads a labels file (JSON lines of [`Label`]): every line one label, no episode twice.
/// `known` is the episode indices of the dataset the labels are of; a label of another is an
/// error naming the line.
pub fn read_labels(path: &Path, known: &[u64]) -> Result<Vec<Label>, String> {
    let text = s2s_data::read_regular_text(path, 16 << 20).map_err(|e| format!("cannot read the labels file {}: {e}", path.display()))?;
    let mut labels: Vec<Label> = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let line_no = number + 1;
        if line.trim().is_empty() {
            continue;
        }
        let label: Label = serde_json::from_str(line)
            .map_err(|e| format!("{} line {line_no}: not a label ({{\"episode_index\": N, \"success\": true or false}}): {e}", path.display()))?;
        if !known.contains(&label.episode_index) {
            return Err(format!("{} line {line_no}: episode {} is not in the labelled dataset", path.display(), label.episode_index));
        }
        if labels.iter().any(|l| l.episode_index == label.episode_index) {
            return Err(format!("{} line {line_no}: episode {} is labelled twice", path.display(), label.episode_index));
        }
        labels.push(label);
    }
    if labels.is_empty() {
        return Err(format!("{} holds no labels", path.display()));
    }
    Ok(labels)
}

/// Whether `meta` is a seed demonstration (a dataset written without our provenance columns,
/// such as lerobot's, counts all its episodes as seeds).
fn is_seed(dataset: &s2s_data::LeRobotDataset, meta: &s2s_data::EpisodeMeta) -> bool {
    let any_provenance = dataset.episodes().iter().any(|m| m.provenance.is_some());
    match &meta.provenance {
        Some(p) => p.origin == s2s_data::Origin::Seed,
        None => !any_provenance,
    }
}

/// Trains the model from the seed episodes of `seeds` (their videos), and from the rollouts of
/// `settings.labelled_data` marked in `settings.labels` when given. Only pictures and
/// instructions are read from either.
pub fn train_from_datasets(seeds: &s2s_data::LeRobotDataset, settings: &LearnedSettings) -> Result<LearnedModel, String> {
    settings.validate()?;
    let mut seed_sights = Vec::new();
    for meta in seeds.episodes().iter().filter(|m| is_seed(seeds, m)) {
        let episode = seeds.read_episode(meta.episode_index, true).map_err(|e| e.to_string())?;
        seed_sights.push(Sight::of(&episode)?);
    }
    if seed_sights.is_empty() {
        return Err(format!("{} holds no seed episode for the learned verifier to learn from", seeds.root().display()));
    }
    let labelled = match (&settings.labelled_data, &settings.labels) {
        (Some(data), Some(labels)) => read_labelled(data, labels)?,
        _ => Vec::new(),
    };
    LearnedModel::train(&seed_sights, &labelled, settings)
}

/// The rollouts of the dataset at `data` that the labels file at `labels` marks, with their marks.
pub fn read_labelled(data: &Path, labels: &Path) -> Result<Vec<Labelled>, String> {
    let dataset = s2s_data::LeRobotDataset::open(data).map_err(|e| e.to_string())?;
    let known: Vec<u64> = dataset.episodes().iter().map(|m| m.episode_index).collect();
    let mut out = Vec::new();
    for label in read_labels(labels, &known)? {
        let episode = dataset.read_episode(label.episode_index, true).map_err(|e| e.to_string())?;
        out.push(Labelled { sight: Sight::of(&episode)?, success: label.success });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]
    use super::*;
    use s2s_data::{Frame, Origin, Outcome, Provenance, Rng};

    /// A 16 x 16 scene, two cameras: a bright block that moves from x = 2 to x = `to` over the
    /// first 32 of 40 frames and stays there (x = 12 is "in the box"), with a little noise.
    fn episode(to: usize, noise_seed: u64) -> Episode {
        let mut rng = Rng::new(noise_seed);
        let frames = (0..40)
            .map(|t| {
                let x = if t < 32 { 2 + (to - 2) * t / 32 } else { to };
                let images = (0..2)
                    .map(|camera| {
                        let mut rgb = vec![40u8; 16 * 16 * 3];
                        for (i, value) in rgb.iter_mut().enumerate() {
                            *value = (f64::from(*value) + 6.0 * rng.normal()).clamp(0.0, 255.0) as u8 + (i % 3) as u8 * 20;
                        }
                        for y in 6 + camera..9 + camera {
                            for xx in x..x + 3 {
                                for c in 0..3 {
                                    rgb[(y * 16 + xx) * 3 + c] = 230;
                                }
                            }
                        }
                        Image::new(16, 16, rgb)
                    })
                    .collect();
                Frame { images, state: vec![0.0; 8], environment_state: vec![0.5; 17], action: vec![0.0; 8], timestamp_secs: t as f32 / 10.0 }
            })
            .collect();
        Episode {
            task: "blocks".into(),
            instruction: "put the block in the box".into(),
            fps: 10,
            cameras: vec!["front".into(), "wrist".into()],
            frames,
            provenance: Provenance::unverified(Origin::Seed, None, noise_seed, [0.0, 0.0]),
            outcome: Some(Outcome {
                success: to == 12,
                final_object_pos_m: [0.0; 3],
                target_pos_m: [0.0; 3],
                dropped: false,
                table_contact_steps: 0,
                success_step: None,
            }),
        }
    }

    fn seeds() -> Vec<Sight> {
        (0..4).map(|i| Sight::of(&episode(12, i)).unwrap()).collect()
    }

    #[test]
    fn it_learns_from_the_seeds_alone_to_tell_a_placed_block_from_one_left_behind() {
        let model = LearnedModel::train(&seeds(), &[], &LearnedSettings::default()).unwrap();
        let verifier = LearnedVerifier { model, as_stored: false };
        let placed = verifier.verify(&episode(12, 100), &episode(12, 0));
        let left = verifier.verify(&episode(2, 101), &episode(12, 0));
        let halfway = verifier.verify(&episode(7, 102), &episode(12, 0));
        assert!(placed.admitted(6.0), "{placed:?}");
        assert!(!left.admitted(6.0) && !halfway.admitted(6.0), "{left:?} {halfway:?}");
        // Judged through the dataset's codec (the loop's raw rollouts): the same verdicts.
        let stored = LearnedVerifier { as_stored: true, ..verifier };
        assert!(stored.verify(&episode(12, 100), &episode(12, 0)).admitted(6.0));
        assert!(!stored.verify(&episode(2, 101), &episode(12, 0)).admitted(6.0));
    }

    #[test]
    fn the_threshold_can_be_a_share_of_the_seeds_whole_change_and_the_cut_is_checked() {
        let settings = LearnedSettings { scale: Scale::Change, margin: 0.3, ..LearnedSettings::default() };
        let model = LearnedModel::train(&seeds(), &[], &settings).unwrap();
        let task = model.tasks.values().next().unwrap();
        let unfinished = LearnedModel::train(&seeds(), &[], &LearnedSettings::default()).unwrap();
        assert_ne!(task.thresholds, unfinished.tasks.values().next().unwrap().thresholds, "another scale, other thresholds");
        let verifier = LearnedVerifier { model, as_stored: false };
        assert!(verifier.verify(&episode(12, 100), &episode(12, 0)).admitted(6.0));
        assert!(!verifier.verify(&episode(2, 101), &episode(12, 0)).admitted(6.0));
        for bad in [0.1, 0.95, f64::NAN] {
            let error = LearnedSettings { unfinished_before: bad, ..LearnedSettings::default() }.validate().unwrap_err();
            assert!(error.contains("learned.unfinished-before"), "{error}");
        }
        let parsed: LearnedSettings = toml::from_str("scale = \"change\"\nunfinished-before = 0.5\n").unwrap();
        assert_eq!((parsed.scale, parsed.unfinished_before), (Scale::Change, 0.5));
        assert!(toml::from_str::<LearnedSettings>("scale = \"nearest\"\n").is_err());
    }

    #[test]
    fn it_cannot_see_the_world_state_the_outcome_or_the_actions() {
        let verifier = LearnedVerifier { model: LearnedModel::train(&seeds(), &[], &LearnedSettings::default()).unwrap(), as_stored: false };
        for to in [2, 12] {
            let rollout = episode(to, 7);
            let mut tampered = rollout.clone();
            for frame in &mut tampered.frames {
                frame.environment_state.iter_mut().for_each(|v| *v = -*v * 100.0 + 3.0);
                frame.state.iter_mut().for_each(|v| *v += 1.0);
                frame.action.iter_mut().for_each(|v| *v = 9.0);
            }
            let outcome = tampered.outcome.as_mut().unwrap();
            outcome.success = !outcome.success;
            outcome.final_object_pos_m = [1.0, 2.0, 3.0];
            outcome.success_step = Some(3);
            tampered.provenance.origin = Origin::Collector;
            let reference = episode(12, 0);
            assert_eq!(verifier.verify(&rollout, &reference).score(), verifier.verify(&tampered, &reference).score());
            tampered.outcome = None;
            assert_eq!(verifier.verify(&rollout, &reference).score(), verifier.verify(&tampered, &reference).score());
        }
    }

    #[test]
    fn training_is_deterministic_for_a_seed_and_the_model_round_trips() {
        let labelled = vec![Labelled { sight: Sight::of(&episode(5, 9)).unwrap(), success: false }];
        let settings = LearnedSettings::default();
        let a = LearnedModel::train(&seeds(), &labelled, &settings).unwrap();
        let b = LearnedModel::train(&seeds(), &labelled, &settings).unwrap();
        assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
        // The marked failure moved the admission below it; without it the seeds alone decide.
        let unlabelled = LearnedModel::train(&seeds(), &[], &settings).unwrap();
        let task = |m: &LearnedModel| m.tasks["put the block in the box"].admit_ratio;
        assert_eq!(task(&unlabelled), 1.0);
        assert_ne!(task(&a), task(&unlabelled));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.json");
        a.save(&path).unwrap();
        assert_eq!(LearnedModel::load(&path).unwrap(), a);
        // A damaged model file is refused, not half used.
        let mut text = std::fs::read_to_string(&path).unwrap();
        text = text.replacen("\"thresholds\":[", "\"thresholds\":[1.0,", 1);
        std::fs::write(&path, text).unwrap();
        assert!(LearnedModel::load(&path).unwrap_err().contains("does not fit"));
    }

    #[test]
    fn a_rollout_it_cannot_score_is_never_admitted() {
        let verifier = LearnedVerifier { model: LearnedModel::train(&seeds(), &[], &LearnedSettings::default()).unwrap(), as_stored: false };
        let reference = episode(12, 0);
        let mut no_pictures = episode(12, 1);
        no_pictures.frames.iter_mut().for_each(|f| f.images.clear());
        let mut other_task = episode(12, 2);
        other_task.instruction = "stack the cans".into();
        let mut one_camera = episode(12, 3);
        one_camera.cameras.truncate(1);
        one_camera.frames.iter_mut().for_each(|f| f.images.truncate(1));
        let mut empty = episode(12, 4);
        empty.frames.clear();
        let mut torn = episode(12, 5);
        torn.frames[3].images[0].rgb.truncate(10);
        for rollout in [no_pictures, other_task, one_camera, empty, torn] {
            let judgement = verifier.verify(&rollout, &reference);
            assert!(judgement.score().is_none() && !judgement.admitted(0.0), "{judgement:?}");
        }
    }

    #[test]
    fn a_labels_file_naming_a_missing_episode_twice_or_not_a_boolean_is_refused_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.jsonl");
        let cases = [
            ("{\"episode_index\": 0, \"success\": true}\n{\"episode_index\": 9, \"success\": false}\n", "line 2: episode 9 is not in"),
            ("{\"episode_index\": 1, \"success\": true}\n{\"episode_index\": 1, \"success\": false}\n", "line 2: episode 1 is labelled twice"),
            ("{\"episode_index\": 0, \"success\": \"yes\"}\n", "line 1: not a label"),
            ("{\"episode_index\": 0, \"success\": 1}\n", "line 1: not a label"),
            ("{\"episode_index\": -1, \"success\": true}\n", "line 1: not a label"),
            ("{\"episode_index\": 0}\n", "line 1: not a label"),
            ("\n\n", "holds no labels"),
        ];
        for (text, needle) in cases {
            std::fs::write(&path, text).unwrap();
            let error = read_labels(&path, &[0, 1, 2]).unwrap_err();
            assert!(error.contains(needle) && !error.contains('\n'), "{text:?}: {error}");
        }
        std::fs::write(&path, "{\"episode_index\": 2, \"success\": false}\n\n{\"episode_index\": 0, \"success\": true}\n").unwrap();
        let labels = read_labels(&path, &[0, 1, 2]).unwrap();
        assert_eq!(labels, [Label { episode_index: 2, success: false }, Label { episode_index: 0, success: true }]);
    }
}
