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

    /// [`TrajectoryMetrics::of`] rows of f32, as a dataset stores them.
    pub fn of_rows(rows: &[Vec<f32>]) -> Self {
        let trajectory: Vec<Vec<f64>> = rows.iter().map(|row| row.iter().map(|&v| f64::from(v)).collect()).collect();
        TrajectoryMetrics::of(&trajectory)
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
                    per_episode.push((episode_index, TrajectoryMetrics::of_rows(&frames.action)));
                }
            }
        }
        Ok(DatasetMetrics::from_episodes(per_episode))
    }

    /// The means and medians of episodes' metrics, given as (episode index, metrics); `None`
    /// for none.
    pub fn from_episodes(mut per_episode: Vec<(u64, TrajectoryMetrics)>) -> Option<DatasetMetrics> {
        per_episode.sort_by_key(|(index, _)| *index);
        if per_episode.is_empty() {
            return None;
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
        Some(DatasetMetrics {
            episodes: per_episode.len(),
            mean: TrajectoryMetrics { total_variation: tv.0, mean_abs_jerk: jerk.0, hf_power_ratio: hf.0 },
            median: TrajectoryMetrics { total_variation: tv.1, mean_abs_jerk: jerk.1, hf_power_ratio: hf.1 },
            per_episode,
        })
    }
}

/// How precisely a dataset's episodes grasp, read from `s2s.environment_state` (the
/// simulator's ground truth, not what a camera shows): per episode the grasp offset
/// ([`crate::episode::grasp_offset_xy_m`]) and the slide before the lift, and over the episodes
/// how the grasp point follows the object's start (a least-squares line per axis of grasp point
/// against start: gain 1 and no scatter is a policy that goes where the object is; gain 0 one
/// that goes to the same place whatever it sees).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GraspMetrics {
    /// Episodes read.
    pub episodes: usize,
    /// Of them, those whose gripper closed (and whose environment state names the positions).
    pub grasped: usize,
    pub offset_mm_median: Option<f64>,
    pub offset_mm_p90: Option<f64>,
    pub slide_mm_median: Option<f64>,
    /// Per axis (x, y): the slope of grasp point on the object's start and the residuals'
    /// standard deviation (mm). `None` below 3 grasps or without spread in the starts.
    pub tracking: Option<[Tracking; 2]>,
    /// Given seed starts ([`GraspMetrics::with_seeds`]): how far the grasp point lies from the
    /// object's start toward the nearest seed's start, as a fraction of the way (0: at the
    /// object, 1: at that seed), over the episodes that start at least [`PULL_MIN_DISTANCE_M`]
    /// from every seed. A policy that replays the nearest demonstration instead of going where
    /// the object is scores near 1.
    pub toward_nearest_seed: Option<Pull>,
}

/// How far from every seed an episode must start for [`GraspMetrics::toward_nearest_seed`].
pub const PULL_MIN_DISTANCE_M: f64 = 0.01;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pull {
    /// Episodes measured (far enough from every seed, and grasped).
    pub episodes: usize,
    /// The median fraction of the way toward the nearest seed.
    pub median_fraction: f64,
    /// The share of them whose grasp point lies on the seed's side of the object (fraction > 0).
    pub share_toward: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tracking {
    pub gain: f64,
    pub scatter_mm: f64,
}

impl GraspMetrics {
    /// The grasp metrics of episodes given as (actions, environment states) rows.
    pub fn of<'a>(episodes: impl IntoIterator<Item = (&'a [Vec<f32>], &'a [Vec<f32>])>) -> GraspMetrics {
        GraspMetrics::with_seeds(episodes, &[])
    }

    /// [`GraspMetrics::of`], and with `seed_starts` (the object's start xy of each seed, m) the
    /// pull toward the nearest seed.
    pub fn with_seeds<'a>(episodes: impl IntoIterator<Item = (&'a [Vec<f32>], &'a [Vec<f32>])>, seed_starts: &[[f64; 2]]) -> GraspMetrics {
        let (mut count, mut offsets, mut slides, mut pairs) = (0, Vec::new(), Vec::new(), Vec::new());
        for (actions, states) in episodes {
            count += 1;
            if let Some(slide) = crate::episode::slide_before_lift_m(states.iter().map(Vec::as_slice)) {
                slides.push(slide * 1000.0);
            }
            let Some(at_close) = crate::episode::grasp_frame(actions).and_then(|frame| states.get(frame)) else { continue };
            let Some([dx, dy]) = crate::episode::offset_in(at_close) else { continue };
            offsets.push(dx.hypot(dy) * 1000.0);
            // The grasp point (the tool centre at the close; `offset_in` checked it is there)
            // against the object's start.
            let tcp = &at_close[crate::TCP_POSITION];
            if let Some(start) = states.first().and_then(|s| s.get(crate::OBJECT_POSITION)) {
                pairs.push(([f64::from(start[0]), f64::from(start[1])], [f64::from(tcp[0]), f64::from(tcp[1])]));
            }
        }
        let tracking = (pairs.len() >= 3).then(|| [0, 1].map(|axis| fit(pairs.iter().map(|(s, g)| (s[axis], g[axis]))))).and_then(|t| match t {
            [Some(x), Some(y)] => Some([x, y]),
            _ => None,
        });
        let mut fractions: Vec<f64> = pairs
            .iter()
            .filter_map(|(start, grasp)| {
                let nearest = seed_starts.iter().min_by(|a, b| distance(a, start).total_cmp(&distance(b, start)))?;
                let way = [nearest[0] - start[0], nearest[1] - start[1]];
                let length_sq = way[0] * way[0] + way[1] * way[1];
                (length_sq.sqrt() >= PULL_MIN_DISTANCE_M).then(|| ((grasp[0] - start[0]) * way[0] + (grasp[1] - start[1]) * way[1]) / length_sq)
            })
            .collect();
        let toward_nearest_seed = quantile(&mut fractions, 0.5).map(|median_fraction| Pull {
            episodes: fractions.len(),
            median_fraction,
            share_toward: fractions.iter().filter(|&&f| f > 0.0).count() as f64 / fractions.len() as f64,
        });
        GraspMetrics {
            toward_nearest_seed,
            episodes: count,
            grasped: offsets.len(),
            offset_mm_median: quantile(&mut offsets, 0.5),
            offset_mm_p90: quantile(&mut offsets, 0.9),
            slide_mm_median: quantile(&mut slides, 0.5),
            tracking,
        }
    }
}

fn distance(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Least squares y = a + g x over the points; `None` without spread in x.
fn fit(points: impl Iterator<Item = (f64, f64)>) -> Option<Tracking> {
    let points: Vec<(f64, f64)> = points.collect();
    let n = points.len() as f64;
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx < 1e-12 {
        return None;
    }
    let gain = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let residual: f64 = points.iter().map(|p| (p.1 - my - gain * (p.0 - mx)).powi(2)).sum::<f64>() / n;
    Some(Tracking { gain, scatter_mm: residual.sqrt() * 1000.0 })
}

/// The q-quantile (nearest rank on the sorted values); `None` for none.
fn quantile(values: &mut [f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
    Some(values[rank - 1])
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

    /// An episode that starts with the object at `start` and closes `offset` from it at step 5.
    fn grasp(start: [f32; 2], offset: [f32; 2]) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let actions = (0..10).map(|t| vec![0.0, if t < 5 { 0.08 } else { 0.0 }]).collect();
        let states = (0..10)
            .map(|t| {
                let mut state = vec![0.0; 17];
                state[..3].copy_from_slice(&[start[0], start[1], if t > 7 { 0.05 } else { 0.02 }]);
                state[7..9].copy_from_slice(&[start[0] + offset[0], start[1] + offset[1]]);
                state
            })
            .collect();
        (actions, states)
    }

    #[test]
    fn grasp_metrics_read_offsets_and_how_the_grasp_follows_the_object() {
        // Goes exactly where the object is, 3 mm off in x: gain 1, no scatter, offset 3 mm.
        let precise: Vec<_> = [[0.4, -0.1], [0.5, -0.2], [0.6, -0.15]].iter().map(|&s| grasp(s, [0.003, 0.0])).collect();
        let m = GraspMetrics::of(precise.iter().map(|(a, e)| (a.as_slice(), e.as_slice())));
        assert_eq!((m.episodes, m.grasped), (3, 3));
        assert!((m.offset_mm_median.unwrap() - 3.0).abs() < 1e-3, "{m:?}");
        assert!(m.slide_mm_median.unwrap().abs() < 1e-6, "{m:?}");
        let [x, y] = m.tracking.unwrap();
        assert!((x.gain - 1.0).abs() < 1e-4 && (y.gain - 1.0).abs() < 1e-4 && x.scatter_mm < 1e-3, "{m:?}");
        // Goes to the same place (0.5, -0.15) whatever the start: gain 0.
        let blind: Vec<_> = [[0.4f32, -0.1f32], [0.5, -0.2], [0.6, -0.15]].iter().map(|&s| grasp(s, [0.5 - s[0], -0.15 - s[1]])).collect();
        let m = GraspMetrics::of(blind.iter().map(|(a, e)| (a.as_slice(), e.as_slice())));
        let [x, y] = m.tracking.unwrap();
        assert!(x.gain.abs() < 1e-4 && y.gain.abs() < 1e-4, "{m:?}");
        // A gripper that never closes counts as read, not grasped; two grasps give no line.
        let (mut actions, states) = grasp([0.5, -0.1], [0.0, 0.0]);
        actions.iter_mut().for_each(|a| a[1] = 0.08);
        let rows = [(actions, states), precise[0].clone(), precise[1].clone()];
        let m = GraspMetrics::of(rows.iter().map(|(a, e)| (a.as_slice(), e.as_slice())));
        assert_eq!((m.episodes, m.grasped, m.tracking, m.toward_nearest_seed), (3, 2, None, None));
        // Toward the nearest seed: the blind policy goes to (0.5, -0.15); with a seed there it
        // goes all the way to it from every start (fraction 1), the precise one not at all.
        let seeds = [[0.5, -0.15], [0.9, 0.9]];
        let pull = GraspMetrics::with_seeds(blind.iter().map(|(a, e)| (a.as_slice(), e.as_slice())), &seeds).toward_nearest_seed.unwrap();
        assert_eq!(pull.episodes, 3);
        assert!((pull.median_fraction - 1.0).abs() < 1e-4 && pull.share_toward == 1.0, "{pull:?}");
        let pull = GraspMetrics::with_seeds(precise.iter().map(|(a, e)| (a.as_slice(), e.as_slice())), &seeds).toward_nearest_seed.unwrap();
        assert!(pull.median_fraction.abs() < 0.1, "{pull:?}");
    }
}
