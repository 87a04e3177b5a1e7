//! The reference a rollout is judged against: per task (instruction), the first seed
//! demonstration in episode order that succeeded (a seed recorded without an outcome counts).
//! `s2s verify` and the engine's loop both choose it here.

use s2s_data::{DataError, Episode, LeRobotDataset, Origin};

/// The index of the reference seed of `instruction` in `dataset`, if it has one.
pub fn reference_seed_index(dataset: &LeRobotDataset, instruction: &str) -> Option<u64> {
    dataset
        .episodes()
        .iter()
        .find(|meta| {
            meta.tasks.first().map(String::as_str) == Some(instruction)
                && meta.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed)
                && meta.outcome.as_ref().is_none_or(|o| o.success)
        })
        .map(|meta| meta.episode_index)
}

/// The reference seed of every instruction in `dataset` that has one, read with their video
/// frames when `with_images`.
pub fn reference_seeds(dataset: &LeRobotDataset, with_images: bool) -> Result<Vec<Episode>, DataError> {
    let mut references = Vec::new();
    for instruction in dataset.tasks() {
        if let Some(index) = reference_seed_index(dataset, instruction) {
            references.push(dataset.read_episode(index, with_images)?);
        }
    }
    Ok(references)
}
