use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use s2s_data::{Episode, LeRobotDataset};
use s2s_verify::{Judgement, NoisyOracleConfig, OracleConfig, Verifier, VerifierKind, VlmConfig};

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// The dataset whose episodes to score.
    #[arg(long, required = true)]
    data: Option<PathBuf>,
    /// `oracle` (default), `success-only`, `none`, `vlm`, `noisy-oracle` or `learned`.
    #[arg(long, default_value = "oracle")]
    verifier: String,
    /// The dataset holding the reference seed episodes. Default: the seeds in --data itself, or,
    /// when --data is a run's RUN/iterations/iter-NNN/rollouts, the run's RUN/dataset.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Admission threshold gamma (0-10).
    #[arg(long, default_value_t = 6.0)]
    gamma: f32,
    /// Write one verdict per line (JSONL) here (a new file unless --force).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace an existing --out file.
    #[arg(long)]
    force: bool,
    /// Print one JSON object (episodes, scored, unscored, admitted, verdicts).
    #[arg(long)]
    json: bool,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    vlm: VlmArgs,
}

/// Settings of the `vlm` verifier: a TOML file with the keys of a run config's `[vlm]` table,
/// and flags that override it.
#[derive(clap::Args, Clone)]
pub struct VlmArgs {
    /// A TOML file of `[vlm]` keys, with or without the `[vlm]` header (endpoint, model, api-key-env, frames, image-size, camera,
    /// video, jpeg-quality, timeout-secs, retries, backoff-secs, concurrency, prompt, max-tokens,
    /// temperature, cache).
    #[arg(long, value_name = "FILE")]
    vlm_config: Option<PathBuf>,
    /// OpenAI-compatible base URL, e.g. http://127.0.0.1:8000/v1 (vLLM), http://127.0.0.1:11434/v1 (Ollama).
    #[arg(long)]
    endpoint: Option<String>,
    /// The served model's name.
    #[arg(long)]
    model: Option<String>,
    /// The environment variable holding the API key (default S2S_VLM_API_KEY).
    #[arg(long)]
    api_key_env: Option<String>,
    /// Frames sampled from each of the reference and the rollout.
    #[arg(long)]
    frames: Option<u32>,
    /// Send `video_url` parts (vLLM, SGLang) instead of images.
    #[arg(long)]
    video: bool,
    /// Requests in flight at once.
    #[arg(long)]
    concurrency: Option<usize>,
    /// A prompt file replacing the built-in prompt ({instruction} and {frames} are substituted).
    #[arg(long)]
    prompt: Option<PathBuf>,
    /// Keep the model's answers here, keyed by request hash, so a rerun does not pay twice.
    #[arg(long, value_name = "DIR")]
    cache: Option<PathBuf>,
    /// `noisy-oracle`: the chance a failure passes (0-1, default 0.1).
    #[arg(long)]
    false_positive_rate: Option<f64>,
    /// `noisy-oracle`: the chance a success is rejected (0-1, default 0).
    #[arg(long)]
    false_negative_rate: Option<f64>,
    /// `noisy-oracle`: the seed of which episodes are flipped (default 0).
    #[arg(long)]
    noise_seed: Option<u64>,
    /// `oracle`, `noisy-oracle`: score lost per mm the object slides before the lift beyond the
    /// reference's and the tolerance (default 0: off; 0.5 was measured).
    #[arg(long)]
    slide_penalty_per_mm: Option<f64>,
    /// `oracle`, `noisy-oracle`: the slide (mm) beyond the reference's that costs nothing
    /// (default 2).
    #[arg(long)]
    slide_tolerance_mm: Option<f64>,
    /// `oracle`, `noisy-oracle`: score lost per mm the grasp closes off the object's axis beyond
    /// the reference's and the tolerance (default 0: off).
    #[arg(long)]
    grasp_offset_penalty_per_mm: Option<f64>,
    /// `oracle`, `noisy-oracle`: the grasp offset (mm) beyond the reference's that costs nothing
    /// (default 3).
    #[arg(long)]
    grasp_offset_tolerance_mm: Option<f64>,
    /// `learned`: its trained model (a run's RUN/learned-verifier.json). Default: one trained
    /// here from the reference dataset's seed videos.
    #[arg(long, value_name = "FILE")]
    learned_model: Option<PathBuf>,
    /// `learned`: a TOML file of `[learned]` keys, with or without the header (grid, tail-secs,
    /// scale, margin, unfinished-before, sharpness, labelled-data, labels), as in a run config.
    #[arg(long, value_name = "FILE", conflicts_with = "learned_model")]
    learned_config: Option<PathBuf>,
    /// `learned`: the dataset of rollouts a person marked, to learn from beside the seeds.
    #[arg(long, value_name = "DIR", requires = "labels")]
    labelled: Option<PathBuf>,
    /// `learned`: the marks of --labelled's rollouts, JSON lines `{"episode_index": N, "success": true}`.
    #[arg(long, value_name = "FILE", requires = "labelled")]
    labels: Option<PathBuf>,
}

impl VlmArgs {
    fn resolve(&self) -> anyhow::Result<VlmConfig> {
        let mut config = match &self.vlm_config {
            Some(path) => table_file::<VlmConfig>(path, "vlm")?,
            None => VlmConfig::default(),
        };
        if let Some(endpoint) = &self.endpoint {
            config.endpoint = endpoint.clone();
        }
        if let Some(model) = &self.model {
            config.model = model.clone();
        }
        if let Some(name) = &self.api_key_env {
            config.api_key_env = name.clone();
        }
        if let Some(frames) = self.frames {
            config.frames = frames;
        }
        config.video |= self.video;
        if let Some(concurrency) = self.concurrency {
            config.concurrency = concurrency;
        }
        if self.prompt.is_some() {
            config.prompt = self.prompt.clone();
        }
        config.cache = config.cache && self.cache.is_some();
        Ok(config)
    }

    /// The verifier `name`; `seeds` is the dataset whose seed videos the learned verifier learns
    /// from when no --learned-model is given.
    fn build(&self, name: &str, seeds: &Path) -> anyhow::Result<Box<dyn Verifier>> {
        let kind = VerifierKind::parse(name).ok_or_else(|| bad(format!("unknown verifier '{name}' ({})", VerifierKind::NAMES)))?;
        let config = self.resolve()?;
        if let Some(cache) = &self.cache {
            super::refuse_inside_data(cache, true)?;
        }
        let defaults = NoisyOracleConfig::default();
        let noisy = NoisyOracleConfig {
            false_positive_rate: self.false_positive_rate.unwrap_or(defaults.false_positive_rate),
            false_negative_rate: self.false_negative_rate.unwrap_or(defaults.false_negative_rate),
            seed: self.noise_seed.unwrap_or(defaults.seed),
        };
        let learned = match (kind, &self.learned_model) {
            (VerifierKind::Learned, Some(path)) => Some(s2s_verify::LearnedModel::load(path).map_err(bad)?),
            (VerifierKind::Learned, None) => {
                let mut settings = match &self.learned_config {
                    Some(path) => table_file::<s2s_verify::LearnedSettings>(path, "learned")?,
                    None => s2s_verify::LearnedSettings::default(),
                };
                if self.labelled.is_some() {
                    (settings.labelled_data, settings.labels) = (self.labelled.clone(), self.labels.clone());
                }
                let dataset = LeRobotDataset::open(seeds)?;
                let trained = s2s_verify::learned::train_from_datasets(&dataset, &settings).map_err(|error| {
                    let hint = if error.contains("no seed episode") {
                        "; pass --reference with the dataset that holds the seeds (a run's RUN/dataset)"
                    } else {
                        ""
                    };
                    bad(format!("{error}{hint}"))
                })?;
                Some(trained)
            }
            _ => None,
        };
        kind.build(Some(&config), Some(&noisy), Some(&self.oracle()), self.cache.as_deref(), learned.as_ref()).map_err(bad)
    }

    fn oracle(&self) -> OracleConfig {
        let defaults = OracleConfig::default();
        OracleConfig {
            slide_penalty_per_mm: self.slide_penalty_per_mm.unwrap_or(defaults.slide_penalty_per_mm),
            slide_tolerance_mm: self.slide_tolerance_mm.unwrap_or(defaults.slide_tolerance_mm),
            grasp_offset_penalty_per_mm: self.grasp_offset_penalty_per_mm.unwrap_or(defaults.grasp_offset_penalty_per_mm),
            grasp_offset_tolerance_mm: self.grasp_offset_tolerance_mm.unwrap_or(defaults.grasp_offset_tolerance_mm),
        }
    }
}

/// The settings of a TOML file holding one table's keys, on their own or under a `[header]`
/// as in a run config.
fn table_file<T: serde::de::DeserializeOwned>(path: &Path, header: &str) -> anyhow::Result<T> {
    let text = s2s_data::read_regular_text(path, 1 << 20).map_err(|error| bad(format!("cannot read {}: {error}", path.display())))?;
    let value: toml::Table = toml::from_str(&text).map_err(|error| bad(format!("{}: {error}", path.display())))?;
    let keys = match value.get(header) {
        Some(toml::Value::Table(table)) if value.len() == 1 => table.clone(),
        _ => value,
    };
    keys.try_into::<T>().map_err(|error| bad(format!("{}: {error}", path.display())))
}

fn bad(message: String) -> anyhow::Error {
    super::bad_input(message)
}

#[derive(clap::Subcommand)]
pub enum Command {
    /// Compare a verifier with the oracle's labels on the same episodes.
    Calibrate(CalibrateArgs),
}

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// Episodes with simulator outcomes (e.g. an iteration's rollouts).
    #[arg(long)]
    data: PathBuf,
    /// The verifier to calibrate: success-only, none, vlm, noisy-oracle or learned (the oracle is the reference).
    #[arg(long)]
    verifier: String,
    /// The dataset holding the reference seed episodes. Default: the seeds in --data itself, or,
    /// when --data is a run's RUN/iterations/iter-NNN/rollouts, the run's RUN/dataset.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// The admission threshold the confusion matrix is taken at.
    #[arg(long, default_value_t = 6.0)]
    gamma: f32,
    /// The recall the best gamma must reach.
    #[arg(long, default_value_t = 0.9)]
    recall: f64,
    #[arg(long)]
    json: bool,
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    vlm: VlmArgs,
}

/// Each episode's index in its dataset, the episode and its judgement.
type Judged = Vec<(u64, Episode, Judgement)>;

/// Every episode of `data` with its index, judged by `verifier` (in batches, so a server sees
/// concurrent requests), with a progress bar. Images are dropped once judged.
/// Also returns the reference seeds it judged against.
fn judge_all(verifier: &dyn Verifier, data: &Path, reference: Option<&Path>, quiet: bool) -> anyhow::Result<(Judged, Vec<Episode>)> {
    let dataset = LeRobotDataset::open(data)?;
    let images = verifier.needs_images();
    let references = match reference {
        Some(dir) => reference_seeds(&LeRobotDataset::open(dir)?, images)?,
        None => {
            let own = reference_seeds(&dataset, images)?;
            match run_dataset_of(data) {
                Some(run_dataset) if own.is_empty() => reference_seeds(&LeRobotDataset::open(&run_dataset)?, images)?,
                _ => own,
            }
        }
    };
    if references.is_empty() {
        anyhow::bail!(bad(format!(
            "{} holds no seed episode to judge against; pass --reference with the dataset that holds the seeds (a run's RUN/dataset)",
            reference.unwrap_or(data).display()
        )));
    }
    let indices: Vec<u64> = dataset.episodes().iter().map(|m| m.episode_index).collect();
    let bar = super::progress_bar(indices.len() as u64, "verify", quiet);
    let mut judged = Vec::new();
    for chunk in indices.chunks(32) {
        let episodes: Vec<Episode> = chunk.iter().map(|&i| dataset.read_episode(i, images)).collect::<Result<_, _>>()?;
        let mut items = Vec::new();
        let mut positions = Vec::new();
        let mut judgements: Vec<Option<Judgement>> = vec![None; episodes.len()];
        for (position, episode) in episodes.iter().enumerate() {
            match reference_for(episode, &references) {
                Ok(reference) => {
                    items.push((episode, reference));
                    positions.push(position);
                }
                Err(unscored) => judgements[position] = Some(unscored),
            }
        }
        for (position, judgement) in positions.into_iter().zip(verifier.verify_batch(&items)) {
            judgements[position] = Some(judgement);
        }
        bar.inc(episodes.len() as u64);
        for ((&index, mut episode), judgement) in chunk.iter().zip(episodes).zip(judgements) {
            episode.frames.iter_mut().for_each(|frame| frame.images.clear());
            judged.push((index, episode, judgement.expect("every episode judged")));
        }
    }
    bar.finish_and_clear();
    Ok((judged, references))
}

fn calibrate(args: CalibrateArgs) -> anyhow::Result<()> {
    let verifier = args.vlm.build(&args.verifier, &seeds_dataset(&args.data, args.reference.as_deref()))?;
    let oracle = VerifierKind::Oracle.build(None, None, Some(&args.vlm.oracle()), None, None).map_err(bad)?;
    let (judged, references) = judge_all(verifier.as_ref(), &args.data, args.reference.as_deref(), args.quiet || args.json)?;
    let mut pairs = Vec::new();
    for (_, episode, judgement) in &judged {
        let Some(score) = judgement.score() else { continue };
        let oracle_judgement = judge(oracle.as_ref(), episode, &references);
        let (Some(oracle_score), Some(oracle_success)) = (oracle_judgement.score(), oracle_judgement.success()) else { continue };
        pairs.push(s2s_verify::calibration::Paired { score, oracle_score, oracle_success });
    }
    if pairs.is_empty() {
        anyhow::bail!("no episode of {} could be scored by both verifiers{}", args.data.display(), unscored_summary(&judged));
    }
    let c = s2s_verify::calibration::calibrate(&pairs, args.gamma, args.recall);
    if args.json {
        println!(
            "{}",
            serde_json::json!({"verifier": verifier.name(), "reference": "oracle", "unscored": judged.len() - pairs.len(), "calibration": c})
        );
        return Ok(());
    }
    let show = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    println!("{} against the oracle on {} episodes, gamma {}", verifier.name(), c.episodes, c.gamma);
    println!();
    println!("|                 | oracle success | oracle failure |");
    println!("|---|---|---|");
    println!("| admitted        | {:>14} | {:>14} |", c.true_positives, c.false_positives);
    println!("| rejected        | {:>14} | {:>14} |", c.false_negatives, c.true_negatives);
    println!();
    println!("precision {}  recall {}  AUROC {}  Spearman {}", show(c.precision), show(c.recall), show(c.auroc), show(c.spearman));
    match c.best_gamma {
        Some(g) => println!("best gamma at recall >= {}: {g} (precision {})", c.target_recall, show(c.best_gamma_precision)),
        None => println!("no gamma reaches recall {}", c.target_recall),
    }
    let summary = unscored_summary(&judged);
    if !summary.is_empty() {
        println!("{}", summary.trim_start_matches("; "));
    }
    Ok(())
}

/// The dataset whose seeds are the references: --reference, else --data when it holds seeds,
/// else the run's dataset when --data is one of its iterations' rollouts.
fn seeds_dataset(data: &Path, reference: Option<&Path>) -> PathBuf {
    if let Some(reference) = reference {
        return reference.to_path_buf();
    }
    let has_seeds = LeRobotDataset::open(data).is_ok_and(|d| d.tasks().iter().any(|t| s2s_verify::reference::reference_seed_index(&d, t).is_some()));
    match run_dataset_of(data) {
        Some(run_dataset) if !has_seeds => run_dataset,
        _ => data.to_path_buf(),
    }
}

/// The run's dataset when `data` is one of its iterations' rollouts
/// (`RUN/iterations/iter-NNN/rollouts`, RUN holding config.toml and dataset/).
fn run_dataset_of(data: &Path) -> Option<PathBuf> {
    let iteration = data.parent()?;
    let iterations = iteration.parent()?;
    let run = iterations.parent()?;
    let is_iteration = iteration.file_name()?.to_str()?.starts_with("iter-") && iterations.file_name()? == "iterations";
    let dataset = run.join("dataset");
    (is_iteration && run.join("config.toml").is_file() && dataset.join("meta/info.json").is_file()).then_some(dataset)
}

/// The reference seed per instruction (see [`s2s_verify::reference`]).
pub fn reference_seeds(dataset: &LeRobotDataset, with_images: bool) -> anyhow::Result<Vec<Episode>> {
    Ok(s2s_verify::reference::reference_seeds(dataset, with_images)?)
}

pub fn judge(verifier: &dyn Verifier, episode: &Episode, references: &[Episode]) -> Judgement {
    match reference_for(episode, references) {
        Ok(reference) => verifier.verify(episode, reference),
        Err(unscored) => unscored,
    }
}

/// The reference seed of `episode`'s task, or the unscored judgement saying there is none.
fn reference_for<'a>(episode: &Episode, references: &'a [Episode]) -> Result<&'a Episode, Judgement> {
    references
        .iter()
        .find(|r| r.instruction == episode.instruction)
        .ok_or_else(|| Judgement::Unscored { reason: format!("no reference seed episode for '{}'", episode.instruction) })
}

/// "; N unscored: reason (count), ..." or nothing.
fn unscored_summary(judged: &[(u64, Episode, Judgement)]) -> String {
    let mut reasons: BTreeMap<&str, usize> = BTreeMap::new();
    for (_, _, judgement) in judged {
        if let Judgement::Unscored { reason } = judgement {
            *reasons.entry(reason.as_str()).or_default() += 1;
        }
    }
    if reasons.is_empty() {
        return String::new();
    }
    let total: usize = reasons.values().sum();
    let listed: Vec<String> = reasons.iter().map(|(reason, n)| format!("{reason} ({n}x)")).collect();
    format!("; {total} unscored: {}", listed.join("; "))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(Command::Calibrate(calibrate_args)) = args.command {
        return calibrate(calibrate_args);
    }
    let data = args.data.clone().expect("clap requires --data without a subcommand");
    if !(0.0..=10.0).contains(&args.gamma) {
        anyhow::bail!(bad(format!("gamma must be within 0-10, got {}", args.gamma)));
    }
    let verifier = args.vlm.build(&args.verifier, &seeds_dataset(&data, args.reference.as_deref()))?;
    if let Some(out) = &args.out {
        super::guard_output(out, &[&data], args.force, |path| path.is_file())?;
    }
    let (judged, _) = judge_all(verifier.as_ref(), &data, args.reference.as_deref(), args.quiet || args.json)?;
    let mut verdicts = Vec::new();
    for (index, episode, judgement) in &judged {
        verdicts.push(serde_json::json!({
            "episode_index": index,
            "score": judgement.score(),
            "success": judgement.success(),
            "predicate_success": episode.success(),
            "admitted": judgement.admitted(args.gamma),
            "judgement": judgement,
        }));
    }
    let scored = verdicts.iter().filter(|v| !v["score"].is_null()).count();
    let admitted = verdicts.iter().filter(|v| v["admitted"] == true).count();
    if let Some(path) = &args.out {
        let mut file = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
        for verdict in &verdicts {
            writeln!(file, "{verdict}")?;
        }
    }
    let summary = format!(
        "{}: {} episodes, {scored} scored, {} unscored, {admitted} admitted at gamma {}{}",
        verifier.name(),
        verdicts.len(),
        verdicts.len() - scored,
        args.gamma,
        unscored_summary(&judged)
    );
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "verifier": verifier.name(), "gamma": args.gamma, "episodes": verdicts.len(), "scored": scored,
                "unscored": verdicts.len() - scored, "admitted": admitted, "verdicts": verdicts,
            })
        );
        eprintln!("{summary}");
    } else {
        for verdict in &verdicts {
            println!(
                "episode {:>4}  score {:>5}  success {:>5}  admitted {}",
                verdict["episode_index"],
                verdict["score"].as_f64().map_or("-".to_string(), |s| format!("{s:.2}")),
                verdict["success"],
                verdict["admitted"]
            );
        }
        println!("{summary}");
    }
    if scored == 0 && !verdicts.is_empty() {
        anyhow::bail!("nothing could be scored{}", unscored_summary(&judged));
    }
    Ok(())
}
