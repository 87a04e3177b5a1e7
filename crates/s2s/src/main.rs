//! `s2s`: the seed2scale command line. It parses arguments, resolves settings and calls the
//! library crates; the work happens there.

mod commands;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// seed2scale: from 4 seed demonstrations to a large, verified robot dataset.
#[derive(Parser)]
#[command(name = "s2s", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// On an error, print every cause in full (tool output, long lists) instead of one line.
    #[arg(long, global = true)]
    verbose: bool,
}

#[derive(Subcommand)]
#[allow(clippy::large_enum_variant, reason = "parsed once per process")]
enum Command {
    /// Run the self-evolving loop: seeds -> collector -> rollouts -> verifier -> dataset, repeated.
    Run(commands::run::Args),
    /// Compare runs: success per iteration side by side.
    Compare(commands::compare::Args),
    /// Run one configuration under several run seeds; report the mean and spread over them.
    Sweep(commands::sweep::Args),
    /// List the built-in tasks.
    Tasks(commands::tasks::Args),
    /// Run the scripted expert over a task's evaluation grid and print its success rate.
    Expert(commands::expert::Args),
    /// Record the 4 seed demonstrations of a task (quadrant centres or corners, `--at`) as a LeRobotDataset v3.0.
    Seeds(commands::seeds::Args),
    /// Dataset utilities: check, info, merge, recover, retime.
    #[command(subcommand)]
    Data(commands::data::Command),
    /// The paper's trajectory-quality metrics of a dataset's action trajectories.
    Metrics(commands::metrics::Args),
    /// Train a model.
    #[command(subcommand)]
    Train(commands::train::Command),
    /// Evaluate a policy checkpoint (any family) on a task's evaluation grid.
    Eval(commands::eval::Args),
    /// Replay each episode's recorded actions open loop from its recorded start; report how many
    /// still succeed (optionally with the object's start shifted).
    Replay(commands::replay::Args),
    /// The MimicGen baseline: new demonstrations from a seed dataset's segments, moved to new
    /// object poses and executed; the successful ones written as a dataset.
    Mimicgen(commands::mimicgen::Args),
    /// Experiments on finished runs: `paper` writes the paper's tables.
    #[command(subcommand)]
    Experiment(commands::experiment::Command),
    /// Score every episode of a dataset with a verifier.
    Verify(commands::verify::Args),
    /// Model presets.
    #[command(subcommand)]
    Model(commands::model::Command),
    /// Simulator utilities.
    #[command(subcommand)]
    Sim(commands::sim::Command),
    /// Work a run hands to a child process (internal).
    #[command(subcommand, hide = true)]
    Worker(commands::worker::Command),
}

/// Exit codes: 1 for a failure while running, 2 for bad input (clap uses 2 as well).
pub const EXIT_FAILURE: u8 = 1;
pub const EXIT_BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    // First: in an environment process of a pool this serves the pool and exits.
    s2s_sim::serve_env_worker_if_asked();
    s2s_sim::render::rasterise_on_the_calling_thread();
    s2s_policy::train::one_kernel_thread_unless_told();
    let cli = Cli::parse();
    // Runs train their target models in child processes of this binary, beside the collector
    // loop (the same results; S2S_BACKGROUND_TRAINING=0 trains them after the loop instead).
    if std::env::var_os("S2S_BACKGROUND_TRAINING").is_none_or(|v| v != "0")
        && let Some(executable) = s2s_sim::this_program()
    {
        s2s_engine::run::enable_background_training(executable);
    }
    let result = match cli.command {
        Command::Run(args) => commands::run::run(args),
        Command::Compare(args) => commands::compare::run(args),
        Command::Sweep(args) => commands::sweep::run(args),
        Command::Tasks(args) => commands::tasks::run(args),
        Command::Expert(args) => commands::expert::run(args),
        Command::Seeds(args) => commands::seeds::run(args),
        Command::Sim(command) => commands::sim::run(command),
        Command::Data(command) => commands::data::run(command),
        Command::Metrics(args) => commands::metrics::run(args),
        Command::Train(command) => commands::train::run(command),
        Command::Eval(args) => commands::eval::run(args),
        Command::Model(command) => commands::model::run(command),
        Command::Verify(args) => commands::verify::run(args),
        Command::Replay(args) => commands::replay::run(args),
        Command::Mimicgen(args) => commands::mimicgen::run(args),
        Command::Experiment(command) => commands::experiment::run(command),
        Command::Worker(command) => commands::worker::run(command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            let bad_input = commands::is_bad_input(&error);
            if cli.verbose {
                eprintln!("error: {error:#}");
            } else {
                eprintln!("error: {}", commands::one_line(&error));
            }
            ExitCode::from(if bad_input { EXIT_BAD_INPUT } else { EXIT_FAILURE })
        }
    }
}
