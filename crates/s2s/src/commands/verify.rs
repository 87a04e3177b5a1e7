use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use s2s_data::{Episode, LeRobotDataset, Origin};
use s2s_verify::{Judgement, VerifierKind};

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// The dataset whose episodes to score.
    #[arg(long, required = true)]
    data: Option<PathBuf>,
    /// `oracle` (default), `success-only` or `none`.
    #[arg(long, default_value = "oracle")]
    verifier: String,
    /// Where the reference seed episodes are (default: the seeds in --data itself).
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Admission threshold gamma (0-10).
    #[arg(long, default_value_t = 6.0)]
    gamma: f32,
    /// Write one verdict per line (JSONL) here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object (episodes, scored, unscored, admitted, verdicts).
    #[arg(long)]
    json: bool,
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
    /// The verifier to calibrate: success-only or none (the oracle is the reference).
    #[arg(long)]
    verifier: String,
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
}

fn calibrate(args: CalibrateArgs) -> anyhow::Result<()> {
    let kind = VerifierKind::parse(&args.verifier)
        .ok_or_else(|| s2s_policy::PolicyError::Data(format!("unknown verifier '{}' (oracle, success-only, none)", args.verifier)))?;
    let verifier = kind.build();
    let oracle = VerifierKind::Oracle.build();
    let dataset = LeRobotDataset::open(&args.data)?;
    let references = match &args.reference {
        Some(dir) => reference_seeds(&LeRobotDataset::open(dir)?)?,
        None => reference_seeds(&dataset)?,
    };
    let mut pairs = Vec::new();
    for meta in dataset.episodes() {
        let episode = dataset.read_episode(meta.episode_index, false)?;
        let Some(score) = judge(verifier.as_ref(), &episode, &references).score() else { continue };
        let oracle_judgement = judge(oracle.as_ref(), &episode, &references);
        let (Some(oracle_score), Some(oracle_success)) = (oracle_judgement.score(), oracle_judgement.success()) else { continue };
        pairs.push(s2s_verify::calibration::Paired { score, oracle_score, oracle_success });
    }
    if pairs.is_empty() {
        anyhow::bail!("no episode of {} could be scored by both verifiers", args.data.display());
    }
    let c = s2s_verify::calibration::calibrate(&pairs, args.gamma, args.recall);
    if args.json {
        println!("{}", serde_json::json!({"verifier": verifier.name(), "reference": "oracle", "calibration": c}));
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
    Ok(())
}

/// The first successful seed episode per instruction: the reference a rollout is judged against.
pub fn reference_seeds(dataset: &LeRobotDataset) -> anyhow::Result<Vec<Episode>> {
    let mut references: Vec<Episode> = Vec::new();
    for meta in dataset.episodes() {
        let is_seed = meta.provenance.as_ref().is_some_and(|p| p.origin == Origin::Seed);
        let success = meta.outcome.as_ref().is_none_or(|o| o.success);
        let task = meta.tasks.first().cloned().unwrap_or_default();
        if is_seed && success && !references.iter().any(|r| r.instruction == task) {
            references.push(dataset.read_episode(meta.episode_index, false)?);
        }
    }
    Ok(references)
}

pub fn judge(verifier: &dyn s2s_verify::Verifier, episode: &Episode, references: &[Episode]) -> Judgement {
    match references.iter().find(|r| r.instruction == episode.instruction) {
        Some(reference) => verifier.verify(episode, reference),
        None => Judgement::Unscored { reason: format!("no reference seed episode for '{}'", episode.instruction) },
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(Command::Calibrate(calibrate_args)) = args.command {
        return calibrate(calibrate_args);
    }
    let data = args.data.clone().expect("clap requires --data without a subcommand");
    if !(0.0..=10.0).contains(&args.gamma) {
        anyhow::bail!(s2s_policy::PolicyError::Data(format!("gamma must be within 0-10, got {}", args.gamma)));
    }
    let kind = VerifierKind::parse(&args.verifier)
        .ok_or_else(|| s2s_policy::PolicyError::Data(format!("unknown verifier '{}' (oracle, success-only, none)", args.verifier)))?;
    let verifier = kind.build();
    let dataset = LeRobotDataset::open(&data)?;
    let references = match &args.reference {
        Some(dir) => reference_seeds(&LeRobotDataset::open(dir)?)?,
        None => reference_seeds(&dataset)?,
    };
    let mut verdicts = Vec::new();
    for meta in dataset.episodes() {
        let episode = dataset.read_episode(meta.episode_index, false)?;
        let judgement = judge(verifier.as_ref(), &episode, &references);
        verdicts.push(serde_json::json!({
            "episode_index": meta.episode_index,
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
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "verifier": verifier.name(), "gamma": args.gamma, "episodes": verdicts.len(), "scored": scored,
                "unscored": verdicts.len() - scored, "admitted": admitted, "verdicts": verdicts,
            })
        );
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
        println!("{}: {} episodes, {scored} scored, {} unscored, {admitted} admitted at gamma {}", verifier.name(), verdicts.len(), verdicts.len() - scored, args.gamma);
    }
    if scored == 0 && !verdicts.is_empty() {
        anyhow::bail!("nothing could be scored");
    }
    Ok(())
}
