//! One module per subcommand.

pub mod expert;
pub mod seeds;
pub mod sim;
pub mod tasks;

use s2s_sim::SimError;

/// Whether an error came from the user's input (exit 2) rather than from running (exit 1).
pub fn is_bad_input(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        matches!(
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
