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
//! A child evaluates its model too, on every task's grid and held-out starts, as the run would
//! (the same functions, files and thread count), so that this also leaves the run's path.
//!
//! The child's stdout carries a line per event: `loaded` once it has read its data (the run waits
//! for it, so nothing is appended to D while the child reads it), then the run's own events
//! ([`Event`]: `stage`, `progress`, `done`, tab-separated), which the run shows when it comes to
//! the target stage. Its stderr is passed on to the run's. The child ends itself when its stdin
//! closes, so a killed run leaves nothing writing into its directory, and a run that stops with
//! an error kills its children. Either way what the child had not finished has no completion
//! marker (checkpoint.json, eval.json, held-out-sealed.json) and the rerun does it again.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread::JoinHandle;
use std::time::Duration;

use s2s_policy::{EpisodeCache, TrainingSet};

use super::held_out::held_out_model;
use super::target_stage::{train_and_evaluate_target, variant};
use super::{Event, RunDir, saved_config, task_models, text_encoder};
use crate::EngineError;

/// The executable that serves `worker train-target` (the `s2s` binary), once enabled.
static WORKER: OnceLock<PathBuf> = OnceLock::new();

/// From now on, runs in this process train their target models in the background, in child
/// processes of `executable` (which must be `s2s`: it runs `executable worker train-target`;
/// the binary passes `/proc/self/exe`, so a rebuild during a run does not change the program).
/// Without it (the library's default) they train after the loop, in the run's process; the
/// results are the same.
pub fn enable_background_training(executable: PathBuf) {
    let _ = WORKER.set(executable);
}

/// The trainings running beside a run.
#[derive(Default)]
pub(crate) struct Background {
    jobs: Vec<Job>,
}

/// An event of a child, as it said it.
enum Said {
    Stage { iteration: u32, total: u64, stage: String },
    Progress(u64),
    Done { iteration: u32, secs: f64, stage: String, summary: String },
}

impl Said {
    fn line(event: &Event) -> String {
        let clean = |text: &str| text.replace(['\t', '\n'], " ");
        match event {
            Event::Stage { iteration, stage, total } => format!("stage\t{iteration}\t{total}\t{}", clean(stage)),
            Event::Progress { done } => format!("progress\t{done}"),
            Event::StageDone { iteration, stage, secs, summary } => format!("done\t{iteration}\t{secs}\t{}\t{}", clean(stage), clean(summary)),
        }
    }

    fn parse(line: &str) -> Option<Said> {
        let fields: Vec<&str> = line.split('\t').collect();
        match fields.as_slice() {
            ["stage", iteration, total, stage] => {
                Some(Said::Stage { iteration: iteration.parse().ok()?, total: total.parse().ok()?, stage: stage.to_string() })
            }
            ["progress", done] => Some(Said::Progress(done.parse().ok()?)),
            ["done", iteration, secs, stage, summary] => Some(Said::Done {
                iteration: iteration.parse().ok()?,
                secs: secs.parse().ok()?,
                stage: stage.to_string(),
                summary: summary.to_string(),
            }),
            _ => None,
        }
    }

    fn show(&self, events: &mut dyn FnMut(Event)) {
        match self {
            Said::Stage { iteration, total, stage } => events(Event::Stage { iteration: *iteration, stage, total: *total }),
            Said::Progress(done) => events(Event::Progress { done: *done }),
            Said::Done { iteration, secs, stage, summary } => {
                events(Event::StageDone { iteration: *iteration, stage, secs: *secs, summary: format!("{summary} (beside the loop)") });
            }
        }
    }
}

struct Job {
    name: String,
    child: Child,
    /// What the child said and the run has not shown yet (consecutive progress kept as one).
    said: Arc<Mutex<VecDeque<Said>>>,
    /// Reads the child's stdout to its end.
    reader: Option<JoinHandle<()>>,
    /// Passes the child's stderr on; returns its last lines.
    stderr: Option<JoinHandle<Vec<String>>>,
}

impl Background {
    /// Starts the target variant `name`'s training and evaluation in a child process (evaluating
    /// with `threads` threads), unless background training is off, it is already done (every
    /// completion marker there), or it is already running. Returns once the child has read its
    /// data.
    pub(crate) fn start(&mut self, dir: &RunDir, config: &crate::RunConfig, name: &str, threads: usize) -> Result<(), EngineError> {
        let Some(executable) = WORKER.get() else { return Ok(()) };
        let root = dir.root.join("target").join(name);
        let done = root.join("checkpoint").join("checkpoint.json").is_file()
            && root.join("eval.json").is_file()
            && (config.held_out_episodes == 0 || root.join(super::held_out::HELD_OUT_FILE).is_file());
        if done || self.jobs.iter().any(|job| job.name == name) {
            return Ok(());
        }
        let mut child = Command::new(executable)
            .args(["worker", "train-target"])
            .arg(&dir.root)
            .arg(name)
            .arg("--threads")
            .arg(threads.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|error| EngineError::io(executable, error))?;
        let stderr = child.stderr.take().expect("piped");
        let stderr = std::thread::spawn(move || {
            let mut tail = VecDeque::new();
            for line in lines_of(stderr) {
                // Passed on, unless the run's own stderr is gone; drained either way.
                let _ = writeln!(std::io::stderr().lock(), "{line}");
                tail.push_back(line);
                if tail.len() > 20 {
                    tail.pop_front();
                }
            }
            Vec::from(tail)
        });
        let mut lines = lines_of(child.stdout.take().expect("piped"));
        let mut job = Job { name: name.to_string(), child, said: Arc::default(), reader: None, stderr: Some(stderr) };
        if !lines.by_ref().any(|line| line == "loaded") {
            return Err(job.failure());
        }
        let said = Arc::clone(&job.said);
        job.reader = Some(std::thread::spawn(move || {
            for event in lines.filter_map(|line| Said::parse(&line)) {
                let mut said = said.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                if let (Some(Said::Progress(_)), Said::Progress(_)) = (said.back(), &event) {
                    said.pop_back();
                }
                said.push_back(event);
            }
        }));
        self.jobs.push(job);
        Ok(())
    }

    /// If the variant `name` runs in the background, shows what it did and does, waits for it
    /// to end and checks it succeeded.
    pub(crate) fn finish(&mut self, name: &str, events: &mut dyn FnMut(Event)) -> Result<(), EngineError> {
        let Some(index) = self.jobs.iter().position(|job| job.name == name) else { return Ok(()) };
        let mut job = self.jobs.remove(index);
        let reader = job.reader.take().expect("a started job has a reader");
        loop {
            // Checked before draining, so nothing said before the end is left unshown.
            let ended = reader.is_finished();
            let said: Vec<Said> = job.said.lock().unwrap_or_else(std::sync::PoisonError::into_inner).drain(..).collect();
            for event in &said {
                event.show(events);
            }
            if ended {
                break;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        // The reader ends when the child's stdout closes, that is when the child exits.
        let _ = reader.join();
        if job.child.wait().is_ok_and(|status| status.success()) { Ok(()) } else { Err(job.failure()) }
    }
}

/// The lines of a child's pipe, to its end (not valid UTF-8: replaced, not a reason to stop).
fn lines_of(pipe: impl std::io::Read) -> impl Iterator<Item = String> {
    BufReader::new(pipe).split(b'\n').map_while(Result::ok).map(|bytes| String::from_utf8_lossy(&bytes).trim_end_matches('\r').to_string())
}

impl Job {
    /// Stops the child if it still runs, and names what went wrong from its last words.
    fn failure(&mut self) -> EngineError {
        let _ = self.child.kill();
        let status = self.child.wait().map_or_else(|error| error.to_string(), |status| status.to_string());
        let tail = self.stderr.take().and_then(|handle| handle.join().ok()).unwrap_or_default();
        // Its error line, or a panic's message (not the backtrace hint after it), or its last line.
        let said = tail
            .iter()
            .rev()
            .find(|line| line.starts_with("error:") || line.contains("panicked"))
            .or_else(|| tail.iter().rev().find(|line| !line.trim().is_empty()))
            .map_or("it said nothing", String::as_str);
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
/// the run in `root`, its settings checked, ready to read its data, train and evaluate.
pub struct TargetWorker {
    root: PathBuf,
    name: String,
    config: crate::RunConfig,
}

impl TargetWorker {
    /// Checks the run directory's settings and the variant's name (quick; reads no data).
    pub fn open(root: &Path, name: &str) -> Result<TargetWorker, EngineError> {
        let config = saved_config(root)?;
        config.validate()?;
        let dir = RunDir { root: root.to_path_buf() };
        let dataset = dir.dataset();
        let variant = variant(&dir, name, &dataset)
            .ok_or_else(|| EngineError::BadInput(format!("'{name}' is not one of the run's target trainings (seeds-only, curated)")))?;
        Ok(TargetWorker { root: root.to_path_buf(), name: variant.name.to_string(), config })
    }

    /// Reads the variant's data and says `loaded`; trains (unless trained), evaluates on the
    /// grids and the held-out starts (unless done) exactly as the run would, with `threads`
    /// threads, writing into the run directory; says each event on `out` (the module's protocol).
    pub fn serve(self, threads: usize, out: &mut dyn Write) -> Result<(), EngineError> {
        let dir = RunDir { root: self.root.clone() };
        let dataset = dir.dataset();
        let variant = variant(&dir, &self.name, &dataset).expect("checked when opened");
        let text_encoder = text_encoder(&self.config)?;
        let (sims, features) = task_models(&self.config)?;
        let mut cache = EpisodeCache::default();
        if !variant.root.join("checkpoint").join("checkpoint.json").is_file() {
            // Read now, so that `loaded` means it (the training below takes it from the cache).
            TrainingSet::load_cached(&variant.datasets, variant.keep, &mut cache, |_, _| {})?;
        }
        writeln!(out, "loaded").and_then(|()| out.flush()).map_err(|error| EngineError::io(Path::new("stdout"), error))?;
        // A closed stdout means the run is gone; the stdin watch ends this process then.
        let mut events = |event: Event| {
            let _ = writeln!(out, "{}", Said::line(&event)).and_then(|()| out.flush());
        };
        train_and_evaluate_target(&variant, &self.config, &sims, &features, &text_encoder, threads, &mut cache, &mut events)?;
        if self.config.held_out_episodes > 0 {
            let model = format!("target {}", self.name);
            held_out_model(&model, &variant.root.join("checkpoint"), &self.config, &sims, threads, self.config.ensemble(), &mut events)?;
        }
        Ok(())
    }
}
