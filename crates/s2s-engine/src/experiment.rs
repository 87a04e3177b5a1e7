//! `s2s experiment paper`: the paper's Tables I-III from a finished run, beside the paper's own
//! numbers. It reads the run directory and never writes into it; everything it makes goes to its
//! output directory, each piece written once, so a rerun picks up where one stopped:
//!
//! ```text
//! OUT/mimicgen/<task>/            MimicGen data: N minus the seeds, from the run's seeds
//! OUT/mimicgen/<task>.json        its generation report (written last: the task is done)
//! OUT/target-mimicgen/            the target model on the seeds + MimicGen data, and eval.json
//! OUT/replay.json                 replay success of each generated dataset, plain and perturbed
//! OUT/tables.json, OUT/tables.md
//! ```
//!
//! Table II compares like with like: for each task, N is the run's curated episode count; the
//! MimicGen side is the same 4 seeds plus N - 4 MimicGen episodes, trained with the same steps
//! and seed as the run's curated target model (whose checkpoint and rates it reuses).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use s2s_data::{DatasetMetrics, EpisodeMeta, LeRobotDataset, Origin, TrajectoryMetrics};
use s2s_policy::EpisodeCache;
use s2s_sim::{SimModel, Task};
use serde::{Deserialize, Serialize};

use crate::EngineError;
use crate::config::RunConfig;
use crate::mimicgen::{MimicGenReport, MimicGenSettings, generate, prepare_sources};
use crate::replay::{ReplayReport, ReplaySettings, replay};
use crate::run::{Event, TargetRow, TargetVariant, read_json, saved_config, text_encoder, train_and_evaluate_target, write_json};

/// How the experiment runs.
#[derive(Debug, Clone)]
pub struct PaperSettings {
    /// The replay column's start shift (mm).
    pub perturb_mm: f64,
    /// MimicGen's interpolation steps and action noise.
    pub interpolation_steps: usize,
    pub action_noise_m: f64,
    pub threads: usize,
}

impl Default for PaperSettings {
    fn default() -> Self {
        PaperSettings { perturb_mm: 5.0, interpolation_steps: 5, action_noise_m: 0.0025, threads: 2 }
    }
}

/// One generated dataset's Table II figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataColumn {
    /// Episodes the target model trained on (seeds included).
    pub episodes: u64,
    /// The target model's grid success.
    pub policy_success: f64,
    /// The generated episodes (seeds excluded) replayed open loop from their recorded starts.
    pub replayed: u64,
    pub replay_success: f64,
    pub replay_success_perturbed: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table2Row {
    pub task: String,
    pub mimicgen: DataColumn,
    pub seed2scale: DataColumn,
    /// MimicGen's data generation rate on this task.
    pub generation_rate: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table3Row {
    pub task: String,
    /// `seeds`, `mimicgen` or `seed2scale` (the run's admitted rollouts).
    pub data: String,
    pub episodes: usize,
    /// Means over the episodes.
    pub metrics: TrajectoryMetrics,
}

/// The collector's grid success after each iteration's training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub iteration: u64,
    pub task: String,
    pub success_rate: f64,
    pub dataset_episodes: u64,
}

/// A sibling run that differs only in its verifier: its last collector and what it admitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AblationRow {
    pub run: PathBuf,
    pub verifier: String,
    pub task: String,
    pub final_success: f64,
    pub admitted: u64,
    pub admitted_successes: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperTables {
    pub run: PathBuf,
    pub target_preset: String,
    pub target_steps: u64,
    /// `[target] epochs` of the run (0 in tables written before it existed).
    #[serde(default)]
    pub target_epochs: f64,
    pub perturb_mm: f64,
    pub table1: Vec<TargetRow>,
    pub table2: Vec<Table2Row>,
    pub table3: Vec<Table3Row>,
    pub collector_curve: Vec<CurvePoint>,
    pub ablation: Vec<AblationRow>,
}

/// Which episodes of a dataset a row uses.
type Keep<'a> = Box<dyn Fn(&EpisodeMeta) -> bool + 'a>;

fn is_origin(meta: &EpisodeMeta, origin: Origin) -> bool {
    meta.provenance.as_ref().is_some_and(|p| p.origin == origin)
}

fn of_task(meta: &EpisodeMeta, instruction: &str) -> bool {
    meta.tasks.first().map(String::as_str) == Some(instruction)
}

/// The run's report.json, as JSON (its rows are what the report writes).
fn read_report(run: &Path) -> Result<serde_json::Value, EngineError> {
    let path = run.join("report.json");
    if !path.exists() {
        return Err(EngineError::BadInput(format!("{} has no report.json: finish the run first", run.display())));
    }
    let text = s2s_data::read_regular_text(&path, 64 << 20).map_err(|e| EngineError::BadInput(format!("cannot read {}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|error| EngineError::BadInput(format!("{} is not a report: {error}", path.display())))
}

fn curve(report: &serde_json::Value) -> Vec<CurvePoint> {
    report["iterations"]
        .as_array()
        .map(|rows| {
            rows.iter()
                .map(|r| CurvePoint {
                    iteration: r["iteration"].as_u64().unwrap_or(0),
                    task: r["task"].as_str().unwrap_or("").to_string(),
                    success_rate: r["success_rate"].as_f64().unwrap_or(0.0),
                    dataset_episodes: r["dataset_episodes"].as_u64().unwrap_or(0),
                })
                .collect()
        })
        .unwrap_or_default()
}

/// A config's settings other than the verifier's (what an ablation must hold equal).
fn but_the_verifier(config: &RunConfig) -> serde_json::Value {
    let mut value = serde_json::to_value(config).unwrap_or_default();
    if let Some(map) = value.as_object_mut() {
        map.remove("verifier");
        map.remove("vlm");
    }
    value
}

/// Runs beside `run` (same parent) with the same settings but another verifier.
fn ablation(run: &Path, config: &RunConfig) -> Vec<AblationRow> {
    let Some(parent) = run.parent() else { return Vec::new() };
    let own = run.canonicalize().unwrap_or_else(|_| run.to_path_buf());
    let mut rows = Vec::new();
    let mut siblings: Vec<PathBuf> = std::fs::read_dir(parent).map(|d| d.flatten().map(|e| e.path()).collect()).unwrap_or_default();
    siblings.sort();
    for sibling in siblings {
        if sibling.canonicalize().is_ok_and(|s| s == own) || !sibling.join("report.json").is_file() {
            continue;
        }
        let (Ok(other), Ok(report)) = (saved_config(&sibling), read_report(&sibling)) else { continue };
        if other.verifier == config.verifier || but_the_verifier(&other) != but_the_verifier(config) {
            continue;
        }
        let rows_of = report["iterations"].as_array().cloned().unwrap_or_default();
        for task in &other.tasks {
            let of: Vec<&serde_json::Value> = rows_of.iter().filter(|r| r["task"].as_str() == Some(task.as_str())).collect();
            let Some(last) = of.iter().max_by_key(|r| r["iteration"].as_u64().unwrap_or(0)) else { continue };
            rows.push(AblationRow {
                run: sibling.clone(),
                verifier: other.verifier.as_str().to_string(),
                task: task.clone(),
                final_success: last["success_rate"].as_f64().unwrap_or(0.0),
                admitted: of.iter().map(|r| r["admitted"].as_u64().unwrap_or(0)).sum(),
                // Precision is the admitted successes' share; without it (the oracle) every
                // admitted rollout was a success.
                admitted_successes: of
                    .iter()
                    .map(|r| {
                        let admitted = r["admitted"].as_u64().unwrap_or(0);
                        r["verifier_precision"].as_f64().map_or(admitted, |p| (p * admitted as f64).round() as u64)
                    })
                    .sum(),
            });
        }
    }
    rows
}

/// Generates (or, resumed, reuses) one task's MimicGen dataset of `wanted` episodes.
fn mimicgen_task(
    out: &Path,
    sim: &Arc<SimModel>,
    run_dataset: &LeRobotDataset,
    wanted: usize,
    config: &RunConfig,
    settings: &PaperSettings,
    events: &mut dyn FnMut(Event),
) -> Result<(PathBuf, MimicGenReport), EngineError> {
    let name = sim.task.name();
    // The name comes from a task file: it must name a directory inside OUT and nothing else.
    s2s_sim::task::check_task_name(name).map_err(|e| EngineError::BadInput(format!("task {e}")))?;
    let dir = out.join("mimicgen").join(name);
    let report_path = out.join("mimicgen").join(format!("{name}.json"));
    if let (Some(report), true) = (read_json::<MimicGenReport>(&report_path), dir.join("meta/info.json").is_file()) {
        return Ok((dir, report));
    }
    // An unfinished generation is made again from the start (it is deterministic).
    if dir.exists() {
        LeRobotDataset::open(&dir)
            .map_err(|_| EngineError::BadInput(format!("{} exists and is not a dataset this experiment made", dir.display())))?;
        std::fs::remove_dir_all(&dir).map_err(|e| EngineError::io(&dir, e))?;
    }
    let instruction = &sim.task.spec.instruction;
    let features = sim.dataset_features(config.image_size, config.image_size);
    if wanted == 0 {
        // The run admitted nothing: MimicGen's side is the seeds alone, like the curated one.
        LeRobotDataset::create(&dir, features)?;
        let report = MimicGenReport { seed: config.seed, ..MimicGenReport::default() };
        write_json(&report_path, &report)?;
        return Ok((dir, report));
    }
    let mut seeds = Vec::new();
    for meta in run_dataset.episodes().iter().filter(|m| is_origin(m, Origin::Seed) && of_task(m, instruction)) {
        seeds.push((meta.episode_index, run_dataset.read_episode(meta.episode_index, false)?));
    }
    let sources = prepare_sources(sim, &seeds)?;
    let mut dataset = LeRobotDataset::create(&dir, features)?;
    let mimicgen_settings = MimicGenSettings {
        episodes: wanted,
        max_attempts: wanted * 20,
        seed: config.seed,
        interpolation_steps: settings.interpolation_steps,
        action_noise_m: settings.action_noise_m,
        envs: config.envs,
        threads: settings.threads,
        image_size: config.image_size,
    };
    let stage = format!("mimicgen {name}");
    let started = std::time::Instant::now();
    events(Event::Stage { iteration: config.iterations, stage: &stage, total: wanted as u64 });
    let mut generated = 0;
    let report = generate(
        sim,
        sources,
        &mimicgen_settings,
        |kept| {
            dataset.append(kept)?;
            Ok(())
        },
        |success| {
            generated += u64::from(success);
            events(Event::Progress { done: generated.min(wanted as u64) });
        },
    )?;
    write_json(&report_path, &report)?;
    events(Event::StageDone {
        iteration: config.iterations,
        stage: &stage,
        secs: started.elapsed().as_secs_f64(),
        summary: format!("{} of {} trials succeeded", report.generated, report.attempts),
    });
    Ok((dir, report))
}

/// Replay success of the episodes `keep` selects, plain and with the start shifted.
fn replay_pair(
    dataset: &LeRobotDataset,
    keep: &dyn Fn(&EpisodeMeta) -> bool,
    sim: &Arc<SimModel>,
    config: &RunConfig,
    settings: &PaperSettings,
) -> Result<(ReplayReport, ReplayReport), EngineError> {
    let sim_for = |_: &s2s_data::Episode| Ok(sim.clone());
    let at = |perturb_mm: f64| ReplaySettings { perturb_mm, seed: config.seed, envs: config.envs, threads: settings.threads };
    let plain = replay(dataset, keep, &sim_for, at(0.0), || {})?;
    let perturbed = replay(dataset, keep, &sim_for, at(settings.perturb_mm), || {})?;
    Ok((plain, perturbed))
}

/// Makes the three tables for the finished run at `run`, writing into `out`.
pub fn paper(run: &Path, out: &Path, settings: &PaperSettings, mut events: impl FnMut(Event)) -> Result<PaperTables, EngineError> {
    let config = saved_config(run)?;
    let report = read_report(run)?;
    let table1: Vec<TargetRow> = serde_json::from_value(report["target"].clone()).unwrap_or_default();
    if table1.is_empty() || !run.join("target/curated/eval.json").is_file() {
        return Err(EngineError::BadInput(format!(
            "{} has no target-model results (report.json \"target\"); run it to the end with [target] enabled",
            run.display()
        )));
    }
    let run_dataset = LeRobotDataset::open(&run.join("dataset"))?;
    let sims: Vec<Arc<SimModel>> = config.tasks.iter().map(|t| Task::load(t).and_then(SimModel::load)).collect::<Result<_, _>>()?;
    let features = sims[0].dataset_features(config.image_size, config.image_size);
    let text_encoder = text_encoder(&config)?;
    std::fs::create_dir_all(out).map_err(|e| EngineError::io(out, e))?;

    // MimicGen data, N - seeds per task.
    let mut generated = Vec::new();
    for sim in &sims {
        let instruction = &sim.task.spec.instruction;
        let total = run_dataset.episodes().iter().filter(|m| of_task(m, instruction)).count();
        let seeds = run_dataset.episodes().iter().filter(|m| of_task(m, instruction) && is_origin(m, Origin::Seed)).count();
        let (dir, report) = mimicgen_task(out, sim, &run_dataset, total.saturating_sub(seeds), &config, settings, &mut events)?;
        generated.push((dir, report, total as u64, seeds as u64));
    }

    // The target model on the seeds + MimicGen data (the curated one is the run's).
    let run_dataset_dir = run.join("dataset");
    let mut datasets: Vec<&Path> = vec![run_dataset_dir.as_path()];
    datasets.extend(generated.iter().map(|(dir, _, _, _)| dir.as_path()));
    let keep = |meta: &EpisodeMeta| is_origin(meta, Origin::Seed) || is_origin(meta, Origin::Baseline);
    let variant = TargetVariant { root: out.join("target-mimicgen"), name: "mimicgen", datasets, keep: &keep };
    let mimicgen_rates =
        train_and_evaluate_target(&variant, &config, &sims, &features, &text_encoder, settings.threads, &mut EpisodeCache::default(), &mut events)?;
    let curated_rates: Vec<(String, f64)> = read_json(&run.join("target/curated/eval.json")).unwrap_or_default();

    // Replay of each method's generated episodes.
    let replay_path = out.join("replay.json");
    let replays: Vec<(String, [ReplayReport; 4])> = match read_json(&replay_path) {
        Some(replays) => replays,
        None => {
            let mut replays = Vec::new();
            let started = std::time::Instant::now();
            events(Event::Stage { iteration: config.iterations, stage: "replay", total: sims.len() as u64 });
            for (done, (sim, (dir, _, _, _))) in sims.iter().zip(&generated).enumerate() {
                let instruction = sim.task.spec.instruction.clone();
                let mimicgen = LeRobotDataset::open(dir)?;
                let (mimicgen_plain, mimicgen_perturbed) = replay_pair(&mimicgen, &|_| true, sim, &config, settings)?;
                let admitted = |meta: &EpisodeMeta| is_origin(meta, Origin::Collector) && of_task(meta, &instruction);
                let (ours_plain, ours_perturbed) = replay_pair(&run_dataset, &admitted, sim, &config, settings)?;
                replays.push((sim.task.name().to_string(), [mimicgen_plain, mimicgen_perturbed, ours_plain, ours_perturbed]));
                events(Event::Progress { done: done as u64 + 1 });
            }
            write_json(&replay_path, &replays)?;
            events(Event::StageDone {
                iteration: config.iterations,
                stage: "replay",
                secs: started.elapsed().as_secs_f64(),
                summary: format!("{} tasks", replays.len()),
            });
            replays
        }
    };

    let mut table2 = Vec::new();
    let mut table3 = Vec::new();
    for (sim, (dir, mimicgen_report, total, seeds)) in sims.iter().zip(&generated) {
        let name = sim.task.name().to_string();
        let instruction = &sim.task.spec.instruction;
        let rate = |rates: &[(String, f64)]| rates.iter().find(|(t, _)| *t == name).map_or(0.0, |(_, r)| *r);
        let [mimicgen_plain, mimicgen_perturbed, ours_plain, ours_perturbed] =
            &replays.iter().find(|(t, _)| *t == name).ok_or_else(|| EngineError::BadInput(format!("{} lacks task {name}", replay_path.display())))?.1;
        table2.push(Table2Row {
            task: name.clone(),
            mimicgen: DataColumn {
                // Short of N when MimicGen's attempts ran out (tables.md shows both counts).
                episodes: seeds + mimicgen_report.generated,
                policy_success: rate(&mimicgen_rates),
                replayed: mimicgen_plain.replayable,
                replay_success: mimicgen_plain.success_rate,
                replay_success_perturbed: mimicgen_perturbed.success_rate,
            },
            seed2scale: DataColumn {
                episodes: *total,
                policy_success: rate(&curated_rates),
                replayed: ours_plain.replayable,
                replay_success: ours_plain.success_rate,
                replay_success_perturbed: ours_perturbed.success_rate,
            },
            generation_rate: mimicgen_report.generation_rate,
        });
        let mimicgen = LeRobotDataset::open(dir)?;
        let parts: [(&str, &LeRobotDataset, Keep); 3] = [
            ("seeds", &run_dataset, Box::new(|m: &EpisodeMeta| of_task(m, instruction) && is_origin(m, Origin::Seed))),
            ("mimicgen", &mimicgen, Box::new(|_: &EpisodeMeta| true)),
            ("seed2scale", &run_dataset, Box::new(|m: &EpisodeMeta| of_task(m, instruction) && is_origin(m, Origin::Collector))),
        ];
        for (data, dataset, keep) in parts {
            if let Some(metrics) = DatasetMetrics::of(dataset, keep)? {
                table3.push(Table3Row { task: name.clone(), data: data.to_string(), episodes: metrics.episodes, metrics: metrics.mean });
            }
        }
    }
    let tables = PaperTables {
        run: run.to_path_buf(),
        target_preset: config.target.preset.clone(),
        target_steps: config.target.steps,
        target_epochs: config.target.epochs,
        perturb_mm: settings.perturb_mm,
        table1,
        table2,
        table3,
        collector_curve: curve(&report),
        ablation: ablation(run, &config),
    };
    write_json(&out.join("tables.json"), &tables)?;
    s2s_data::lerobot::write_atomic(&out.join("tables.md"), markdown(&tables).as_bytes())?;
    Ok(tables)
}

fn pct(rate: f64) -> String {
    format!("{:.1}%", rate * 100.0)
}

/// tables.md: our rows beside the paper's.
pub fn markdown(t: &PaperTables) -> String {
    let mut md = String::new();
    md.push_str(&format!(
        "# The paper's tables on {}\n\nTarget model: the flow-matching policy, preset `{}`, {} steps{}, the same seed for every training. \
         Success rates are on each task's 40-point grid; the paper's rows are its own tasks and robot (GR-1, SmolVLA).\n\n",
        t.run.display(),
        t.target_preset,
        t.target_steps,
        if t.target_epochs > 0.0 { format!(" or {} passes over a training's data if more", t.target_epochs) } else { String::new() }
    ));
    md.push_str("## Table I: the target model on the seeds alone and on the curated data\n\n| task | seeds only | Seed2Scale |\n|---|---|---|\n");
    for row in &t.table1 {
        md.push_str(&format!("| {} | {} | {} |\n", row.task, pct(row.seeds_only), pct(row.curated)));
    }
    md.push_str("| *paper (mean of 4 tasks)* | 22.18% | 68.57% |\n\n");
    md.push_str(&format!(
        "## Table II: MimicGen against Seed2Scale on the same N episodes\n\n\
         Policy success: the target model trained on the 4 seeds + N - 4 MimicGen episodes, against the run's curated N. \
         Replay: each method's generated episodes (not the seeds) replayed open loop from their recorded starts, and with the object moved {} mm.\n\n\
         | task | N | MimicGen policy | Seed2Scale policy | MimicGen replay | Seed2Scale replay | MimicGen replay ({} mm) | Seed2Scale replay ({} mm) | MimicGen generation rate |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        t.perturb_mm, t.perturb_mm, t.perturb_mm
    ));
    for row in &t.table2 {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} ({}) | {} ({}) | {} | {} | {} |\n",
            row.task,
            if row.mimicgen.episodes == row.seed2scale.episodes {
                row.seed2scale.episodes.to_string()
            } else {
                format!("{} (MimicGen {}: its attempts ran out)", row.seed2scale.episodes, row.mimicgen.episodes)
            },
            pct(row.mimicgen.policy_success),
            pct(row.seed2scale.policy_success),
            pct(row.mimicgen.replay_success),
            row.mimicgen.replayed,
            pct(row.seed2scale.replay_success),
            row.seed2scale.replayed,
            pct(row.mimicgen.replay_success_perturbed),
            pct(row.seed2scale.replay_success_perturbed),
            pct(row.generation_rate)
        ));
    }
    md.push_str("| *paper (mean of 2 tasks)* | - | 36.00% | 79.63% | 34.75% | 77.41% | - | - | - |\n\n");
    md.push_str(
        "## Table III: trajectory quality of the action trajectories (lower is smoother)\n\n\
         | task | data | episodes | total variation | mean abs jerk | HF power ratio |\n|---|---|---|---|---|---|\n",
    );
    for row in &t.table3 {
        md.push_str(&format!(
            "| {} | {} | {} | {:.3} | {:.5} | {:.3}% |\n",
            row.task,
            row.data,
            row.episodes,
            row.metrics.total_variation,
            row.metrics.mean_abs_jerk,
            row.metrics.hf_power_ratio * 100.0
        ));
    }
    md.push_str(
        "| *paper* | expert | - | 1.32 | 0.0063 | 0.22% |\n| *paper* | MimicGen | - | 3.68 | 0.0261 | 2.07% |\n| *paper* | Seed2Scale | - | 1.34 | 0.0047 | 0.30% |\n\n",
    );
    md.push_str("## The collector per iteration\n\n| iteration | task | collector success | dataset episodes |\n|---|---|---|---|\n");
    for point in &t.collector_curve {
        md.push_str(&format!("| {} | {} | {} | {} |\n", point.iteration, point.task, pct(point.success_rate), point.dataset_episodes));
    }
    if !t.ablation.is_empty() {
        md.push_str("\n## Verifier ablation (sibling runs, the same settings but the verifier)\n\n| run | verifier | task | final collector | admitted | of them successes |\n|---|---|---|---|---|---|\n");
        for row in &t.ablation {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                row.run.display(),
                row.verifier,
                row.task,
                pct(row.final_success),
                row.admitted,
                row.admitted_successes
            ));
        }
    }
    md
}
