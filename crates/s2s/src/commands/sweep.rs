use std::path::PathBuf;

/// Runs one configuration under several run seeds, each an ordinary run in OUT/seed-S (resumed
/// or reused when it is there), and reports the mean and spread of every figure over the seeds
/// (OUT/sweep.json, OUT/sweep.md, OUT/report.html).
#[derive(clap::Args)]
pub struct Args {
    /// A TOML file of run settings (as `s2s run --config`; its `seed` is replaced by each of --seeds).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The run seeds, comma-separated (at least one, no repeats).
    #[arg(long, value_delimiter = ',', required = true)]
    seeds: Vec<u64>,
    /// The sweep directory.
    #[arg(long, default_value = "runs/sweep")]
    out: PathBuf,
    /// Start each seed's run as a fork (`s2s run --fork`) of this other sweep's run of the same
    /// seed, FORK/seed-S: a verifier or gamma ablation over the seeds of a finished sweep.
    #[arg(long)]
    fork: Option<PathBuf>,
    /// The iteration of each forked run whose rollouts are made again (default 0).
    #[arg(long, requires = "fork")]
    fork_at: Option<u32>,
    /// No progress bars or stage lines.
    #[arg(long)]
    quiet: bool,
    /// Print sweep.json at the end.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = super::run::read_config(args.config.as_deref())?;
    // A sweep writes only into its own directory: a new or empty one, or an earlier sweep's.
    if args.out.exists() {
        let entries: Vec<String> = std::fs::read_dir(&args.out)
            .map_err(|error| super::bad_input(format!("--out {}: {error} (a sweep needs a directory)", args.out.display())))?
            .filter_map(|entry| entry.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .collect();
        if let Some(other) =
            entries.iter().find(|name| !(name.starts_with("seed-") || *name == "sweep.json" || *name == "sweep.md" || *name == "report.html"))
        {
            return Err(super::bad_input(format!(
                "--out {} holds {other}, which is not a sweep's; choose a new or empty directory",
                args.out.display()
            )));
        }
    }
    if let Some(from) = &args.fork {
        super::guard_output(&args.out, &[from.as_path()], true, |_| true)?;
    }
    let quiet = args.quiet || args.json;
    let mut display = super::run::stage_display(quiet);
    let mut current = None;
    let report = s2s_engine::sweep::sweep(
        &args.out,
        &config,
        &args.seeds,
        args.fork.as_deref().map(|f| (f, args.fork_at.unwrap_or(0))),
        super::default_threads(),
        |seed, event| {
            if current != Some(seed) && !quiet {
                eprintln!("seed {seed}: {}", s2s_engine::sweep::seed_dir(&args.out, seed).display());
            }
            current = Some(seed);
            display(event);
        },
    )?;
    if args.json {
        println!("{}", serde_json::to_string(&report).expect("serialises"));
    } else {
        println!("{}", report.markdown());
        println!("sweep: {} (and report.html beside it)", args.out.join("sweep.md").display());
    }
    Ok(())
}
