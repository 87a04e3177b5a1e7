use std::path::PathBuf;

use s2s_engine::RunConfig;
use s2s_engine::experiment::{PaperSettings, paper};

/// Experiments built on runs.
#[derive(clap::Subcommand)]
pub enum Command {
    /// The paper's Tables I-III (target model on seeds vs curated data, MimicGen vs Seed2Scale,
    /// trajectory quality), the collector's curve and the verifier ablation, from a finished run.
    Paper(PaperArgs),
}

#[derive(clap::Args)]
pub struct PaperArgs {
    /// A finished `s2s run` directory (read only). Without it the built-in default run is run
    /// (or resumed) in OUT/run first.
    #[arg(long)]
    run: Option<PathBuf>,
    /// Where the MimicGen data, the extra target model, tables.json and tables.md go (a rerun
    /// picks up where one stopped).
    #[arg(long, default_value = "runs/paper")]
    out: PathBuf,
    /// The replay column's shift of the object's start, mm.
    #[arg(long, default_value_t = 5.0)]
    perturb_mm: f64,
    /// No progress bars or stage lines.
    #[arg(long)]
    quiet: bool,
    /// Print tables.json instead of tables.md.
    #[arg(long)]
    json: bool,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    let Command::Paper(args) = command;
    if !(args.perturb_mm.is_finite() && (0.0..=100.0).contains(&args.perturb_mm)) {
        return Err(super::bad_input(format!("--perturb-mm must be within 0-100, got {:e}", args.perturb_mm)));
    }
    let quiet = args.quiet || args.json;
    super::guard_output(&args.out, &args.run.iter().map(PathBuf::as_path).collect::<Vec<_>>(), true, |out| {
        // A rerun continues an experiment directory; anything else is left alone.
        out.join("tables.json").is_file() || out.join("mimicgen").is_dir() || out.join("run").is_dir()
    })?;
    let run_dir = match &args.run {
        Some(run) => run.clone(),
        None => {
            let root = args.out.join("run");
            let config = if root.join("config.toml").is_file() { s2s_engine::run::saved_config(&root)? } else { RunConfig::default() };
            s2s_engine::run(&root, &config, super::default_threads(), super::run::stage_display(quiet))?;
            root
        }
    };
    let settings = PaperSettings { perturb_mm: args.perturb_mm, threads: super::default_threads(), ..PaperSettings::default() };
    let tables = paper(&run_dir, &args.out, &settings, super::run::stage_display(quiet))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&tables)?);
    } else {
        println!("{}", s2s_engine::experiment::markdown(&tables));
        println!("tables: {} and {}", args.out.join("tables.md").display(), args.out.join("tables.json").display());
    }
    Ok(())
}
