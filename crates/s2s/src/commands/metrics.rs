use std::path::PathBuf;

use s2s_data::{LeRobotDataset, TrajectoryMetrics};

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
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let dataset = LeRobotDataset::open(&args.dir)?;
    let mut per_episode = Vec::new();
    for chunk_file in dataset.episodes().iter().map(|e| (e.data_chunk_index, e.data_file_index)).collect::<std::collections::BTreeSet<_>>() {
        for (episode_index, frames) in dataset.read_data_file(chunk_file.0, chunk_file.1)? {
            let actions: Vec<Vec<f64>> = frames.action.iter().map(|row| row.iter().map(|&v| f64::from(v)).collect()).collect();
            per_episode.push((episode_index, TrajectoryMetrics::of(&actions)));
        }
    }
    per_episode.sort_by_key(|(index, _)| *index);
    if per_episode.is_empty() {
        anyhow::bail!("{} has no episodes", args.dir.display());
    }
    let column = |pick: fn(&TrajectoryMetrics) -> f64| -> (f64, f64) {
        let mut values: Vec<f64> = per_episode.iter().map(|(_, m)| pick(m)).collect();
        values.sort_by(f64::total_cmp);
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let mid = values.len() / 2;
        let median = if values.len().is_multiple_of(2) { 0.5 * (values[mid - 1] + values[mid]) } else { values[mid] };
        (mean, median)
    };
    let tv = column(|m| m.total_variation);
    let jerk = column(|m| m.mean_abs_jerk);
    let hf = column(|m| m.hf_power_ratio);
    if args.json {
        let episodes: Vec<_> = per_episode
            .iter()
            .map(|(index, m)| serde_json::json!({"episode_index": index, "total_variation": m.total_variation, "mean_abs_jerk": m.mean_abs_jerk, "hf_power_ratio": m.hf_power_ratio}))
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "dataset": args.dir,
                "total_variation": tv.0,
                "mean_abs_jerk": jerk.0,
                "hf_power_ratio": hf.0,
                "median": {"total_variation": tv.1, "mean_abs_jerk": jerk.1, "hf_power_ratio": hf.1},
                "episodes": episodes,
            })
        );
        return Ok(());
    }
    println!("{} ({} episodes, action trajectories)", args.dir.display(), per_episode.len());
    println!("{:<22} {:>12} {:>12}", "metric", "mean", "median");
    println!("{:<22} {:>12.4} {:>12.4}", "total variation", tv.0, tv.1);
    println!("{:<22} {:>12.6} {:>12.6}", "mean abs jerk", jerk.0, jerk.1);
    println!("{:<22} {:>11.3}% {:>11.3}%", "HF power ratio", hf.0 * 100.0, hf.1 * 100.0);
    if args.per_episode {
        println!("\n{:>8} {:>12} {:>12} {:>10}", "episode", "TV", "jerk", "HF %");
        for (index, m) in &per_episode {
            println!("{index:>8} {:>12.4} {:>12.6} {:>9.3}%", m.total_variation, m.mean_abs_jerk, m.hf_power_ratio * 100.0);
        }
    }
    Ok(())
}
