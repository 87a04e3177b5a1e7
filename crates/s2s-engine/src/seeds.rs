//! The seed demonstrations of a task (the paper's D_seed): 4 by the scripted expert, or the
//! episodes of a LeRobotDataset a person recorded ([`seeds_from_dataset`]).
//!
//! Where the 4 seeds start is the seed protocol ([`SeedPlacement`]): at the start area's corners,
//! or at the centres of its four quadrants. A person recording 4 demonstrations spreads them over
//! the workspace; which spread serves the loop better is measured in docs/EXPERIMENTS.md ("Where the seeds
//! start").

use std::path::Path;
use std::sync::Arc;

use s2s_data::{DatasetFeatures, Episode, LeRobotDataset, Origin, Provenance};
use s2s_sim::task::StartArea;
use s2s_sim::{EnvPool, EpisodeRequest, ExpertController, PoolConfig, Rng, SimError, SimModel, run_episodes};
use serde::{Deserialize, Serialize};

/// Where the 4 seeds start (run config `seed-starts`, `s2s seeds --at`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeedPlacement {
    /// The corners of the start area: the widest spread, but the middle is far from every seed.
    Corners,
    /// The centres of the start area's four quadrants: every start is within half the corner
    /// placement's largest distance of a seed. The default: on the development
    /// grid, over three run seeds, its seeds-only collector and target model made 27/120 and
    /// 20/120 where the corners' made 4/40 and 1/40 (docs/EXPERIMENTS.md, "Where the seeds start").
    #[default]
    Centres,
}

impl SeedPlacement {
    /// The 4 starts, in the order (low x, low y), (high x, low y), (low x, high y), (high x, high y).
    pub fn starts(self, area: &StartArea) -> [[f64; 2]; 4] {
        match self {
            SeedPlacement::Corners => area.corners(),
            SeedPlacement::Centres => [area.lerp(0.25, 0.25), area.lerp(0.75, 0.25), area.lerp(0.25, 0.75), area.lerp(0.75, 0.75)],
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            SeedPlacement::Corners => "corners",
            SeedPlacement::Centres => "centres",
        }
    }
}

impl std::str::FromStr for SeedPlacement {
    type Err = String;

    fn from_str(text: &str) -> Result<SeedPlacement, String> {
        match text {
            "corners" => Ok(SeedPlacement::Corners),
            "centres" => Ok(SeedPlacement::Centres),
            other => Err(format!("unknown seed placement {other:?}: expected \"corners\" or \"centres\"")),
        }
    }
}

/// The 4 seed demonstrations of a task at `placement`, by the scripted expert, with both cameras.
pub fn record_seeds(sim: &Arc<SimModel>, placement: SeedPlacement, image_size: u32, seed: u64, threads: usize) -> Result<Vec<Episode>, SimError> {
    let requests = placement
        .starts(&sim.task.spec.start_area)
        .iter()
        .enumerate()
        .map(|(index, start)| EpisodeRequest {
            start_xy_m: *start,
            seed: Rng::derive(&[seed, 0x5EED, index as u64]),
            provenance: Provenance::unverified(Origin::Seed, None, index as u64, *start),
        })
        .collect();
    let mut pool = EnvPool::new(sim.clone(), PoolConfig { envs: threads, threads, image_size: Some((image_size, image_size)) })?;
    let mut controller = ExpertController::new(sim.clone());
    run_episodes(&mut pool, &mut controller, requests, u32::MAX, |_| {})
}

/// Most episodes read from a seed dataset: seeds are a handful of demonstrations, and each is
/// held decoded in memory while D(0) is written.
pub const MAX_SEED_EPISODES: usize = 64;

/// The seeds of `sim`'s task in the LeRobotDataset v3.0 at `root`: every episode whose task is
/// the task's instruction, checked against what the run records (`expected`: cameras, image
/// size, control rate, state and action) before anything is written, each mismatch a one-line
/// error naming the dataset, the feature and the fix. Nothing is resized or converted: a camera
/// order other than the task's is the one thing taken as it is (the images are put in the task's
/// order). The world state (`s2s.environment_state`, or `observation.environment_state` as an
/// older build or a privileged dataset keeps it) must be the task's, since the
/// loop's rollouts and metrics record it beside the seeds. The episodes become D(0)'s seeds: origin
/// `seed`, their start read from the world state's first frame, their recorded start state and
/// outcome kept where the dataset has them (ours), none otherwise (replay then refuses them).
/// `others` are the instructions of the run's other tasks, whose episodes the dataset may hold.
pub fn seeds_from_dataset(root: &Path, sim: &SimModel, expected: &DatasetFeatures, others: &[&str]) -> Result<Vec<Episode>, crate::EngineError> {
    let bad = |message: String| crate::EngineError::BadInput(format!("seeds {}: {message}", root.display()));
    let dataset = LeRobotDataset::open(root).map_err(|e| bad(e.to_string()))?;
    let have = dataset.features();
    let task = sim.task.name();
    let instruction = sim.task.spec.instruction.as_str();
    let sorted = |names: &[String]| {
        let mut names = names.to_vec();
        names.sort();
        names
    };
    if sorted(&have.cameras) != sorted(&expected.cameras) {
        return Err(bad(format!(
            "its cameras are [{}], task {task} records [{}] (observation.images.<camera>): record the seeds with the task's cameras",
            have.cameras.join(", "),
            expected.cameras.join(", ")
        )));
    }
    if (have.image_width, have.image_height) != (expected.image_width, expected.image_height) {
        return Err(bad(format!(
            "its images are {}x{}, this run records {}x{}: set image-size = {} if that is square, or record the seeds at {} px (nothing is resized)",
            have.image_width, have.image_height, expected.image_width, expected.image_height, have.image_width, expected.image_width
        )));
    }
    if have.fps != expected.fps {
        return Err(bad(format!(
            "it is recorded at {} fps, task {task} is controlled at {} Hz: record the seeds at the task's control rate (nothing is resampled)",
            have.fps, expected.fps
        )));
    }
    let unnamed = |have: &[String], key: &str| have.iter().enumerate().all(|(i, name)| *name == format!("{key}_{i}"));
    for (key, have, want) in [("observation.state", &have.state_names, &expected.state_names), ("action", &have.action_names, &expected.action_names)]
    {
        // A writer that named no element gets `<key>_<i>`: only the width can be checked.
        if have.len() != want.len() || !(unnamed(have, key) || have == want) {
            return Err(bad(format!(
                "its {key} is [{}], task {task}'s robot has [{}]: record the seeds with the task's robot (joint positions in rad, then the gripper opening in m)",
                have.join(", "),
                want.join(", ")
            )));
        }
    }
    // Unnamed world-state values of the task's width are taken in the task's order.
    let world_unnamed = unnamed(&have.environment_state_names, have.world_state.key())
        && have.environment_state_names.len() == expected.environment_state_names.len()
        && !have.environment_state_names.is_empty();
    if have.environment_state_names != expected.environment_state_names && !world_unnamed {
        return Err(bad(if have.environment_state_names.is_empty() {
            format!(
                "it has no world state ({} or {}), which the loop records beside its rollouts: record the seeds in the task's simulation (s2s seeds, or the seed2scale recorder)",
                s2s_data::ENVIRONMENT_STATE,
                s2s_data::OBSERVATION_ENVIRONMENT_STATE
            )
        } else {
            format!(
                "its {} is [{}], task {task}'s is [{}]",
                have.world_state.key(),
                have.environment_state_names.join(", "),
                expected.environment_state_names.join(", ")
            )
        }));
    }
    let metas = dataset.episodes();
    if metas.is_empty() {
        return Err(bad("it holds no episodes: record at least one demonstration (the paper uses 4)".into()));
    }
    if let Some(meta) = metas.iter().find(|m| m.tasks.first().is_none_or(|t| t != instruction && !others.contains(&t.as_str()))) {
        return Err(bad(format!(
            "episode {} is of task {:?}, which is no task of this run (task {task}'s instruction is {instruction:?}): record it with the task's instruction",
            meta.episode_index,
            meta.tasks.first().map_or("", String::as_str)
        )));
    }
    let mine: Vec<u64> = metas.iter().filter(|m| m.tasks.first().is_some_and(|t| t == instruction)).map(|m| m.episode_index).collect();
    if mine.is_empty() {
        return Err(bad(format!("it holds no episode of task {task} (instruction {instruction:?})")));
    }
    if mine.len() > MAX_SEED_EPISODES {
        return Err(bad(format!("it holds {} episodes of task {task}, more than the {MAX_SEED_EPISODES} seeds read", mine.len())));
    }
    // Where each camera of the task's order sits in the dataset's.
    let order: Vec<usize> = expected.cameras.iter().map(|c| have.cameras.iter().position(|h| h == c).unwrap_or(0)).collect();
    let mut seeds = Vec::with_capacity(mine.len());
    for (number, &index) in mine.iter().enumerate() {
        let mut episode = dataset.read_episode(index, true).map_err(|e| bad(e.to_string()))?;
        if episode.is_empty() {
            return Err(bad(format!("episode {index} has no frames")));
        }
        if episode.success() == Some(false) {
            return Err(bad(format!("episode {index} is recorded as failed (s2s/success): seeds are demonstrations of the task done")));
        }
        let finite = |values: &[f32]| values.iter().all(|v| v.is_finite());
        if let Some(step) = episode.frames.iter().position(|f| !(finite(&f.state) && finite(&f.action) && finite(&f.environment_state))) {
            return Err(bad(format!("episode {index} holds a value that is not finite at frame {step}")));
        }
        let start = &episode.frames[0].environment_state[s2s_data::OBJECT_POSITION];
        let start_xy_m = [f64::from(start[0]), f64::from(start[1])];
        let fps = expected.fps as f32;
        for (step, frame) in episode.frames.iter_mut().enumerate() {
            frame.images = order.iter().map(|&i| frame.images[i].clone()).collect();
            frame.timestamp_secs = step as f32 / fps;
        }
        let recorded = &episode.provenance;
        episode.provenance =
            Provenance { initial_state: recorded.initial_state.clone(), ..Provenance::unverified(Origin::Seed, None, number as u64, start_xy_m) };
        episode.task = task.to_string();
        episode.cameras = expected.cameras.clone();
        episode.fps = expected.fps;
        seeds.push(episode);
    }
    Ok(seeds)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seeds of a dataset as our writer stores them (cameras in another order) come back as the
    /// task records them; each way a dataset can differ from the run is one line naming it.
    #[test]
    fn seeds_from_a_dataset_are_checked_against_the_task() {
        let sim = Arc::new(SimModel::load(s2s_sim::Task::load("cylinder-to-box").unwrap()).unwrap());
        let expected = sim.dataset_features(32, 32);
        let recorded = record_seeds(&sim, SeedPlacement::Centres, 32, 7, 2).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, features: DatasetFeatures, episodes: &[Episode]| {
            let root = dir.path().join(name);
            let mut dataset = LeRobotDataset::create(&root, features).unwrap();
            if !episodes.is_empty() {
                dataset.append(episodes).unwrap();
            }
            root
        };
        let mut swapped = expected.clone();
        swapped.cameras.reverse();
        let reversed: Vec<Episode> = recorded
            .iter()
            .map(|e| {
                let mut e = e.clone();
                e.cameras.reverse();
                e.frames.iter_mut().for_each(|f| f.images.reverse());
                e
            })
            .collect();
        let root = write("good", swapped, &reversed);
        let seeds = seeds_from_dataset(&root, &sim, &expected, &[]).unwrap();
        assert_eq!(seeds.len(), 4);
        for (index, (seed, original)) in seeds.iter().zip(&recorded).enumerate() {
            assert_eq!((seed.provenance.origin, seed.provenance.rollout_index, seed.provenance.iteration), (Origin::Seed, index as u64, None));
            assert_eq!(seed.cameras, expected.cameras);
            assert_eq!(seed.actions(), original.actions());
            assert_eq!(seed.provenance.initial_state, original.provenance.initial_state, "our writer keeps the start state: replay works");
            for axis in 0..2 {
                assert!((seed.provenance.start_xy_m[axis] - original.provenance.start_xy_m[axis]).abs() < 1e-4);
            }
            // Each camera's picture is its own (the codec is lossy: compare means).
            for camera in 0..2 {
                let mean = |image: &s2s_data::Image| image.rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / image.rgb.len() as f64;
                let (ours, theirs) = (mean(&seed.frames[0].images[camera]), mean(&original.frames[0].images[camera]));
                assert!((ours - theirs).abs() < 3.0, "camera {camera}: {ours} against {theirs}");
            }
        }
        let one = &recorded[..1];
        let mut fps = expected.clone();
        fps.fps = 30;
        let at_30: Vec<Episode> = one.iter().map(|e| Episode { fps: 30, ..e.clone() }).collect();
        let mut arm = expected.clone();
        arm.action_names.pop();
        let short: Vec<Episode> = one
            .iter()
            .map(|e| {
                let mut e = e.clone();
                e.frames.iter_mut().for_each(|f| {
                    f.action.pop();
                });
                e
            })
            .collect();
        let mut top = expected.clone();
        top.cameras = vec!["top".into(), "wrist".into()];
        let renamed: Vec<Episode> = one.iter().map(|e| Episode { cameras: top.cameras.clone(), ..e.clone() }).collect();
        let mut small = expected.clone();
        (small.image_width, small.image_height) = (16, 16);
        let shrunk: Vec<Episode> = one
            .iter()
            .map(|e| {
                let mut e = e.clone();
                e.frames.iter_mut().for_each(|f| f.images = vec![s2s_data::Image::black(16, 16); 2]);
                e
            })
            .collect();
        let other_task: Vec<Episode> = one.iter().map(|e| Episode { instruction: "stack the cans".into(), ..e.clone() }).collect();
        let failed: Vec<Episode> = one
            .iter()
            .map(|e| {
                let mut e = e.clone();
                e.outcome.as_mut().unwrap().success = false;
                e
            })
            .collect();
        let mut blind = expected.clone();
        blind.environment_state_names.clear();
        let unseen: Vec<Episode> = one
            .iter()
            .map(|e| {
                let mut e = e.clone();
                e.frames.iter_mut().for_each(|f| f.environment_state.clear());
                e
            })
            .collect();
        let cases: [(&str, DatasetFeatures, &[Episode], &str); 8] = [
            ("camera", top, &renamed, "its cameras are [top, wrist], task cylinder-to-box records [front, wrist]"),
            ("size", small, &shrunk, "its images are 16x16, this run records 32x32"),
            ("fps", fps, &at_30, "recorded at 30 fps, task cylinder-to-box is controlled at 15 Hz"),
            ("action", arm, &short, "its action is [joint1"),
            ("world", blind, &unseen, "it has no world state (s2s.environment_state or observation.environment_state)"),
            ("empty", expected.clone(), &[], "it holds no episodes"),
            ("task", expected.clone(), &other_task, "episode 0 is of task \"stack the cans\", which is no task of this run"),
            ("failed", expected.clone(), &failed, "episode 0 is recorded as failed"),
        ];
        for (name, features, episodes, message) in cases {
            let root = write(name, features, episodes);
            let error = seeds_from_dataset(&root, &sim, &expected, &[]).unwrap_err().to_string();
            assert!(error.contains(message) && error.contains(root.to_str().unwrap()) && !error.contains('\n'), "{name}: {error}");
        }
        // Another task's episodes are taken by that task when the run trains it too.
        let both = write("both", expected.clone(), &[&other_task[..], &recorded[1..2]].concat());
        assert_eq!(seeds_from_dataset(&both, &sim, &expected, &["stack the cans"]).unwrap().len(), 1);
    }

    #[test]
    fn centres_halve_the_farthest_distance_to_a_seed() {
        let area = StartArea { x_min_m: 0.4, x_max_m: 0.62, y_min_m: -0.25, y_max_m: -0.03, rest_z_m: 0.04 };
        let farthest = |placement: SeedPlacement| {
            let seeds = placement.starts(&area);
            let mut worst: f64 = 0.0;
            for i in 0..=100 {
                for j in 0..=100 {
                    let p = area.lerp(i as f64 / 100.0, j as f64 / 100.0);
                    let nearest = seeds.iter().map(|s| ((s[0] - p[0]).powi(2) + (s[1] - p[1]).powi(2)).sqrt()).fold(f64::INFINITY, f64::min);
                    worst = worst.max(nearest);
                }
            }
            worst
        };
        let corners = farthest(SeedPlacement::Corners);
        let centres = farthest(SeedPlacement::Centres);
        assert!((corners - 0.22 * std::f64::consts::SQRT_2 / 2.0).abs() < 1e-9, "{corners}");
        assert!((centres - corners / 2.0).abs() < 1e-9, "{centres}");
        // Every seed lies inside the area.
        for s in SeedPlacement::Centres.starts(&area) {
            assert!((area.x_min_m..=area.x_max_m).contains(&s[0]) && (area.y_min_m..=area.y_max_m).contains(&s[1]));
        }
    }
}
