//! `s2s sweep`: one run configuration under several run seeds, each an ordinary run in
//! `SWEEP_DIR/seed-S` (so it resumes like one, and a finished run is reused as it is), then the
//! mean and the spread over the seeds of every figure, in `sweep.json` and `sweep.md`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use s2s_data::lerobot::write_atomic;
use serde::Serialize;

use crate::config::RunConfig;
use crate::evaluation::wilson_95;
use crate::report::{GridSize, Report};
use crate::run::Event;
use crate::{EngineError, run};

/// Mean, sample standard deviation, minimum and maximum of one figure over the seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spread {
    pub mean: f64,
    /// Sample standard deviation (n − 1); 0 for one seed.
    pub std: f64,
    pub min: f64,
    pub max: f64,
    /// Each seed's value, in the sweep's seed order.
    pub values: Vec<f64>,
    /// For a success rate: every seed's episodes taken together, with their Wilson interval.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pooled: Option<Pooled>,
}

/// Successes over all the seeds' episodes of one evaluation, and the Wilson 95 % interval.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pooled {
    pub successes: u64,
    pub episodes: u64,
    pub low: f64,
    pub high: f64,
}

impl Spread {
    pub fn of(values: &[f64]) -> Spread {
        let n = values.len().max(1) as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = if values.len() > 1 { (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Spread { mean, std, min, max, values: values.to_vec(), pooled: None }
    }

    /// The spread of success rates given as (successes, episodes) per seed, and their pool.
    pub fn of_counts(counts: &[(u64, u64)]) -> Spread {
        let rates: Vec<f64> = counts.iter().map(|&(k, n)| k as f64 / n.max(1) as f64).collect();
        let (successes, episodes) = counts.iter().fold((0, 0), |(k, n), &(ki, ni)| (k + ki, n + ni));
        let (low, high) = wilson_95(successes as usize, episodes as usize);
        Spread { pooled: Some(Pooled { successes, episodes, low, high }), ..Spread::of(&rates) }
    }

    fn percent(&self) -> String {
        let spread = format!("{:.1} ± {:.1} % ({:.1}-{:.1})", self.mean * 100.0, self.std * 100.0, self.min * 100.0, self.max * 100.0);
        match &self.pooled {
            Some(p) => format!("{spread}; pooled {}/{} [{:.1}, {:.1}]", p.successes, p.episodes, p.low * 100.0, p.high * 100.0),
            None => spread,
        }
    }
}

/// One task's figures at one iteration, over the seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepRow {
    pub iteration: u32,
    pub task: String,
    pub success_rate: Spread,
    pub admitted: Spread,
    pub dataset_episodes: Spread,
}

/// The sweep's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepReport {
    pub seeds: Vec<u64>,
    pub runs: Vec<PathBuf>,
    pub config: RunConfig,
    pub iterations: Vec<SweepRow>,
    /// Per task: the target model on the seeds alone and on the curated data, over the seeds.
    pub target: Vec<(String, Spread, Spread)>,
    /// Per task: the compute-matched baseline, over the seeds (when the config trains it).
    pub baseline: Vec<(String, Spread)>,
    /// Per model and task: success on the held-out starts, over the seeds.
    pub held_out: Vec<(String, String, Spread)>,
}

/// The directory of one seed's run.
pub fn seed_dir(root: &Path, seed: u64) -> PathBuf {
    root.join(format!("seed-{seed}"))
}

/// Runs (or resumes, or reuses) `config` under each of `seeds` in `root/seed-S`, then writes
/// `root/sweep.json` and `root/sweep.md`. `events` gets each run's events after a line naming
/// its seed. With `fork` = (another sweep's directory, K), each seed's run starts as a fork of
/// that sweep's run of the same seed at iteration K ([`run::fork`]).
pub fn sweep(
    root: &Path,
    config: &RunConfig,
    seeds: &[u64],
    fork: Option<(&Path, u32)>,
    threads: usize,
    mut events: impl FnMut(u64, Event),
) -> Result<SweepReport, EngineError> {
    if seeds.is_empty() {
        return Err(EngineError::Config("a sweep needs at least one seed".into()));
    }
    let mut unique = seeds.to_vec();
    unique.sort_unstable();
    unique.dedup();
    if unique.len() != seeds.len() {
        return Err(EngineError::Config(format!("the sweep's seeds repeat: {seeds:?}")));
    }
    config.validate()?;
    if let Some((from, _)) = fork {
        // Every seed's run to fork is there before anything is written or run.
        for &seed in seeds {
            run::saved_config(&seed_dir(from, seed))?;
        }
    }
    std::fs::create_dir_all(root).map_err(|e| EngineError::io(root, e))?;
    let mut reports = Vec::new();
    for &seed in seeds {
        let seeded = RunConfig { seed, ..config.clone() };
        if let Some((from, at)) = fork {
            run::fork(&seed_dir(from, seed), at, &seed_dir(root, seed), &seeded)?;
        }
        reports.push(run(&seed_dir(root, seed), &seeded, threads, |event| events(seed, event))?);
    }
    let report = aggregate(root, config, seeds, &reports);
    write_atomic(&root.join("sweep.json"), &serde_json::to_vec_pretty(&report).expect("serialises"))?;
    write_atomic(&root.join("sweep.md"), report.markdown().as_bytes())?;
    write_atomic(&root.join("report.html"), crate::html::sweep_html(&report, root).as_bytes())?;
    Ok(report)
}

/// The spread of one task's grid rates, one per report, pooled over the grid episodes each
/// report's config evaluates (plain spread where the task's grid cannot be loaded).
fn grid_spread(reports: &[Report], task: &str, rates: &[f64]) -> Spread {
    let counts: Option<Vec<(u64, u64)>> = reports.iter().zip(rates).map(|(report, &rate)| GridSize::of(&report.config, task).counts(rate)).collect();
    match counts {
        Some(counts) if counts.len() == rates.len() => Spread::of_counts(&counts),
        _ => Spread::of(rates),
    }
}

fn aggregate(root: &Path, config: &RunConfig, seeds: &[u64], reports: &[Report]) -> SweepReport {
    let mut iterations = Vec::new();
    if let Some(first) = reports.first() {
        for it in &first.iterations {
            for task in &it.tasks {
                let rows: Vec<_> = reports
                    .iter()
                    .filter_map(|r| r.iterations.iter().find(|i| i.iteration == it.iteration))
                    .filter_map(|i| i.tasks.iter().find(|t| t.task == task.task))
                    .collect();
                iterations.push(SweepRow {
                    iteration: it.iteration,
                    task: task.task.clone(),
                    success_rate: grid_spread(reports, &task.task, &rows.iter().map(|t| t.success_rate).collect::<Vec<_>>()),
                    admitted: Spread::of(&rows.iter().map(|t| f64::from(t.admitted)).collect::<Vec<_>>()),
                    dataset_episodes: Spread::of(&rows.iter().map(|t| t.dataset_episodes as f64).collect::<Vec<_>>()),
                });
            }
        }
    }
    let tasks: Vec<String> = reports.first().map(|r| r.target.iter().map(|t| t.task.clone()).collect()).unwrap_or_default();
    let target = tasks
        .iter()
        .map(|task| {
            let rows: Vec<_> = reports.iter().filter_map(|r| r.target.iter().find(|t| &t.task == task)).collect();
            (
                task.clone(),
                grid_spread(reports, task, &rows.iter().map(|t| t.seeds_only).collect::<Vec<_>>()),
                grid_spread(reports, task, &rows.iter().map(|t| t.curated).collect::<Vec<_>>()),
            )
        })
        .collect();
    let baseline_tasks: Vec<String> = reports.first().map(|r| r.baseline.iter().map(|b| b.task.clone()).collect()).unwrap_or_default();
    let baseline = baseline_tasks
        .iter()
        .map(|task| {
            let values: Vec<f64> = reports.iter().filter_map(|r| r.baseline.iter().find(|b| &b.task == task)).map(|b| b.success_rate).collect();
            (task.clone(), grid_spread(reports, task, &values))
        })
        .collect();
    let keys: Vec<(String, String)> =
        reports.first().map(|r| r.held_out.iter().map(|h| (h.model.clone(), h.task.clone())).collect()).unwrap_or_default();
    let held_out = keys
        .into_iter()
        .map(|(model, task)| {
            let counts: Vec<(u64, u64)> = reports
                .iter()
                .filter_map(|r| r.held_out.iter().find(|h| h.model == model && h.task == task))
                .map(|h| (h.successes, h.episodes))
                .collect();
            (model, task, Spread::of_counts(&counts))
        })
        .collect();
    SweepReport {
        seeds: seeds.to_vec(),
        runs: seeds.iter().map(|&s| seed_dir(root, s)).collect(),
        config: config.clone(),
        iterations,
        target,
        baseline,
        held_out,
    }
}

impl SweepReport {
    pub fn markdown(&self) -> String {
        let mut out = format!(
            "# seed2scale sweep\n\n{} run seeds {:?} (runs in seed-S/), verifier `{}`, {} iterations of {} rollouts. Figures: mean ± sample standard deviation over the seeds (min-max); success rates also pooled over every seed's episodes, with the Wilson 95 % interval of the pool.\n\n| iteration | task | collector success (grid) | admitted | dataset episodes |\n|---|---|---|---|---|\n",
            self.seeds.len(),
            self.seeds,
            self.config.verifier,
            self.config.iterations,
            self.config.rollouts_per_iteration
        );
        for row in &self.iterations {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {:.1} ± {:.1} | {:.1} ± {:.1} |",
                row.iteration,
                row.task,
                row.success_rate.percent(),
                row.admitted.mean,
                row.admitted.std,
                row.dataset_episodes.mean,
                row.dataset_episodes.std
            );
        }
        if !self.baseline.is_empty() {
            out.push_str(
                "\n## Compute-matched baseline (the collector on the 4 seeds alone, the loop's total steps)\n\n| task | seeds only |\n|---|---|\n",
            );
            for (task, spread) in &self.baseline {
                let _ = writeln!(out, "| {task} | {} |", spread.percent());
            }
        }
        if !self.held_out.is_empty() {
            out.push_str(&format!(
                "\n## Held-out evaluation ({} starts per task and seed)\n\n| model | task | success |\n|---|---|---|\n",
                self.config.held_out_episodes
            ));
            for (model, task, spread) in &self.held_out {
                let _ = writeln!(out, "| {model} | {task} | {} |", spread.percent());
            }
        }
        if !self.target.is_empty() {
            out.push_str("\n## Table I: the target model\n\n| task | trained on the 4 seeds | trained on the curated data |\n|---|---|---|\n");
            for (task, seeds_only, curated) in &self.target {
                let _ = writeln!(out, "| {task} | {} | {} |", seeds_only.percent(), curated.percent());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_mean_and_sample_deviation() {
        let s = Spread::of(&[0.1, 0.2, 0.3]);
        assert!((s.mean - 0.2).abs() < 1e-12 && (s.std - 0.1).abs() < 1e-12, "{s:?}");
        assert_eq!((s.min, s.max), (0.1, 0.3));
        let one = Spread::of(&[0.25]);
        assert_eq!((one.mean, one.std, one.min, one.max), (0.25, 0.0, 0.25, 0.25));
        assert_eq!(Spread::of(&[0.1, 0.3]).percent(), "20.0 ± 14.1 % (10.0-30.0)");
        let pooled = Spread::of_counts(&[(2, 40), (6, 40), (4, 40)]);
        assert!((pooled.mean - 0.1).abs() < 1e-12 && (pooled.std - 0.05).abs() < 1e-12, "{pooled:?}");
        let p = pooled.pooled.as_ref().expect("counts pool");
        assert_eq!((p.successes, p.episodes), (12, 120));
        assert_eq!((p.low, p.high), wilson_95(12, 120));
        assert_eq!(pooled.percent(), format!("10.0 ± 5.0 % (5.0-15.0); pooled 12/120 [{:.1}, {:.1}]", p.low * 100.0, p.high * 100.0));
    }
}
