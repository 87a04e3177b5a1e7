use std::path::PathBuf;

use s2s_data::{DatasetMetrics, GraspMetrics, LeRobotDataset};

#[derive(clap::Args)]
pub struct Args {
    /// Dataset directory.
    dir: PathBuf,
    /// Also print each episode's metrics.
    #[arg(long)]
    per_episode: bool,
    /// Print one JSON object: dataset means, medians and the per-episode list.
    #[arg(long)]
    json: bool,
    /// Where the seed episodes are, for how far each grasp is pulled toward the nearest seed's
    /// start (default: the seed episodes of DIR itself, if it has any). Read only.
    #[arg(long)]
    seeds: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let dataset = LeRobotDataset::open(&args.dir)?;
    let seed_starts = match &args.seeds {
        Some(dir) => seed_starts(&LeRobotDataset::open(dir)?),
        None => seed_starts(&dataset),
    };
    if let Some(dir) = &args.seeds
        && seed_starts.is_empty()
    {
        return Err(super::bad_input(format!("--seeds {}: no episode of origin seed with a recorded start", dir.display())));
    }
    // Each data file read once: the actions for the trajectory metrics, with the environment
    // states for the grasps.
    let files: std::collections::BTreeSet<(u64, u64)> = dataset.episodes().iter().map(|e| (e.data_chunk_index, e.data_file_index)).collect();
    let mut frames = std::collections::BTreeMap::new();
    for (chunk, file) in files {
        frames.extend(dataset.read_data_file(chunk, file)?);
    }
    let per_episode = frames.iter().map(|(&index, f)| (index, s2s_data::TrajectoryMetrics::of_rows(&f.action))).collect();
    let Some(metrics) = DatasetMetrics::from_episodes(per_episode) else {
        anyhow::bail!("{} has no episodes", args.dir.display());
    };
    let (mean, median) = (&metrics.mean, &metrics.median);
    let grasp = grasp_by_origin(&dataset, &frames, &seed_starts);
    if args.json {
        let episodes: Vec<_> = metrics
            .per_episode
            .iter()
            .map(|(index, m)| serde_json::json!({"episode_index": index, "total_variation": m.total_variation, "mean_abs_jerk": m.mean_abs_jerk, "hf_power_ratio": m.hf_power_ratio}))
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "dataset": args.dir,
                "total_variation": mean.total_variation,
                "mean_abs_jerk": mean.mean_abs_jerk,
                "hf_power_ratio": mean.hf_power_ratio,
                "median": median,
                "episodes": episodes,
                "grasp": grasp.iter().map(|(origin, m)| (origin.clone(), serde_json::to_value(m).expect("metrics serialise"))).collect::<serde_json::Map<_, _>>(),
            })
        );
        return Ok(());
    }
    println!("{} ({} episodes, action trajectories)", args.dir.display(), metrics.episodes);
    println!("{:<22} {:>12} {:>12}", "metric", "mean", "median");
    println!("{:<22} {:>12.4} {:>12.4}", "total variation", mean.total_variation, median.total_variation);
    println!("{:<22} {:>12.6} {:>12.6}", "mean abs jerk", mean.mean_abs_jerk, median.mean_abs_jerk);
    println!("{:<22} {:>11.3}% {:>11.3}%", "HF power ratio", mean.hf_power_ratio * 100.0, median.hf_power_ratio * 100.0);
    if !grasp.is_empty() {
        let mm = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
        println!("\ngrasps (the world state: the simulator's ground truth), by origin");
        println!(
            "{:<20} {:>8} {:>8} {:>10} {:>7} {:>9} {:>17} {:>17} {:>18}",
            "origin", "episodes", "grasped", "offset mm", "p90 mm", "slide mm", "x: gain, scatter", "y: gain, scatter", "toward seed (n)"
        );
        for (origin, m) in &grasp {
            let axis = |i: usize| m.tracking.map_or("-".to_string(), |t| format!("{:.2}, {:.0} mm", t[i].gain, t[i].scatter_mm));
            let pull = m
                .toward_nearest_seed
                .map_or("-".to_string(), |p| format!("{:.2}, {:.0} % ({})", p.median_fraction, p.share_toward * 100.0, p.episodes));
            println!(
                "{origin:<20} {:>8} {:>8} {:>10} {:>7} {:>9} {:>17} {:>17} {:>18}",
                m.episodes,
                m.grasped,
                mm(m.offset_mm_median),
                mm(m.offset_mm_p90),
                mm(m.slide_mm_median),
                axis(0),
                axis(1),
                pull
            );
        }
        if !seed_starts.is_empty() {
            println!(
                "(toward seed: the median fraction of the way from the object's start toward the nearest seed's start at which the gripper closed, \
                 and the share on that side, over the episodes that start at least 10 mm from every seed)"
            );
        }
    }
    if args.per_episode {
        println!("\n{:>8} {:>12} {:>12} {:>10}", "episode", "TV", "jerk", "HF %");
        for (index, m) in &metrics.per_episode {
            println!("{index:>8} {:>12.4} {:>12.6} {:>9.3}%", m.total_variation, m.mean_abs_jerk, m.hf_power_ratio * 100.0);
        }
    }
    Ok(())
}

/// The recorded starts of `dataset`'s seed episodes.
fn seed_starts(dataset: &LeRobotDataset) -> Vec<[f64; 2]> {
    dataset
        .episodes()
        .iter()
        .filter_map(|e| e.provenance.as_ref())
        .filter(|p| p.origin == s2s_data::Origin::Seed && p.start_xy_m.iter().all(|v| v.is_finite()))
        .map(|p| p.start_xy_m)
        .collect()
}

/// [`GraspMetrics`] of the dataset's episodes by origin (seed, expert, collector, ...) and, where
/// recorded, outcome, when its frames record the object's and the tool centre's positions; empty
/// when they do not.
fn grasp_by_origin(
    dataset: &LeRobotDataset,
    frames: &std::collections::BTreeMap<u64, s2s_data::lerobot::EpisodeFrames>,
    seed_starts: &[[f64; 2]],
) -> Vec<(String, GraspMetrics)> {
    // Only a dataset whose environment state names the positions where they are read (this
    // simulator's layout); another's values would be misread.
    let names = &dataset.features().environment_state_names;
    let named = |range: std::ops::Range<usize>, expected: [&str; 3]| names.get(range).is_some_and(|n| n.iter().zip(expected).all(|(a, b)| a == b));
    if !(named(s2s_data::OBJECT_POSITION, ["object_x_m", "object_y_m", "object_z_m"])
        && named(s2s_data::TCP_POSITION, ["tcp_x_m", "tcp_y_m", "tcp_z_m"]))
    {
        return Vec::new();
    }
    let origin_of: std::collections::BTreeMap<u64, String> = dataset
        .episodes()
        .iter()
        .map(|e| {
            let origin = e.provenance.as_ref().map_or("unknown", |p| p.origin.as_str());
            let outcome = match &e.outcome {
                Some(o) if o.success => ", success",
                Some(_) => ", failure",
                None => "",
            };
            (e.episode_index, format!("{origin}{outcome}"))
        })
        .collect();
    let mut by_origin: std::collections::BTreeMap<String, Vec<&s2s_data::lerobot::EpisodeFrames>> = Default::default();
    for (index, episode) in frames {
        by_origin.entry(origin_of.get(index).cloned().unwrap_or_else(|| "unknown".into())).or_default().push(episode);
    }
    by_origin
        .into_iter()
        .map(|(origin, episodes)| {
            let rows = episodes.iter().map(|e| (e.action.as_slice(), e.environment_state.as_slice()));
            (origin, GraspMetrics::with_seeds(rows, seed_starts))
        })
        .collect()
}
