use std::path::PathBuf;

use s2s_data::{DatasetMetrics, LeRobotDataset};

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
    let Some(metrics) = DatasetMetrics::of(&dataset, |_| true)? else {
        anyhow::bail!("{} has no episodes", args.dir.display());
    };
    let (mean, median) = (&metrics.mean, &metrics.median);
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
            })
        );
        return Ok(());
    }
    println!("{} ({} episodes, action trajectories)", args.dir.display(), metrics.episodes);
    println!("{:<22} {:>12} {:>12}", "metric", "mean", "median");
    println!("{:<22} {:>12.4} {:>12.4}", "total variation", mean.total_variation, median.total_variation);
    println!("{:<22} {:>12.6} {:>12.6}", "mean abs jerk", mean.mean_abs_jerk, median.mean_abs_jerk);
    println!("{:<22} {:>11.3}% {:>11.3}%", "HF power ratio", mean.hf_power_ratio * 100.0, median.hf_power_ratio * 100.0);
    if args.per_episode {
        println!("\n{:>8} {:>12} {:>12} {:>10}", "episode", "TV", "jerk", "HF %");
        for (index, m) in &metrics.per_episode {
            println!("{index:>8} {:>12.4} {:>12.6} {:>9.3}%", m.total_variation, m.mean_abs_jerk, m.hf_power_ratio * 100.0);
        }
    }
    Ok(())
}
