//! Several trained policies acting as one: each predicts a chunk for every input and the
//! ensemble's chunk is their element-wise mean. Collectors trained on the same data under
//! different training seeds disagree more than the data explains (issue 14); averaging their
//! chunks is the usual remedy. This is not temporal ensembling (`EnsembleSettings`), which
//! blends one policy's overlapping chunks over time; an ensemble's chunks are blended over time
//! the same way afterwards.

use std::path::Path;

use s2s_policy::checkpoint::CheckpointMeta;
use s2s_policy::{Policy, PolicyError, PolicyFamily, PolicyInput};

/// Members of one family with the same cameras, image size, state, action and chunk sizes.
pub struct PolicyEnsemble {
    members: Vec<Box<dyn Policy>>,
}

/// Most members an ensemble takes (each costs a forward per query).
pub const MAX_MEMBERS: usize = 16;

impl PolicyEnsemble {
    /// Checks that the members can stand for one another; the error names the first that cannot.
    pub fn new(members: Vec<Box<dyn Policy>>) -> Result<PolicyEnsemble, PolicyError> {
        let Some(first) = members.first() else {
            return Err(PolicyError::Data("an ensemble needs at least one policy".into()));
        };
        if members.len() > MAX_MEMBERS {
            return Err(PolicyError::Data(format!("an ensemble takes at most {MAX_MEMBERS} policies, got {}", members.len())));
        }
        let expected = Shape::of(first.as_ref());
        for member in &members[1..] {
            let found = Shape::of(member.as_ref());
            if found != expected {
                return Err(PolicyError::Checkpoint {
                    path: member.source().to_path_buf(),
                    message: format!(
                        "cannot join an ensemble with {}: it is a {}, the first member a {}",
                        first.source().display(),
                        found.describe(),
                        expected.describe()
                    ),
                });
            }
        }
        Ok(PolicyEnsemble { members })
    }
}

/// What members of one ensemble must share.
#[derive(PartialEq)]
struct Shape {
    family: PolicyFamily,
    cameras: Vec<String>,
    image: (u32, u32),
    state: usize,
    action: usize,
    chunk: usize,
    receding_horizon: Option<usize>,
}

impl Shape {
    fn of(policy: &dyn Policy) -> Shape {
        Shape {
            family: policy.family(),
            cameras: policy.camera_names().to_vec(),
            image: policy.image_size(),
            state: policy.state_dim(),
            action: policy.action_dim(),
            chunk: policy.chunk_len(),
            receding_horizon: policy.receding_horizon(),
        }
    }

    fn describe(&self) -> String {
        let (width, height) = self.image;
        let horizon = self.receding_horizon.map_or(String::new(), |n| format!(", executing {n} actions of each"));
        format!(
            "{} policy, cameras [{}], {width}x{height} images, state/action {}/{}, chunks of {}{horizon}",
            self.family.as_str(),
            self.cameras.join(", "),
            self.state,
            self.action,
            self.chunk
        )
    }
}

/// The element-wise mean of equally long chunks (one list per member, one chunk per input).
fn mean_chunks(per_member: Vec<Vec<Vec<f32>>>) -> Result<Vec<Vec<f32>>, PolicyError> {
    let count = per_member.len() as f32;
    let mut members = per_member.into_iter();
    let Some(mut sum) = members.next() else { return Ok(Vec::new()) };
    for chunks in members {
        if chunks.len() != sum.len() || chunks.iter().zip(&sum).any(|(a, b)| a.len() != b.len()) {
            return Err(PolicyError::Inference("ensemble members returned chunks of different shapes".into()));
        }
        for (total, chunk) in sum.iter_mut().zip(&chunks) {
            for (t, v) in total.iter_mut().zip(chunk) {
                *t += v;
            }
        }
    }
    for chunk in &mut sum {
        for v in chunk.iter_mut() {
            *v /= count;
        }
    }
    Ok(sum)
}

impl Policy for PolicyEnsemble {
    fn family(&self) -> PolicyFamily {
        self.members[0].family()
    }

    /// The first member's (the others were checked to match it in everything an environment
    /// or a controller reads).
    fn meta(&self) -> &CheckpointMeta {
        self.members[0].meta()
    }

    fn predict(&self, inputs: &[PolicyInput]) -> Result<Vec<Vec<f32>>, PolicyError> {
        mean_chunks(self.members.iter().map(|m| m.predict(inputs)).collect::<Result<_, _>>()?)
    }

    fn source(&self) -> &Path {
        self.members[0].source()
    }

    fn receding_horizon(&self) -> Option<usize> {
        self.members[0].receding_horizon()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mean_is_taken_element_wise_per_input() {
        let a = vec![vec![1.0, 2.0], vec![0.0, -4.0]];
        let b = vec![vec![3.0, 6.0], vec![2.0, 0.0]];
        assert_eq!(mean_chunks(vec![a, b]).unwrap(), vec![vec![2.0, 4.0], vec![1.0, -2.0]]);
        assert!(mean_chunks(vec![vec![vec![1.0]], vec![vec![1.0, 2.0]]]).is_err());
        assert!(mean_chunks(vec![vec![vec![1.0]], vec![]]).is_err());
    }

    #[test]
    fn an_empty_ensemble_is_refused() {
        assert!(PolicyEnsemble::new(Vec::new()).is_err());
    }
}
