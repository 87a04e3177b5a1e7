//! The target models' trainings in a child process, beside the collector loop.
//!
//! The target model trained on the seeds alone needs nothing from the loop, and the one trained
//! on the curated dataset needs only the final D, complete once the last rollouts are admitted
//! (before the last collector training). Each runs as `s2s worker train-target RUN_DIR NAME`
//! while the run goes on, so that the second core trains too (BENCHMARKS.md: two trainings side
//! by side make 1.8 times the samples/s of one).
//!
//! A process, not a thread: burn's Flex backend draws every random number (initialisation,
//! dropout) from one process-wide seeded generator, so two trainings in one process would
//! interleave their draws and neither would be deterministic. In a process of its own the
//! training is the computation the run would make itself (the same function, data and seed), and
//! the crash test checks that both give the same checkpoint.
//!
//! The child's stdout carries a line per event: `loaded` once it has read its data (the run waits
//! for it, so nothing is appended to D while the child reads it), `step N` as it trains, and
//! `done SUMMARY` after its checkpoint is saved. Its stderr is passed on to the run's. The child
//! ends itself when its stdin closes, so a killed run leaves nothing writing into its directory,
//! and a run that stops with an error kills its children. Either way the unfinished checkpoint
//! has no checkpoint.json and the rerun trains it again.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use s2s_policy::{EpisodeCache, TrainingSet};

use super::target_stage::{train_target_variant, variant};
use super::{Event, RunDir, saved_config, task_models, text_encoder};
use crate::EngineError;

/// The executable that serves `worker train-target` (the `s2s` binary), once enabled.
static WORKER: OnceLock<PathBuf> = OnceLock::new();

/// From now on, runs in this process train their target models in the background, in child
/// processes of `executable` (which must be `s2s`: it runs `executable worker train-target`).
/// Without it (the library's default, and the engine's own tests) they train after the loop, in
/// the run's process; the results are the same.
pub fn enable_background_training(executable: PathBuf) {
    let _ = WORKER.set(executable);
}

/// The trainings running beside a run.
#[derive(Default)]
pub(crate) struct Background {
    jobs: Vec<Job>,
}

struct Job {
    name: String,
    child: Child,
    started: Instant,
    /// Steps done, as the child last said.
    progress: Arc<AtomicU64>,
    /// Reads the child's stdout to its end; returns the `done` summary, and when it came, if it
    /// did.
    reader: Option<JoinHandle<Option<(String, Instant)>>>,
    /// Passes the child's stderr on; returns its last lines.
    stderr: Option<JoinHandle<Vec<String>>>,
}

impl Background {
    /// Starts training the target variant `name` in a child process, unless background training
    /// is off, the variant is already trained, or it is already running. Returns once the child
    /// has read its data.
    pub(crate) fn start(&mut self, dir: &RunDir, name: &str) -> Result<(), EngineError> {
        let Some(executable) = WORKER.get() else { return Ok(()) };
        let trained = dir.root.join("target").join(name).join("checkpoint").join("checkpoint.json").is_file();
        if trained || self.jobs.iter().any(|job| job.name == name) {
            return Ok(());
        }
        let mut child = Command::new(executable)
            .args(["worker", "train-target"])
            .arg(&dir.root)
            .arg(name)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|error| EngineError::io(executable, error))?;
        let stderr = BufReader::new(child.stderr.take().expect("piped"));
        let stderr = std::thread::spawn(move || {
            let mut tail = VecDeque::new();
            for line in stderr.lines().map_while(Result::ok) {
                eprintln!("{line}");
                tail.push_back(line);
                if tail.len() > 20 {
                    tail.pop_front();
                }
            }
            Vec::from(tail)
        });
        let mut lines = BufReader::new(child.stdout.take().expect("piped")).lines();
        let mut job = Job { name: name.to_string(), child, started: Instant::now(), progress: Arc::default(), reader: None, stderr: Some(stderr) };
        if !lines.by_ref().map_while(Result::ok).any(|line| line == "loaded") {
            return Err(job.failure());
        }
        let progress = Arc::clone(&job.progress);
        job.reader = Some(std::thread::spawn(move || {
            let mut summary = None;
            for line in lines.map_while(Result::ok) {
                if let Some(step) = line.strip_prefix("step ").and_then(|n| n.parse().ok()) {
                    progress.store(step, Ordering::Relaxed);
                } else if let Some(done) = line.strip_prefix("done ") {
                    summary = Some((done.to_string(), Instant::now()));
                }
            }
            summary
        }));
        self.jobs.push(job);
        Ok(())
    }

    /// If the variant `name` trains in the background, waits for it to end (as the stage
    /// `target NAME` of `iteration`, with its progress out of `steps`) and checks it succeeded.
    pub(crate) fn finish(&mut self, name: &str, iteration: u32, steps: u64, events: &mut dyn FnMut(Event)) -> Result<(), EngineError> {
        let Some(index) = self.jobs.iter().position(|job| job.name == name) else { return Ok(()) };
        let mut job = self.jobs.remove(index);
        let stage = format!("target {name}");
        events(Event::Stage { iteration, stage: &stage, total: steps });
        let reader = job.reader.take().expect("a started job has a reader");
        while !reader.is_finished() {
            events(Event::Progress { done: job.progress.load(Ordering::Relaxed) });
            std::thread::sleep(Duration::from_millis(200));
        }
        // The reader ends when the child's stdout closes, that is when the child exits.
        let summary = reader.join().ok().flatten();
        let succeeded = job.child.wait().is_ok_and(|status| status.success());
        match summary {
            Some((summary, done)) if succeeded => {
                // How long the training took, not how long it waited to be collected.
                let secs = (done - job.started).as_secs_f64();
                events(Event::StageDone { iteration, stage: &stage, secs, summary: format!("{summary} (trained beside the loop)") });
                Ok(())
            }
            _ => Err(job.failure()),
        }
    }
}

impl Job {
    /// Stops the child if it still runs, and names what went wrong from its last words.
    fn failure(&mut self) -> EngineError {
        let _ = self.child.kill();
        let status = self.child.wait().map_or_else(|error| error.to_string(), |status| status.to_string());
        let tail = self.stderr.take().and_then(|handle| handle.join().ok()).unwrap_or_default();
        let said = tail.iter().rev().find(|line| !line.trim().is_empty()).map_or("it said nothing", String::as_str);
        EngineError::Other(anyhow::anyhow!("the background training of target {} stopped ({status}): {said}", self.name))
    }
}

impl Drop for Job {
    fn drop(&mut self) {
        // A run that stops early takes its unfinished trainings with it.
        if self.child.try_wait().is_ok_and(|status| status.is_none()) {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// The worker's side (`s2s worker train-target RUN_DIR NAME`): the target variant `name` of
/// the run in `root`, its settings and data read and checked, ready to train.
pub struct TargetWorker {
    root: PathBuf,
    name: String,
    config: crate::RunConfig,
    features: s2s_data::DatasetFeatures,
    text_encoder: s2s_policy::TextEncoder,
    set: TrainingSet,
}

impl TargetWorker {
    pub fn open(root: &Path, name: &str) -> Result<TargetWorker, EngineError> {
        let config = saved_config(root)?;
        config.validate()?;
        let dir = RunDir { root: root.to_path_buf() };
        let dataset = dir.dataset();
        let variant = variant(&dir, name, &dataset)
            .ok_or_else(|| EngineError::BadInput(format!("'{name}' is not one of the run's target trainings (seeds-only, curated)")))?;
        let text_encoder = text_encoder(&config)?;
        let (_, features) = task_models(&config)?;
        let set = TrainingSet::load_cached(&variant.datasets, variant.keep, &mut EpisodeCache::default(), |_, _| {})?;
        Ok(TargetWorker { root: root.to_path_buf(), name: variant.name.to_string(), config, features, text_encoder, set })
    }

    /// Trains exactly as the run would, saves the checkpoint in the run directory, and reports on
    /// `out` as the module's protocol says.
    pub fn serve(self, out: &mut dyn Write) -> Result<(), EngineError> {
        let dir = RunDir { root: self.root.clone() };
        let dataset = dir.dataset();
        let variant = variant(&dir, &self.name, &dataset).expect("checked when opened");
        let said = |error: std::io::Error| EngineError::io(Path::new("stdout"), error);
        writeln!(out, "loaded").and_then(|()| out.flush()).map_err(said)?;
        let summary = train_target_variant(&variant, &self.set, &self.config, &self.features, &self.text_encoder, &mut |done| {
            // A closed stdout means the run is gone; the stdin watch ends this process then.
            let _ = writeln!(out, "step {done}").and_then(|()| out.flush());
        })?;
        writeln!(out, "done {summary}").and_then(|()| out.flush()).map_err(said)
    }
}
