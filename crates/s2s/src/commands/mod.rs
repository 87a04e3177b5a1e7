//! One module per subcommand.

pub mod compare;
pub mod data;
pub mod eval;
pub mod experiment;
pub mod expert;
pub mod metrics;
pub mod mimicgen;
pub mod model;
pub mod replay;
pub mod run;
pub mod seeds;
pub mod sim;
pub mod sweep;
pub mod tasks;
pub mod train;
pub mod verify;
pub mod worker;

use std::path::{Path, PathBuf};

use anyhow::Context;
use s2s_data::{DataError, LeRobotDataset};
use s2s_engine::EngineError;
use s2s_policy::PolicyError;
use s2s_sim::SimError;

/// An error in what the user asked for (a flag, a config value): exit 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// A [`BadInput`] as an `anyhow::Error`.
pub fn bad_input(message: impl Into<String>) -> anyhow::Error {
    BadInput(message.into()).into()
}

fn sim_is_bad_input(error: &SimError) -> bool {
    matches!(
        error,
        SimError::UnknownTask { .. }
            | SimError::BadTaskSpec { .. }
            | SimError::BadScene { .. }
            | SimError::BadImageSize { .. }
            | SimError::BadState(_)
    )
}

fn data_is_bad_input(error: &DataError) -> bool {
    matches!(
        error,
        DataError::NotADataset { .. }
            | DataError::UnsupportedVersion { .. }
            | DataError::Corrupt { .. }
            | DataError::Mismatch(_)
            | DataError::PendingAppend { .. }
    )
}

fn policy_is_bad_input(error: &PolicyError) -> bool {
    match error {
        PolicyError::Checkpoint { .. } | PolicyError::Weights(_) | PolicyError::UnknownPreset(_) | PolicyError::Data(_) | PolicyError::Config(_) => {
            true
        }
        PolicyError::Dataset(data) => data_is_bad_input(data),
        PolicyError::Io { .. } | PolicyError::Diverged { .. } | PolicyError::Inference(_) => false,
    }
}

fn engine_is_bad_input(error: &EngineError) -> bool {
    match error {
        EngineError::Config(_) | EngineError::BadInput(_) => true,
        EngineError::Sim(sim) => sim_is_bad_input(sim),
        EngineError::Data(data) => data_is_bad_input(data),
        EngineError::Policy(policy) => policy_is_bad_input(policy),
        EngineError::Other(other) => is_bad_input(other),
        EngineError::Io { .. } | EngineError::Verifier(_) => false,
    }
}

/// Whether an error came from the user's input (exit 2) rather than from running (exit 1).
/// Exit 2 means the user's input: a flag, a config, a task, a dataset or checkpoint they gave.
pub fn is_bad_input(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause.downcast_ref::<BadInput>().is_some()
            || cause.downcast_ref::<EngineError>().is_some_and(engine_is_bad_input)
            || cause.downcast_ref::<SimError>().is_some_and(sim_is_bad_input)
            || cause.downcast_ref::<DataError>().is_some_and(data_is_bad_input)
            || cause.downcast_ref::<PolicyError>().is_some_and(policy_is_bad_input)
    })
}

/// The error as one line: each cause's first line, a cause that only repeats the one before
/// (an OS error both wrapped and quoted) dropped, cut to a readable length. `--verbose` prints
/// the full chain.
pub fn one_line(error: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in error.chain() {
        let text = cause.to_string();
        let first = text.lines().map(str::trim).find(|l| !l.is_empty()).unwrap_or("").to_string();
        let first = if text.lines().filter(|l| !l.trim().is_empty()).count() > 1 { format!("{first} ...") } else { first };
        if first.is_empty() || parts.iter().any(|p| p.contains(first.trim_end_matches(" ..."))) {
            continue;
        }
        parts.push(first);
    }
    let line = parts.join(": ");
    const MAX: usize = 400;
    if line.chars().count() > MAX { format!("{}... (--verbose shows all)", line.chars().take(MAX).collect::<String>()) } else { line }
}

/// Refuses to write `out` where it would destroy or nest into something: inside one of
/// `inputs` or around one, or (unless `force`) over an existing file or a non-empty
/// directory. With `force`, only an output of the same kind (`replaceable`) is replaced.
pub fn guard_output(out: &Path, inputs: &[&Path], force: bool, replaceable: impl Fn(&Path) -> bool) -> anyhow::Result<()> {
    let resolved = resolve(out);
    for input in inputs {
        let input_resolved = resolve(input);
        if resolved.starts_with(&input_resolved) || input_resolved.starts_with(&resolved) {
            return Err(bad_input(format!(
                "output {} would be inside (or contain) the input {}; choose an output outside it",
                out.display(),
                input.display()
            )));
        }
    }
    refuse_inside_data(out, false)?;
    let exists = std::fs::symlink_metadata(out).is_ok();
    let non_empty = out.is_file() || std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_some());
    if exists && non_empty {
        if !force {
            return Err(bad_input(format!("{} already exists; choose another output or pass --force to replace it", out.display())));
        }
        if !replaceable(out) {
            return Err(bad_input(format!("{} exists and is not something --force may replace; choose another output", out.display())));
        }
    }
    Ok(())
}

/// Refuses to write at `path` (an output, a cache, a video) when it would lie inside a dataset
/// or a checkpoint (or, with `or_be_one`, be one): nothing but their own writers changes those.
pub fn refuse_inside_data(path: &Path, or_be_one: bool) -> anyhow::Result<()> {
    let resolved = resolve(path);
    for ancestor in resolved.ancestors().skip(usize::from(!or_be_one)) {
        let (what, marker) = if ancestor.join("meta/info.json").is_file() {
            ("dataset", true)
        } else if ancestor.join("checkpoint.json").is_file() {
            ("checkpoint", true)
        } else {
            ("", false)
        };
        if marker {
            return Err(bad_input(format!("{} is inside the {what} {}; choose a path outside it", path.display(), ancestor.display())));
        }
    }
    Ok(())
}

/// Writes a new dataset at `out` through a hidden sibling (`.NAME.s2s-partial`) that `build`
/// fills and that is renamed into place only once it is whole: a killed or failed first write
/// leaves no `out` behind, and the next run clears the sibling and starts again. With
/// `replace`, a dataset already at `out` is removed just before the rename.
pub fn write_new_dataset<T>(out: &Path, replace: bool, build: impl FnOnce(&Path) -> anyhow::Result<T>) -> anyhow::Result<T> {
    let name = out.file_name().and_then(|n| n.to_str()).ok_or_else(|| bad_input(format!("{} names no directory", out.display())))?;
    let staging = out.with_file_name(format!(".{name}.s2s-partial"));
    clear_partial_dataset(&staging)?;
    let built = build(&staging);
    if built.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
        return built;
    }
    if replace && out.join("meta/info.json").is_file() {
        LeRobotDataset::open(out).with_context(|| format!("--force: {} is not a dataset I can replace", out.display()))?;
        std::fs::remove_dir_all(out).with_context(|| format!("cannot remove {}", out.display()))?;
    } else if out.is_dir() {
        // An empty directory (guard_output let nothing else through).
        std::fs::remove_dir(out).with_context(|| format!("cannot replace the empty directory {}", out.display()))?;
    }
    std::fs::rename(&staging, out).with_context(|| format!("cannot move the new dataset to {}", out.display()))?;
    built
}

/// Removes what an interrupted [`write_new_dataset`] left at `staging`: only a directory of
/// plain files that is empty or holds a dataset's metadata, never a link or anything else.
fn clear_partial_dataset(staging: &Path) -> anyhow::Result<()> {
    let Ok(meta) = std::fs::symlink_metadata(staging) else { return Ok(()) };
    let ours = meta.is_dir()
        && s2s_data::lerobot::refuse_links_below(staging).is_ok()
        && (std::fs::read_dir(staging).is_ok_and(|mut d| d.next().is_none()) || staging.join("meta/info.json").is_file());
    if !ours {
        return Err(bad_input(format!("{} is in the way of the new dataset and is not a partial one; remove it", staging.display())));
    }
    std::fs::remove_dir_all(staging).with_context(|| format!("cannot remove the partial dataset {}", staging.display()))
}

/// `path` made absolute, with the part that exists resolved through links.
fn resolve(path: &Path) -> PathBuf {
    let absolute = if path.is_absolute() { path.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(path) };
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(canonical) = existing.canonicalize() {
            return rest.iter().rev().fold(canonical, |acc: PathBuf, part| acc.join(part));
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                existing = parent;
            }
            _ => return absolute,
        }
    }
}

/// Creates `dir` (and parents) and checks a file can be written in it, before any long work.
pub fn ensure_writable_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let probe = dir.join(".s2s-write-test");
    std::fs::write(&probe, b"").with_context(|| format!("cannot write into {}", dir.display()))?;
    let _ = std::fs::remove_file(probe);
    Ok(())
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
