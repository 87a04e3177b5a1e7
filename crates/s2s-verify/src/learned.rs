//! The `learned` verifier: scores a rollout 0-10 from its camera frames alone, with a model
//! trained on what a user of the engine has: the task's seed videos and, optionally, a few
//! rollouts a person marked success or failure.
//!
//! What it sees is a [`Sight`]: the instruction and the camera frames, nothing else. The
//! episode's world state, its recorded outcome and its actions never reach the model, by
//! construction: [`LearnedVerifier::verify`] turns the episode into a `Sight` first and scores
//! only that.
//!
//! The model, per task (instruction): the last `tail-secs` of a window of frames, each camera
//! averaged down to `grid` x `grid` colour cells, described by
//! - how the window looks (the cells, averaged over its frames),
//! - how far each cell is from the seeds' final look (absolute difference),
//! - how far each cell is from the rollout's own first frames (what changed since the start),
//! - how much each camera's picture still moves (mean absolute change between frames);
//!
//! standardised, then a logistic regression with an L2 penalty, trained by full-batch gradient
//! descent (deterministic: no randomness but the seeded augmentation). Score = 10 x the
//! predicted probability of success; success = probability >= 0.5.
//!
//! The training signal from the seeds: a seed's last second (the object placed, released and at
//! rest) is a success; windows ending before two thirds of the seed (reaching, grasping,
//! carrying to above the target) are failures. Each window is augmented (brightness, a shift of a few pixels, noise). Labelled
//! rollouts add their final windows with their mark, weighted `labelled-weight` times.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use s2s_data::{Episode, Image, Rng};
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
    /// Cells per side each camera's picture is averaged down to (4-32). Default 12.
    #[serde(default = "default_grid")]
    pub grid: u32,
    /// The window at the end of a rollout that is judged (s). Default 0.5.
    #[serde(default = "default_tail_secs")]
    pub tail_secs: f64,
    /// The L2 penalty on the weights. Default 0.01.
    #[serde(default = "default_l2")]
    pub l2: f64,
    /// Full-batch gradient steps. Default 400.
    #[serde(default = "default_steps")]
    pub steps: u32,
    /// Augmented copies of each window. Default 4.
    #[serde(default = "default_augment")]
    pub augment: u32,
    /// How many times a labelled rollout counts against a seed window. Default 4.
    #[serde(default = "default_labelled_weight")]
    pub labelled_weight: f64,
    /// The augmentation's seed.
    #[serde(default)]
    pub seed: u64,
    /// Rollouts a person marked, to learn from beside the seeds: a dataset ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labelled_data: Option<std::path::PathBuf>,
    /// ... and its labels file (JSON lines `{"episode_index": N, "success": true}`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<std::path::PathBuf>,
}

fn default_grid() -> u32 {
    12
}
fn default_tail_secs() -> f64 {
    0.5
}
fn default_l2() -> f64 {
    0.01
}
fn default_steps() -> u32 {
    400
}
fn default_augment() -> u32 {
    4
}
fn default_labelled_weight() -> f64 {
    4.0
}

impl Default for LearnedSettings {
    fn default() -> Self {
        LearnedSettings {
            grid: default_grid(),
            tail_secs: default_tail_secs(),
            l2: default_l2(),
            steps: default_steps(),
            augment: default_augment(),
            labelled_weight: default_labelled_weight(),
            seed: 0,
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
        if !(self.l2.is_finite() && (0.0..=100.0).contains(&self.l2)) {
            return Err(format!("learned.l2 must be within 0-100, got {}", self.l2));
        }
        if !(1..=100_000).contains(&self.steps) || self.augment > 64 {
            return Err(format!("learned.steps must be 1-100000 and learned.augment at most 64, got {} and {}", self.steps, self.augment));
        }
        if !(self.labelled_weight.is_finite() && (0.0..=1000.0).contains(&self.labelled_weight)) {
            return Err(format!("learned.labelled-weight must be within 0-1000, got {}", self.labelled_weight));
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

/// One task's classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskModel {
    pub cameras: Vec<String>,
    /// Frames in the judged window at the seeds' rate.
    pub window: usize,
    /// The seeds' final look (cells), what the difference features are measured from.
    pub final_look: Vec<f32>,
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    pub weights: Vec<f32>,
    pub bias: f32,
    pub training: TrainingSummary,
}

/// What a task's classifier was trained on.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrainingSummary {
    pub seeds: usize,
    pub labelled: usize,
    pub positives: usize,
    pub negatives: usize,
    /// Share of training windows on the right side of 0.5 after training.
    pub train_accuracy: f64,
    pub secs: f64,
}

/// The learned verifier's model: one classifier per instruction, saved as JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedModel {
    pub format: String,
    pub settings: LearnedSettings,
    pub tasks: BTreeMap<String, TaskModel>,
}

const FORMAT: &str = "s2s-learned-verifier/1";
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
            let dims = features_len(task.cameras.len(), model.settings.grid);
            let sizes = [task.final_look.len() * 3 + task.cameras.len(), task.mean.len(), task.std.len(), task.weights.len()];
            let finite = task.final_look.iter().chain(&task.mean).chain(&task.std).chain(&task.weights).all(|v| v.is_finite());
            if sizes.iter().any(|&n| n != dims) || !finite || !task.bias.is_finite() || task.std.iter().any(|&s| s <= 0.0) || task.window == 0 {
                return Err(format!("{}: the classifier of '{instruction}' does not fit its own settings", path.display()));
            }
        }
        Ok(model)
    }

    /// The probability of success the model gives `sight`, or why it cannot say.
    pub fn probability(&self, sight: &Sight) -> Result<f64, String> {
        let task = self.tasks.get(&sight.instruction).ok_or_else(|| format!("the learned verifier was not trained on '{}'", sight.instruction))?;
        if sight.cameras != task.cameras {
            return Err(format!("the rollout's cameras ({}) are not the ones it learned ({})", sight.cameras.join(", "), task.cameras.join(", ")));
        }
        let end = sight.frames.len();
        let features = window_features(sight, end, task.window, self.settings.grid, &task.final_look, None)?;
        Ok(predict(task, &features))
    }
}

fn features_len(cameras: usize, grid: u32) -> usize {
    let cells = cameras * (grid * grid * 3) as usize;
    3 * cells + cameras
}

/// How one window is perturbed for augmentation.
#[derive(Debug, Clone, Copy)]
struct Jitter {
    brightness: f32,
    shift: (i32, i32),
    noise: f32,
    seed: u64,
}

/// The mean of `image`'s pixels over each of `grid` x `grid` cells, shifted by `shift` pixels
/// (edges clamped), scaled by `brightness`, in [0, 1].
fn cells(image: &Image, grid: u32, jitter: Option<Jitter>) -> Vec<f32> {
    let (w, h) = (image.width as i64, image.height as i64);
    let (dx, dy) = jitter.map_or((0, 0), |j| (i64::from(j.shift.0), i64::from(j.shift.1)));
    let brightness = jitter.map_or(1.0, |j| j.brightness);
    let g = i64::from(grid);
    let mut out = Vec::with_capacity((grid * grid * 3) as usize);
    for cy in 0..g {
        let (y0, y1) = (cy * h / g, ((cy + 1) * h / g).max(cy * h / g + 1));
        for cx in 0..g {
            let (x0, x1) = (cx * w / g, ((cx + 1) * w / g).max(cx * w / g + 1));
            let mut sum = [0f64; 3];
            let mut count = 0f64;
            for y in y0..y1 {
                let sy = (y + dy).clamp(0, h - 1);
                for x in x0..x1 {
                    let sx = (x + dx).clamp(0, w - 1);
                    let at = ((sy * w + sx) * 3) as usize;
                    for c in 0..3 {
                        sum[c] += f64::from(image.rgb[at + c]);
                    }
                    count += 1.0;
                }
            }
            for value in sum {
                out.push(((value / count / 255.0) as f32 * brightness).clamp(0.0, 1.0));
            }
        }
    }
    out
}

/// The look (cells averaged over the frames) and motion (per camera) of frames `start..end`.
fn look_of(sight: &Sight, start: usize, end: usize, grid: u32, jitter: Option<Jitter>) -> (Vec<f32>, Vec<f32>) {
    let cameras = sight.cameras.len();
    let per_camera = (grid * grid * 3) as usize;
    let mut look = vec![0f32; cameras * per_camera];
    let mut motion = vec![0f32; cameras];
    let mut previous: Option<Vec<f32>> = None;
    for frame in &sight.frames[start..end] {
        let mut current = Vec::with_capacity(look.len());
        for image in frame {
            current.extend(cells(image, grid, jitter));
        }
        for (sum, value) in look.iter_mut().zip(&current) {
            *sum += value;
        }
        if let Some(previous) = &previous {
            for camera in 0..cameras {
                let range = camera * per_camera..(camera + 1) * per_camera;
                let change: f32 = current[range.clone()].iter().zip(&previous[range]).map(|(a, b)| (a - b).abs()).sum();
                motion[camera] += change / per_camera as f32;
            }
        }
        previous = Some(current);
    }
    let frames = (end - start) as f32;
    look.iter_mut().for_each(|v| *v /= frames);
    motion.iter_mut().for_each(|v| *v /= (frames - 1.0).max(1.0));
    (look, motion)
}

/// The features of the window of `window` frames ending before frame `end` of `sight`: its
/// look, how far that is from the seeds' final look and from the rollout's own first window
/// (what changed since the start: the object gone from where it stood, arrived where it
/// belongs), and its motion.
fn window_features(sight: &Sight, end: usize, window: usize, grid: u32, final_look: &[f32], jitter: Option<Jitter>) -> Result<Vec<f32>, String> {
    if end == 0 || end > sight.frames.len() {
        return Err("the rollout has no frames to judge".into());
    }
    let (mut look, motion) = look_of(sight, end.saturating_sub(window), end, grid, jitter);
    let (start_look, _) = look_of(sight, 0, window.min(sight.frames.len()), grid, jitter);
    if let Some(j) = jitter {
        let mut rng = Rng::new(j.seed);
        look.iter_mut().for_each(|v| *v = (*v + j.noise * rng.normal() as f32).clamp(0.0, 1.0));
    }
    let mut features = look.clone();
    if final_look.len() == look.len() {
        features.extend(look.iter().zip(final_look).map(|(a, b)| (a - b).abs()));
    } else {
        features.extend(std::iter::repeat_n(0.0, look.len()));
    }
    features.extend(look.iter().zip(&start_look).map(|(a, b)| (a - b).abs()));
    features.extend(motion);
    Ok(features)
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

fn predict(task: &TaskModel, features: &[f32]) -> f64 {
    let z: f64 =
        features.iter().zip(&task.mean).zip(&task.std).zip(&task.weights).map(|(((x, m), s), w)| f64::from((x - m) / s) * f64::from(*w)).sum::<f64>()
            + f64::from(task.bias);
    sigmoid(z)
}

/// Frames per judged window at `fps`.
fn window_frames(fps: u32, tail_secs: f64) -> usize {
    ((f64::from(fps.max(1)) * tail_secs).round() as usize).max(2)
}

fn train_task(seeds: &[&Sight], labelled: &[&Labelled], settings: &LearnedSettings) -> Result<TaskModel, String> {
    let started = Instant::now();
    let cameras = seeds[0].cameras.clone();
    if let Some(other) = seeds.iter().map(|s| &s.cameras).chain(labelled.iter().map(|l| &l.sight.cameras)).find(|c| **c != cameras) {
        return Err(format!("the seeds' and labelled rollouts' cameras differ ({} against {})", cameras.join(", "), other.join(", ")));
    }
    let window = window_frames(seeds[0].fps, settings.tail_secs);
    let grid = settings.grid;
    // The seeds' final look: each seed's last window, averaged.
    let dims_look = cameras.len() * (grid * grid * 3) as usize;
    let mut final_look = vec![0f32; dims_look];
    for seed in seeds {
        let features = window_features(seed, seed.frames.len(), window, grid, &[], None)?;
        for (sum, value) in final_look.iter_mut().zip(&features[..dims_look]) {
            *sum += value / seeds.len() as f32;
        }
    }
    // Windows: (sight, end, label, weight).
    let mut windows: Vec<(&Sight, usize, bool, f64)> = Vec::new();
    for seed in seeds {
        let n = seed.frames.len();
        if n < 3 * window {
            return Err(format!("a seed of '{}' has {n} frames, too few to learn from (at least {})", seed.instruction, 3 * window));
        }
        // The last second: placed, released, at rest.
        let last = (seed.fps as usize).max(window).min(n / 4);
        for end in (n - last + 1..=n).step_by(2) {
            windows.push((seed, end, true, 1.0));
        }
        // Before two thirds of the seed: reaching, grasping, carrying to above the target, the
        // box still empty (what a rollout that lost or never took the object ends like).
        let cut = n * 2 / 3;
        for end in (window..=cut).step_by((window / 2).max(1)) {
            windows.push((seed, end, false, 1.0));
        }
    }
    for item in labelled {
        let n = item.sight.frames.len();
        for back in 0..3.min(n) {
            windows.push((&item.sight, n - back, item.success, settings.labelled_weight));
        }
    }
    let mut rng = Rng::new(Rng::derive(&[settings.seed, 0x01EA_24ED]));
    let mut xs: Vec<Vec<f32>> = Vec::new();
    let mut ys: Vec<(bool, f64)> = Vec::new();
    for &(sight, end, label, weight) in &windows {
        xs.push(window_features(sight, end, window, grid, &final_look, None)?);
        ys.push((label, weight));
        for _ in 0..settings.augment {
            let jitter = Jitter {
                brightness: rng.range(0.9, 1.1) as f32,
                shift: ((rng.range(-2.5, 2.5)).round() as i32, (rng.range(-2.5, 2.5)).round() as i32),
                noise: 0.01,
                seed: rng.next_u64(),
            };
            xs.push(window_features(sight, end, window, grid, &final_look, Some(jitter))?);
            ys.push((label, weight));
        }
    }
    let positives = ys.iter().filter(|(y, _)| *y).count();
    let negatives = ys.len() - positives;
    if positives == 0 || negatives == 0 {
        return Err("the learned verifier needs both successful and unsuccessful windows to learn from".into());
    }
    let dims = xs[0].len();
    let mut mean = vec![0f64; dims];
    let mut var = vec![0f64; dims];
    for x in &xs {
        for (m, v) in mean.iter_mut().zip(x) {
            *m += f64::from(*v) / xs.len() as f64;
        }
    }
    for x in &xs {
        for ((s, v), m) in var.iter_mut().zip(x).zip(&mean) {
            *s += (f64::from(*v) - m).powi(2) / xs.len() as f64;
        }
    }
    let std: Vec<f64> = var.iter().map(|v| v.sqrt().max(1e-3)).collect();
    let standard: Vec<Vec<f64>> = xs.iter().map(|x| x.iter().zip(&mean).zip(&std).map(|((v, m), s)| (f64::from(*v) - m) / s).collect()).collect();
    // Classes weighted to count equally, whatever their numbers.
    let class_weight = |label: bool| if label { 0.5 / positives as f64 } else { 0.5 / negatives as f64 };
    let total_weight: f64 = ys.iter().map(|&(y, w)| w * class_weight(y)).sum();
    let mut weights = vec![0f64; dims];
    let mut bias = 0f64;
    let rate = 0.5;
    for _ in 0..settings.steps {
        let mut grad = vec![0f64; dims];
        let mut grad_bias = 0f64;
        for (x, &(y, w)) in standard.iter().zip(&ys) {
            let z: f64 = x.iter().zip(&weights).map(|(a, b)| a * b).sum::<f64>() + bias;
            let error = (sigmoid(z) - if y { 1.0 } else { 0.0 }) * w * class_weight(y) / total_weight;
            for (g, a) in grad.iter_mut().zip(x) {
                *g += error * a;
            }
            grad_bias += error;
        }
        for (w, g) in weights.iter_mut().zip(&grad) {
            *w -= rate * (g + settings.l2 * *w / dims as f64);
        }
        bias -= rate * grad_bias;
    }
    let task = TaskModel {
        cameras,
        window,
        final_look,
        mean: mean.iter().map(|&v| v as f32).collect(),
        std: std.iter().map(|&v| v as f32).collect(),
        weights: weights.iter().map(|&v| v as f32).collect(),
        bias: bias as f32,
        training: TrainingSummary::default(),
    };
    let right = xs.iter().zip(&ys).filter(|(x, (y, _))| (predict(&task, x) >= 0.5) == *y).count();
    Ok(TaskModel {
        training: TrainingSummary {
            seeds: seeds.len(),
            labelled: labelled.len(),
            positives,
            negatives,
            train_accuracy: right as f64 / xs.len() as f64,
            secs: started.elapsed().as_secs_f64(),
        },
        ..task
    })
}

/// Scores rollouts with a [`LearnedModel`], from their frames alone.
#[derive(Debug, Clone)]
pub struct LearnedVerifier {
    pub model: LearnedModel,
}

impl LearnedVerifier {
    /// Judges what a camera saw: the only way this verifier looks at a rollout.
    pub fn judge(&self, sight: &Sight) -> Judgement {
        let started = Instant::now();
        match self.model.probability(sight) {
            Ok(p) if p.is_finite() => Judgement::Scored(Verdict {
                score: (10.0 * p) as f32,
                success: p >= 0.5,
                rationale: format!("probability of success {p:.3} from the last {:.1} s of the cameras", self.model.settings.tail_secs),
                raw_response: serde_json::json!({"probability": p}).to_string(),
                latency_secs: started.elapsed().as_secs_f64(),
            }),
            Ok(p) => Judgement::Unscored { reason: format!("the learned verifier gave {p}") },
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
    use s2s_data::{Frame, Origin, Outcome, Provenance};

    /// A 16 x 16 scene, two cameras: a bright block that moves from x = 2 to x = `to` over the
    /// first 25 of 40 frames and stays there (x = 12 is "in the box"), with a little noise.
    fn episode(to: usize, noise_seed: u64) -> Episode {
        let mut rng = Rng::new(noise_seed);
        let frames = (0..40)
            .map(|t| {
                let x = if t < 25 { 2 + (to - 2) * t / 25 } else { to };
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
        let verifier = LearnedVerifier { model };
        let placed = verifier.verify(&episode(12, 100), &episode(12, 0));
        let left = verifier.verify(&episode(2, 101), &episode(12, 0));
        let halfway = verifier.verify(&episode(7, 102), &episode(12, 0));
        assert!(placed.admitted(6.0), "{placed:?}");
        assert!(!left.admitted(6.0) && !halfway.admitted(6.0), "{left:?} {halfway:?}");
    }

    #[test]
    fn it_cannot_see_the_world_state_the_outcome_or_the_actions() {
        let verifier = LearnedVerifier { model: LearnedModel::train(&seeds(), &[], &LearnedSettings::default()).unwrap() };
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
        let settings = LearnedSettings { seed: 3, ..LearnedSettings::default() };
        let a = LearnedModel::train(&seeds(), &labelled, &settings).unwrap();
        let b = LearnedModel::train(&seeds(), &labelled, &settings).unwrap();
        let same = |m: &LearnedModel| {
            let mut m = m.clone();
            m.tasks.values_mut().for_each(|t| t.training.secs = 0.0);
            m
        };
        assert_eq!(same(&a), same(&b));
        let other = LearnedModel::train(&seeds(), &labelled, &LearnedSettings { seed: 4, ..settings }).unwrap();
        assert_ne!(same(&a), same(&other), "the augmentation follows its seed");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.json");
        a.save(&path).unwrap();
        assert_eq!(LearnedModel::load(&path).unwrap(), a);
        // A damaged model file is refused, not half used.
        let mut text = std::fs::read_to_string(&path).unwrap();
        text = text.replacen("\"weights\":[", "\"weights\":[1.0,", 1);
        std::fs::write(&path, text).unwrap();
        assert!(LearnedModel::load(&path).unwrap_err().contains("does not fit"));
    }

    #[test]
    fn a_rollout_it_cannot_score_is_never_admitted() {
        let verifier = LearnedVerifier { model: LearnedModel::train(&seeds(), &[], &LearnedSettings::default()).unwrap() };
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
