//! The paper's trajectory-quality metrics, computed on action (joint) trajectories: rows are
//! time steps, columns joints. Lower is smoother for all three.

/// Total variation: (1/N) sum_j sum_{t>=2} |a_j(t) - a_j(t-1)|.
pub fn total_variation(trajectory: &[Vec<f64>]) -> f64 {
    let joints = joint_count(trajectory);
    if joints == 0 || trajectory.len() < 2 {
        return 0.0;
    }
    let sum: f64 = trajectory.windows(2).map(|pair| (0..joints).map(|j| (pair[1][j] - pair[0][j]).abs()).sum::<f64>()).sum();
    sum / joints as f64
}

/// Mean absolute jerk by third-order differences:
/// (1/((T-3) N)) sum_j sum_{t>=4} |a_j(t) - 3 a_j(t-1) + 3 a_j(t-2) - a_j(t-3)|.
pub fn mean_abs_jerk(trajectory: &[Vec<f64>]) -> f64 {
    let joints = joint_count(trajectory);
    let steps = trajectory.len();
    if joints == 0 || steps < 4 {
        return 0.0;
    }
    let sum: f64 = trajectory.windows(4).map(|w| (0..joints).map(|j| (w[3][j] - 3.0 * w[2][j] + 3.0 * w[1][j] - w[0][j]).abs()).sum::<f64>()).sum();
    sum / ((steps - 3) * joints) as f64
}

/// High-frequency power ratio: per joint, the power of the DFT bins at or above half the
/// Nyquist frequency over the power of all non-DC bins up to Nyquist; averaged over joints.
/// A fraction in [0, 1] (the paper prints it as a percentage). Joints with no non-DC power
/// (constant signals) count as 0.
pub fn hf_power_ratio(trajectory: &[Vec<f64>]) -> f64 {
    let joints = joint_count(trajectory);
    let steps = trajectory.len();
    if joints == 0 || steps < 4 {
        return 0.0;
    }
    let nyquist_bin = steps / 2;
    let mut total_ratio = 0.0;
    for j in 0..joints {
        let signal: Vec<f64> = trajectory.iter().map(|row| row[j]).collect();
        let (mut high, mut all) = (0.0, 0.0);
        for k in 1..=nyquist_bin {
            let power = dft_power(&signal, k);
            all += power;
            // f_k >= f_max / 2  <=>  k / T >= 1 / 4.
            if 4 * k >= steps {
                high += power;
            }
        }
        if all > 1e-20 {
            total_ratio += high / all;
        }
    }
    total_ratio / joints as f64
}

fn dft_power(signal: &[f64], k: usize) -> f64 {
    let n = signal.len() as f64;
    let (mut re, mut im) = (0.0, 0.0);
    for (t, value) in signal.iter().enumerate() {
        let angle = -2.0 * std::f64::consts::PI * (k as f64) * (t as f64) / n;
        re += value * angle.cos();
        im += value * angle.sin();
    }
    re * re + im * im
}

fn joint_count(trajectory: &[Vec<f64>]) -> usize {
    trajectory.first().map_or(0, Vec::len)
}

/// The three metrics of one trajectory.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrajectoryMetrics {
    pub total_variation: f64,
    pub mean_abs_jerk: f64,
    pub hf_power_ratio: f64,
}

impl TrajectoryMetrics {
    pub fn of(trajectory: &[Vec<f64>]) -> Self {
        TrajectoryMetrics {
            total_variation: total_variation(trajectory),
            mean_abs_jerk: mean_abs_jerk(trajectory),
            hf_power_ratio: hf_power_ratio(trajectory),
        }
    }
}

/// The metrics of a dataset's action trajectories: each episode's, and their means and medians.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DatasetMetrics {
    pub episodes: usize,
    pub mean: TrajectoryMetrics,
    pub median: TrajectoryMetrics,
    pub per_episode: Vec<(u64, TrajectoryMetrics)>,
}

impl DatasetMetrics {
    /// The metrics of the episodes of `dataset` that `keep` selects (each data file read once);
    /// `None` when it selects none.
    pub fn of(dataset: &crate::LeRobotDataset, keep: impl Fn(&crate::EpisodeMeta) -> bool) -> Result<Option<DatasetMetrics>, crate::DataError> {
        let wanted: std::collections::BTreeSet<u64> = dataset.episodes().iter().filter(|e| keep(e)).map(|e| e.episode_index).collect();
        let files: std::collections::BTreeSet<(u64, u64)> =
            dataset.episodes().iter().filter(|e| wanted.contains(&e.episode_index)).map(|e| (e.data_chunk_index, e.data_file_index)).collect();
        let mut per_episode = Vec::new();
        for (chunk, file) in files {
            for (episode_index, frames) in dataset.read_data_file(chunk, file)? {
                if wanted.contains(&episode_index) {
                    let actions: Vec<Vec<f64>> = frames.action.iter().map(|row| row.iter().map(|&v| f64::from(v)).collect()).collect();
                    per_episode.push((episode_index, TrajectoryMetrics::of(&actions)));
                }
            }
        }
        per_episode.sort_by_key(|(index, _)| *index);
        if per_episode.is_empty() {
            return Ok(None);
        }
        let column = |pick: fn(&TrajectoryMetrics) -> f64| -> (f64, f64) {
            let mut values: Vec<f64> = per_episode.iter().map(|(_, m)| pick(m)).collect();
            values.sort_by(f64::total_cmp);
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            let mid = values.len() / 2;
            let median = if values.len().is_multiple_of(2) { 0.5 * (values[mid - 1] + values[mid]) } else { values[mid] };
            (mean, median)
        };
        let (tv, jerk, hf) = (column(|m| m.total_variation), column(|m| m.mean_abs_jerk), column(|m| m.hf_power_ratio));
        Ok(Some(DatasetMetrics {
            episodes: per_episode.len(),
            mean: TrajectoryMetrics { total_variation: tv.0, mean_abs_jerk: jerk.0, hf_power_ratio: hf.0 },
            median: TrajectoryMetrics { total_variation: tv.1, mean_abs_jerk: jerk.1, hf_power_ratio: hf.1 },
            per_episode,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn column(values: impl Iterator<Item = f64>) -> Vec<Vec<f64>> {
        values.map(|v| vec![v]).collect()
    }

    #[test]
    fn total_variation_of_a_ramp_and_a_zigzag() {
        // A ramp from 0 to 1 over 11 samples changes by exactly 1 in total.
        let ramp = column((0..=10).map(|t| f64::from(t) / 10.0));
        assert!((total_variation(&ramp) - 1.0).abs() < 1e-12);
        // Two joints: a zigzag of amplitude 1 over 5 steps (TV 4) and a constant (TV 0): mean 2.
        let two: Vec<Vec<f64>> = (0..5).map(|t| vec![f64::from(t % 2), 3.0]).collect();
        assert!((total_variation(&two) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn jerk_of_polynomials() {
        // Third differences of a quadratic vanish; of t^3 they are exactly 6.
        let quadratic = column((0..20).map(|t| 0.5 * f64::from(t).powi(2)));
        assert!(mean_abs_jerk(&quadratic).abs() < 1e-9);
        let cubic = column((0..20).map(|t| f64::from(t).powi(3)));
        assert!((mean_abs_jerk(&cubic) - 6.0).abs() < 1e-9);
        // Alternating +-1: third difference is +-8 at every step.
        let alternating = column((0..10).map(|t| if t % 2 == 0 { 1.0 } else { -1.0 }));
        assert!((mean_abs_jerk(&alternating) - 8.0).abs() < 1e-12);
    }

    #[test]
    fn hf_ratio_of_pure_tones() {
        let steps = 64;
        let tone = |bin: f64| column((0..steps).map(move |t| (2.0 * std::f64::consts::PI * bin * f64::from(t) / f64::from(steps)).sin()));
        // A tone at bin 3 (well below the cutoff bin 16) has no high-frequency power.
        assert!(hf_power_ratio(&tone(3.0)) < 1e-12);
        // A tone at bin 24 (above the cutoff) has all of it.
        assert!((hf_power_ratio(&tone(24.0)) - 1.0).abs() < 1e-12);
        // Equal-amplitude tones at bins 4 and 20: half the power is high.
        let mixed: Vec<Vec<f64>> = tone(4.0).iter().zip(tone(20.0)).map(|(a, b)| vec![a[0] + b[0]]).collect();
        assert!((hf_power_ratio(&mixed) - 0.5).abs() < 1e-9);
    }
}
