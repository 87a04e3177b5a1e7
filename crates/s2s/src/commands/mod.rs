//! One module per subcommand.

pub mod compare;
pub mod data;
pub mod eval;
pub mod expert;
pub mod metrics;
pub mod model;
pub mod run;
pub mod seeds;
pub mod sim;
pub mod tasks;
pub mod train;
pub mod verify;

use s2s_sim::SimError;

/// Whether an error came from the user's input (exit 2) rather than from running (exit 1).
pub fn is_bad_input(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        matches!(cause.downcast_ref::<s2s_engine::EngineError>(), Some(s2s_engine::EngineError::Config(_)))
            || matches!(
            cause.downcast_ref::<SimError>(),
            Some(SimError::UnknownTask { .. } | SimError::BadTaskSpec { .. } | SimError::BadScene { .. } | SimError::BadImageSize { .. })
        ) || matches!(
            cause.downcast_ref::<s2s_data::DataError>(),
            Some(
                s2s_data::DataError::NotADataset { .. }
                    | s2s_data::DataError::UnsupportedVersion { .. }
                    | s2s_data::DataError::Corrupt { .. }
                    | s2s_data::DataError::Mismatch(_)
            )
        ) || matches!(
            cause.downcast_ref::<s2s_policy::PolicyError>(),
            Some(
                s2s_policy::PolicyError::Checkpoint { .. }
                    | s2s_policy::PolicyError::Weights(_)
                    | s2s_policy::PolicyError::UnknownPreset(_)
                    | s2s_policy::PolicyError::Data(_)
            )
        )
    })
}

/// Default number of worker threads: the machine's cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A progress bar on stderr (hidden when `quiet`).
pub fn progress_bar(total: u64, message: &str, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message(message.to_string());
    bar
}

/// For crash tests: with `S2S_DEBUG_PAUSE_APPEND=<stage>` (`files` or `meta`), an append stops at
/// that stage, says so on stderr and waits, so a test can kill the process exactly there.
pub fn debug_append_hook() -> impl FnMut(&str) {
    let pause_at = std::env::var("S2S_DEBUG_PAUSE_APPEND").ok();
    move |stage: &str| {
        if pause_at.as_deref() == Some(stage) {
            eprintln!("paused in append at stage {stage}");
            std::thread::sleep(std::time::Duration::from_secs(600));
        }
    }
}
