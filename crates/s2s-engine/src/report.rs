//! `report.json`, `report.md` and `plots/success.svg` of a run, regenerated after every
//! iteration from the run's own figures.

use std::fmt::Write as _;
use std::path::Path;

use s2s_data::TrajectoryMetrics;
use s2s_data::lerobot::write_atomic;
use serde::{Deserialize, Serialize};

use crate::EngineError;
use crate::config::RunConfig;

/// One task's figures in one iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskIteration {
    pub iteration: u32,
    pub task: String,
    /// Collector success on the evaluation grid (trained on D(iteration)).
    pub success_rate: f64,
    pub rollouts: u32,
    pub admitted: u32,
    /// Rollouts that met the task predicate.
    pub rollout_successes: u32,
    /// Of the admitted rollouts, the fraction that truly succeeded (when the verifier is not
    /// the oracle).
    pub verifier_precision: Option<f64>,
    /// Trajectory metrics (means) of the admitted rollouts.
    pub admitted_metrics: Option<TrajectoryMetrics>,
    /// Episodes of this task in D(iteration + 1) (D(iteration) for the last iteration).
    pub dataset_episodes: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationReport {
    pub iteration: u32,
    /// All episodes in the dataset after this iteration's admissions.
    pub dataset_episodes: u64,
    pub tasks: Vec<TaskIteration>,
    /// Seconds per stage (train, eval, rollouts).
    pub stage_secs: Vec<(String, f64)>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub config: RunConfig,
    pub iterations: Vec<IterationReport>,
    /// The target model's success trained on the seeds alone and on the curated data.
    #[serde(default)]
    pub target: Vec<crate::run::TargetRow>,
    /// The compute-matched baseline's success (empty unless the run trains it).
    #[serde(default)]
    pub baseline: Vec<crate::run::BaselineRow>,
    /// Every model's success on the held-out starts (empty with `held-out-episodes = 0`).
    #[serde(default)]
    pub held_out: Vec<crate::run::HeldOutRow>,
    /// The run this one was forked from (`s2s run --fork`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fork: Option<crate::run::ForkOrigin>,
}

/// The number of grid points a run evaluates a task on (its `eval-episodes`, or the whole grid),
/// looked up once; unknown where the task cannot be loaded. Reports keep rates; this turns them
/// back into counts for intervals and pools.
#[derive(Debug, Clone, Copy)]
pub(crate) struct GridSize(Option<u64>);

impl GridSize {
    pub(crate) fn of(config: &RunConfig, task: &str) -> GridSize {
        let grid = s2s_sim::Task::load(task).ok().map(|task| task.evaluation_grid().len() as u64);
        GridSize(grid.map(|grid| config.eval_episodes.map_or(grid, |n| u64::from(n).min(grid))).filter(|&n| n > 0))
    }

    /// A grid success rate as (successes, episodes): the rate times the episodes, rounded.
    pub(crate) fn counts(self, rate: f64) -> Option<(u64, u64)> {
        self.0.map(|n| ((rate * n as f64).round() as u64, n))
    }

    /// The rate's Wilson 95 % interval, or the rate itself where the episodes are unknown.
    pub(crate) fn interval(self, rate: f64) -> (f64, f64) {
        self.counts(rate).map_or((rate, rate), |(k, n)| crate::evaluation::wilson_95(k as usize, n as usize))
    }
}

impl Report {
    pub fn new(config: RunConfig) -> Self {
        Report { config, iterations: Vec::new(), target: Vec::new(), baseline: Vec::new(), held_out: Vec::new(), fork: None }
    }

    /// Rows for report.json's `iterations` (one per iteration and task).
    pub fn rows(&self) -> Vec<serde_json::Value> {
        self.iterations
            .iter()
            .flat_map(|it| {
                it.tasks.iter().map(move |t| {
                    let acceptance = if t.rollouts > 0 { Some(f64::from(t.admitted) / f64::from(t.rollouts)) } else { None };
                    serde_json::json!({
                        "iteration": t.iteration,
                        "task": t.task,
                        "rollouts": t.rollouts,
                        "admitted": t.admitted,
                        "rollout_successes": t.rollout_successes,
                        "acceptance_rate": acceptance,
                        "verifier_precision": t.verifier_precision,
                        "dataset_episodes": t.dataset_episodes,
                        "dataset_episodes_total": it.dataset_episodes,
                        "success_rate": t.success_rate,
                        "admitted_metrics": t.admitted_metrics,
                        "stage_secs": it.stage_secs,
                    })
                })
            })
            .collect()
    }

    pub fn write(&self, root: &Path) -> Result<(), EngineError> {
        let held_out: Vec<serde_json::Value> = self
            .held_out
            .iter()
            .map(|row| {
                let n = row.episodes as usize;
                serde_json::json!({
                    "model": row.model, "task": row.task, "successes": row.successes, "episodes": row.episodes,
                    "success_rate": row.successes as f64 / n.max(1) as f64,
                    "wilson_95": crate::evaluation::wilson_95(row.successes as usize, n),
                })
            })
            .collect();
        let mut json = serde_json::json!({
            "config": self.config, "iterations": self.rows(), "target": self.target, "baseline": self.baseline, "held_out": held_out,
        });
        if let Some(fork) = &self.fork {
            json["fork"] = serde_json::json!(fork);
        }
        write_atomic(&root.join("report.json"), &serde_json::to_vec_pretty(&json).expect("serialises"))?;
        let plots = root.join("plots");
        std::fs::create_dir_all(&plots).map_err(|e| EngineError::io(&plots, e))?;
        write_atomic(&plots.join("success.svg"), self.svg().as_bytes())?;
        write_atomic(&root.join("report.md"), self.markdown().as_bytes())?;
        Ok(())
    }

    /// A success rate on a task's grid as `k/n = x% [low, high]` (Wilson 95 %), or `x%` where
    /// the number of grid episodes is unknown (a task that no longer loads).
    fn grid_rate(&self, task: &str, rate: f64) -> String {
        match GridSize::of(&self.config, task).counts(rate) {
            Some((k, n)) => {
                let (low, high) = crate::evaluation::wilson_95(k as usize, n as usize);
                format!("{k}/{n} = {:.1}% [{:.1}, {:.1}]", rate * 100.0, low * 100.0, high * 100.0)
            }
            None => format!("{:.1}%", rate * 100.0),
        }
    }

    /// The table of report.md (also what README embeds).
    pub fn table(&self) -> String {
        let mut out = String::from(
            "| iteration | task | collector success (grid, Wilson 95 %) | rollouts | admitted | rollout successes | verifier precision | dataset episodes |\n|---|---|---|---|---|---|---|---|\n",
        );
        for it in &self.iterations {
            for t in &it.tasks {
                let _ = writeln!(
                    out,
                    "| {} | {} | {} | {} | {} | {} | {} | {} |",
                    t.iteration,
                    t.task,
                    self.grid_rate(&t.task, t.success_rate),
                    t.rollouts,
                    t.admitted,
                    t.rollout_successes,
                    t.verifier_precision.map_or("-".to_string(), |p| format!("{:.2}", p)),
                    t.dataset_episodes
                );
            }
        }
        out
    }

    /// report.md.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let starts = match c.rollout_starts {
            crate::starts::StartSampling::Uniform => "uniform".to_string(),
            crate::starts::StartSampling::Frontier => format!("frontier ({} within {} mm of D's starts)", c.frontier_fraction, c.frontier_radius_mm),
        };
        let budget = if c.train_epochs > 0.0 {
            format!("at least {} training steps and {} epochs", c.train_steps, c.train_epochs)
        } else {
            format!("{} training steps", c.train_steps)
        };
        let first = c.first_train_steps.map_or(String::new(), |steps| format!(" ({steps} at iteration 0)"));
        let starts = if c.explore().is_active() {
            format!("{starts}, {} of them with the reach shifted up to {} mm until the grasp", c.explore_fraction, c.explore_radius_mm)
        } else {
            starts
        };
        let training = format!("{budget} per iteration{first}, {}", if c.warm_start { "warm-started" } else { "from scratch" });
        let mut out = format!(
            "# seed2scale run\n\ntasks {:?}, verifier `{}`, gamma {}, {} iterations, {} rollouts per task per iteration, seeds at the {}, rollout starts {starts}, preset `{}`, {training}, seed {}.\n\n![success rate and dataset size](plots/success.svg)\n\n",
            c.tasks,
            c.verifier,
            c.gamma,
            c.iterations,
            c.rollouts_per_iteration,
            c.seed_starts.name(),
            c.preset,
            c.seed
        );
        if let Some(fork) = &self.fork {
            let _ = writeln!(
                out,
                "Forked from `{}` at iteration {}: iterations before it and iteration {}'s training and evaluation are that run's (copied); from iteration {}'s rollouts on, everything is this run's.\n",
                fork.from.display(),
                fork.at,
                fork.at,
                fork.at
            );
        }
        out.push_str(&self.table());
        if !self.baseline.is_empty() {
            out.push_str(&self.baseline_table());
        }
        if !self.target.is_empty() {
            out.push_str(&self.target_table());
        }
        if !self.held_out.is_empty() {
            out.push_str(&self.held_out_table());
        }
        out.push_str("\n## Stage times (s)\n\n| iteration | stage | seconds |\n|---|---|---|\n");
        for it in &self.iterations {
            for (stage, secs) in &it.stage_secs {
                let _ = writeln!(out, "| {} | {stage} | {secs:.0} |", it.iteration);
            }
        }
        out
    }

    /// Every model on the held-out starts, with Wilson 95 % intervals.
    pub fn held_out_table(&self) -> String {
        let mut out = format!(
            "\n## Held-out evaluation ({} starts per task, never used for rollouts, training or settings)\n\n| model | task | success | Wilson 95 % |\n|---|---|---|---|\n",
            self.config.held_out_episodes
        );
        for row in &self.held_out {
            let (low, high) = crate::evaluation::wilson_95(row.successes as usize, row.episodes as usize);
            let rate = row.successes as f64 / row.episodes.max(1) as f64;
            let _ = writeln!(
                out,
                "| {} | {} | {}/{} = {:.1}% | {:.1}-{:.1}% |",
                row.model,
                row.task,
                row.successes,
                row.episodes,
                rate * 100.0,
                low * 100.0,
                high * 100.0
            );
        }
        out
    }

    /// The compute-matched baseline beside the loop's final collector.
    pub fn baseline_table(&self) -> String {
        let mut out = String::from(
            "\n## Compute-matched baseline: the collector on the 4 seeds alone, as many steps as the loop's\n\n| task | steps | seeds only | the loop's final collector |\n|---|---|---|---|\n",
        );
        let last = self.iterations.last();
        for row in &self.baseline {
            let looped =
                last.and_then(|it| it.tasks.iter().find(|t| t.task == row.task)).map_or("-".to_string(), |t| self.grid_rate(&t.task, t.success_rate));
            let _ = writeln!(out, "| {} | {} | {} | {looped} |", row.task, row.steps, self.grid_rate(&row.task, row.success_rate));
        }
        out
    }

    /// Table I: the target model trained on the seeds alone and on the curated data, beside the
    /// paper's averages (SmolVLA, 4 seeds -> Seed2Scale data).
    pub fn target_table(&self) -> String {
        let target = &self.config.target;
        let budget = if target.epochs > 0.0 {
            format!("at least {} steps and {} passes over each training's data", target.steps, target.epochs)
        } else {
            format!("{} steps", target.steps)
        };
        // Which weights the checkpoints hold: the training's moving average, or its last step.
        let weights = if target.ema_decay > 0.0 { format!("weight average {}", target.ema_decay) } else { "last step's weights".to_string() };
        let mut out = format!(
            "\n## Table I: the target model ({} preset, {budget}, flow matching, noise scale {}, {weights})\n\n| task | trained on the 4 seeds | trained on the curated data |\n|---|---|---|\n",
            target.preset, target.noise_scale
        );
        // The steps each training made, where the report knows them.
        let steps = |n: u64| if n > 0 { format!(" ({n} steps)") } else { String::new() };
        for row in &self.target {
            let _ = writeln!(
                out,
                "| {} | {}{} | {}{} |",
                row.task,
                self.grid_rate(&row.task, row.seeds_only),
                steps(row.seeds_only_steps),
                self.grid_rate(&row.task, row.curated),
                steps(row.curated_steps)
            );
        }
        out.push_str("| (the paper, SmolVLA, mean of its tasks) | 22.18% | 68.57% |\n");
        out
    }

    /// Success rate per task (left axis, %) and dataset size (right axis) per iteration.
    pub fn svg(&self) -> String {
        let (width, height, margin) = (640.0, 360.0, 56.0);
        let plot_w = width - 2.0 * margin;
        let plot_h = height - 2.0 * margin;
        let n = self.iterations.len().max(2) as f64 - 1.0;
        let max_size = self.iterations.iter().map(|i| i.dataset_episodes).max().unwrap_or(1).max(1) as f64;
        let x = |i: f64| margin + plot_w * i / n;
        let y_rate = |r: f64| margin + plot_h * (1.0 - r);
        let y_size = |s: f64| margin + plot_h * (1.0 - s / max_size);
        let mut svg = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
        );
        let _ = writeln!(svg, "<rect x=\"{margin}\" y=\"{margin}\" width=\"{plot_w}\" height=\"{plot_h}\" fill=\"none\" stroke=\"#888\"/>");
        for tick in 0..=4 {
            let r = f64::from(tick) / 4.0;
            let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{:.0}%</text>", margin - 6.0, y_rate(r) + 4.0, r * 100.0);
            let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\">{:.0}</text>", width - margin + 6.0, y_size(r * max_size) + 4.0, r * max_size);
        }
        for (i, it) in self.iterations.iter().enumerate() {
            let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>", x(i as f64), height - margin + 18.0, it.iteration);
        }
        let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">iteration</text>", width / 2.0, height - 12.0);
        let _ = writeln!(
            svg,
            "<text x=\"{margin}\" y=\"{}\">collector success on the evaluation grid (lines) and dataset episodes (bars)</text>",
            margin - 16.0
        );
        let bar_w = plot_w / (n + 1.0) * 0.35;
        for (i, it) in self.iterations.iter().enumerate() {
            let top = y_size(it.dataset_episodes as f64);
            let _ = writeln!(
                svg,
                "<rect x=\"{}\" y=\"{top}\" width=\"{bar_w}\" height=\"{}\" fill=\"#c8d7ea\"/>",
                x(i as f64) - bar_w / 2.0,
                margin + plot_h - top
            );
        }
        let colours = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd"];
        let mut tasks: Vec<String> = self.iterations.iter().flat_map(|i| i.tasks.iter().map(|t| t.task.clone())).collect();
        tasks.sort();
        tasks.dedup();
        for (k, task) in tasks.iter().enumerate() {
            let colour = colours[k % colours.len()];
            let points: Vec<(f64, f64)> = self
                .iterations
                .iter()
                .enumerate()
                .filter_map(|(i, it)| it.tasks.iter().find(|t| &t.task == task).map(|t| (x(i as f64), y_rate(t.success_rate))))
                .collect();
            let path: Vec<String> = points.iter().map(|(px, py)| format!("{px:.1},{py:.1}")).collect();
            let _ = writeln!(svg, "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\"/>", path.join(" "));
            for (px, py) in &points {
                let _ = writeln!(svg, "<circle cx=\"{px:.1}\" cy=\"{py:.1}\" r=\"3.5\" fill=\"{colour}\"/>");
            }
            let _ = writeln!(svg, "<text x=\"{}\" y=\"{}\" fill=\"{colour}\">{task}</text>", margin + 8.0, margin + 16.0 + 14.0 * k as f64);
        }
        svg.push_str("</svg>\n");
        svg
    }
}
