//! `s2s worker`: work a run hands to a child process of its own (not for users; hidden).

use std::io::Read;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Train and evaluate one of a run's target models (seeds-only or curated), reporting on
    /// stdout; the run starts this beside its collector loop (s2s-engine's `run::background`).
    TrainTarget {
        /// The run directory.
        run_dir: PathBuf,
        /// seeds-only or curated.
        name: String,
        /// Threads of its evaluations (the run's).
        #[arg(long)]
        threads: Option<usize>,
    },
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::TrainTarget { run_dir, name, threads } => {
            if threads == Some(0) {
                return Err(super::bad_input("--threads must be at least 1"));
            }
            // What it is given is checked before the watch starts, so a mistake is reported even
            // with stdin closed; the data is read after, so a run killed meanwhile stops it too.
            let worker = s2s_engine::run::TargetWorker::open(&run_dir, &name)?;
            exit_when_stdin_closes();
            Ok(worker.serve(threads.unwrap_or_else(super::default_threads), &mut std::io::stdout().lock())?)
        }
    }
}

/// The run holds this process's stdin open while it lives: when it closes (the run ended or was
/// killed), this process ends at once, before it could write into a run that is gone or resumed.
fn exit_when_stdin_closes() {
    std::thread::spawn(|| {
        let mut buffer = [0u8; 64];
        while std::io::stdin().read(&mut buffer).is_ok_and(|n| n > 0) {}
        std::process::exit(3);
    });
}
