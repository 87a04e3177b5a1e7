use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use s2s_policy::flow::FlowConfig;
use s2s_policy::{Checkpoint, SuperTinyConfig, TextEncoder, TrainConfig, TrainingSet, train, train_target_keeping_last};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Train the SuperTiny collector on one or more datasets.
    Collector(CollectorArgs),
    /// Train the flow-matching target model (SmolVLA-style) on one or more datasets.
    Target(TargetArgs),
}

#[derive(clap::Args)]
pub struct TargetArgs {
    /// Training datasets (LeRobot v3.0, same cameras and dimensions).
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Output checkpoint directory (must not exist, or be empty; see --force).
    #[arg(long)]
    out: PathBuf,
    /// Replace a checkpoint already at --out (never anything that is not a checkpoint).
    #[arg(long)]
    force: bool,
    /// With a weight average (`--set train.ema-decay=D`, D > 0; --out then holds the average),
    /// also write the last step's weights as a checkpoint here: two readouts of one training.
    #[arg(long, value_name = "DIR")]
    last_out: Option<PathBuf>,
    /// Model preset: `cpu` (default) or `gpu`.
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Optimiser steps (the loop's `[target] steps` default).
    #[arg(long, default_value_t = s2s_engine::config::TargetSettings::default().steps)]
    steps: u64,
    /// Passes over the data to make at least: train ceil(epochs x frames / batch-size) steps
    /// where that is more than --steps. 0 (default): exactly --steps. The loop's `[target]
    /// epochs` is 10 and its `ema-decay` 0.999 (`--epochs 10 --set train.ema-decay=0.999` trains
    /// as `s2s run` does; without the average the checkpoint holds the last step's weights).
    #[arg(long, default_value_t = 0.0)]
    epochs: f64,
    #[arg(long, default_value_t = 16)]
    batch_size: usize,
    #[arg(long, default_value_t = TrainConfig::default().learning_rate)]
    lr: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A Hugging Face T5 directory; without it a deterministic hashed word embedding stands in.
    #[arg(long)]
    t5: Option<PathBuf>,
    /// The inference noise scale stored in the checkpoint, 0-10 (1 samples as SmolVLA does; the
    /// default, 0, is deterministic; `s2s eval --noise-scale` overrides it).
    #[arg(long, default_value_t = s2s_policy::flow::DEFAULT_NOISE_SCALE)]
    noise_scale: f32,
    /// Change one setting of the preset, as TOML: `model.KEY=VALUE` for the trunk, text, state
    /// and expert sizes (the collector's keys, `model.norm=group`, `model.coord-channels=true`;
    /// `model.chunk-len` is the horizon H), `flow.KEY=VALUE` for the flow-matching settings
    /// (`flow.n-action-steps`, `flow.euler-steps`, `flow.context-layers`, `flow.noise-draws`) or
    /// `train.KEY=VALUE`.
    /// Repeatable; checkpoint.json records the resulting model and settings.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    sets: Vec<String>,
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
pub struct CollectorArgs {
    /// Training datasets (LeRobot v3.0, same cameras and dimensions).
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Output checkpoint directory (must not exist, or be empty; see --force).
    #[arg(long)]
    out: PathBuf,
    /// Replace a checkpoint already at --out (never anything that is not a checkpoint).
    #[arg(long)]
    force: bool,
    /// Model preset: `cpu` (default, minutes on 2 cores) or `paper` (the paper's 48M SuperTiny).
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Optimiser steps.
    #[arg(long, default_value_t = TrainConfig::default().steps)]
    steps: u64,
    #[arg(long, default_value_t = TrainConfig::default().batch_size)]
    batch_size: usize,
    #[arg(long, default_value_t = TrainConfig::default().learning_rate)]
    lr: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A Hugging Face T5 directory (config.json, model.safetensors, tokenizer.json); without
    /// it a deterministic hashed word embedding stands in.
    #[arg(long)]
    t5: Option<PathBuf>,
    /// Continue from this checkpoint (same preset) instead of from scratch.
    #[arg(long)]
    warm_start: Option<PathBuf>,
    /// Change one size of the preset's model or one optimisation setting, as TOML:
    /// `model.KEY=VALUE` (`model.blocks=[2,2,2,2]`, `model.dropout=0.0`; keys as in
    /// `s2s model info --json`) or `train.KEY=VALUE` (`train.shift-pixels=8`,
    /// `train.weight-decay`, `train.warmup-steps`, `train.grad-clip-norm`). Repeatable;
    /// checkpoint.json records the resulting model and settings.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    sets: Vec<String>,
    #[arg(long)]
    quiet: bool,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Collector(args) => collector(args),
        Command::Target(args) => target(args),
    }
}

pub fn text_encoder(t5: Option<&std::path::Path>, quiet: bool) -> anyhow::Result<TextEncoder> {
    let encoder = TextEncoder::t5_or_hashed(t5).with_context(|| format!("loading T5 from {}", t5.map_or("-".into(), |d| d.display().to_string())))?;
    if !quiet {
        eprintln!("text encoder: {}", encoder.describe());
    }
    Ok(encoder)
}

fn collector(args: CollectorArgs) -> anyhow::Result<()> {
    let paths: Vec<&std::path::Path> = args.data.iter().map(PathBuf::as_path).collect();
    // Everything the flags say is checked before the data is loaded and the training starts.
    let mut config =
        TrainConfig { steps: args.steps, batch_size: args.batch_size, learning_rate: args.lr, seed: args.seed, ..TrainConfig::default() };
    let Some(mut model) = SuperTinyConfig::preset(&args.preset, 1, 1, 1) else {
        return Err(s2s_policy::PolicyError::UnknownPreset(args.preset.clone()).into());
    };
    let sets = Sets::parse(&args.sets, false)?;
    sets.apply(&mut model, &mut config)?;
    config.validate()?;
    let invalid_model = invalid_model("the model", &args.sets);
    model.validate().map_err(&invalid_model)?;
    // A warm start must be of the same model (but for what the data decides): checked before
    // anything is loaded or created.
    let warm_start = match &args.warm_start {
        Some(dir) => {
            let checkpoint = Checkpoint::load(dir, &s2s_policy::train::device(), Some(&args.preset))?;
            let old = &checkpoint.meta.model;
            let expected = SuperTinyConfig {
                cameras: old.cameras,
                state_dim: old.state_dim,
                action_dim: old.action_dim,
                text_dim: old.text_dim,
                ..model.clone()
            };
            if *old != expected {
                return Err(super::bad_input(format!("--warm-start {}: {}", dir.display(), s2s_policy::train::warm_start_mismatch(old, &expected))));
            }
            Some(checkpoint)
        }
        None => None,
    };
    let mut inputs = paths.clone();
    if let Some(warm) = &args.warm_start {
        inputs.push(warm);
    }
    let set = guard_and_load(&args.out, &paths, &inputs, args.force, args.quiet)?;
    let features = &set.features;
    let encoder = text_encoder(args.t5.as_deref(), args.quiet)?;
    (model.cameras, model.state_dim, model.action_dim) = (features.cameras.len(), features.state_names.len(), features.action_names.len());
    model.text_dim = encoder.dim();
    model.validate().map_err(&invalid_model)?;
    if !args.quiet {
        eprintln!(
            "training {} collector on {} episodes ({} frames) for {} steps of batch {}",
            args.preset,
            set.episodes.len(),
            set.frames(),
            config.steps,
            config.batch_size
        );
    }
    let mut watch = Watch::new(config.steps, args.quiet);
    let checkpoint = train(&set, &model, &encoder, &config, warm_start, |progress| watch.step(progress))?;
    checkpoint.save(&args.out)?;
    watch.finish(&args.out, &checkpoint.meta.training, &format!("{} preset", args.preset))
}

/// The bad-input error for a model that does not validate, saying whether `--set` made it.
fn invalid_model<'a>(what: &'a str, sets: &[String]) -> impl Fn(String) -> anyhow::Error + 'a {
    let with = if sets.is_empty() { "" } else { " with --set" };
    move |error| super::bad_input(format!("{what}{with}: {error}"))
}

/// `--set SECTION.KEY=VALUE` settings, parsed (each value as TOML) and checked by name.
struct Sets {
    model: toml::Table,
    flow: toml::Table,
    train: toml::Table,
}

impl Sets {
    /// Keys a `--set` may not change: what the data and the text encoder decide, and what has
    /// a flag of its own.
    const FIXED: [(&'static str, &'static str); 10] = [
        ("model.preset", "--preset"),
        ("model.cameras", "the data"),
        ("model.state-dim", "the data"),
        ("model.action-dim", "the data"),
        ("model.text-dim", "the text encoder"),
        ("train.steps", "--steps"),
        ("train.batch-size", "--batch-size"),
        ("train.learning-rate", "--lr"),
        ("train.seed", "--seed"),
        ("flow.noise-scale", "--noise-scale"),
    ];

    /// `flow` says whether `flow.` settings (the target model's) are allowed.
    fn parse(sets: &[String], flow: bool) -> anyhow::Result<Sets> {
        let mut parsed = Sets { model: toml::Table::new(), flow: toml::Table::new(), train: toml::Table::new() };
        for set in sets {
            let Some((name, value)) = set.split_once('=') else {
                return Err(super::bad_input(format!("--set '{set}' is not SECTION.KEY=VALUE")));
            };
            let (name, value) = (name.trim(), value.trim());
            let table = match name.split_once('.') {
                Some(("model", _)) => &mut parsed.model,
                Some(("train", _)) => &mut parsed.train,
                Some(("flow", _)) if flow => &mut parsed.flow,
                _ if flow => return Err(super::bad_input(format!("--set '{name}': the name must start with `model.`, `flow.` or `train.`"))),
                _ => return Err(super::bad_input(format!("--set '{name}': the name must start with `model.` or `train.`"))),
            };
            if let Some((_, decided_by)) = Self::FIXED.iter().find(|(fixed, _)| *fixed == name) {
                return Err(super::bad_input(format!("--set {name}: {decided_by} decides it")));
            }
            let key = &name[name.find('.').expect("checked above") + 1..];
            // A TOML value, or else a bare word as text (`model.norm=group`).
            let bare_word = !value.is_empty() && value.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
            let value = match toml::from_str::<toml::Table>(&format!("v = {value}")) {
                Ok(parsed) => parsed["v"].clone(),
                Err(_) if bare_word => toml::Value::String(value.to_string()),
                Err(error) => return Err(super::bad_input(format!("--set {name}: '{value}' is not a TOML value ({})", error.message().trim()))),
            };
            if table.insert(key.to_string(), value).is_some() {
                return Err(super::bad_input(format!("--set {name} is given twice")));
            }
        }
        Ok(parsed)
    }

    /// Writes the settings into `model` and `train`; an unknown key or a value of the wrong
    /// type names the setting.
    fn apply(&self, model: &mut SuperTinyConfig, train: &mut TrainConfig) -> anyhow::Result<()> {
        fn merge<T: serde::Serialize + serde::de::DeserializeOwned + Clone>(base: &T, sets: &toml::Table, section: &str) -> anyhow::Result<T> {
            s2s_policy::settings::with_settings(base, sets, section).map_err(|error| super::bad_input(format!("--set {error}")))
        }
        // Untouched sections are not round-tripped (TOML has no integers above i64::MAX, and
        // --seed may be one).
        if !self.model.is_empty() {
            *model = merge(model, &self.model, "model")?;
        }
        if !self.train.is_empty() {
            *train = merge(train, &self.train, "train")?;
        }
        Ok(())
    }

    /// [`Sets::apply`] for the target model: `model.` keys change its SuperTiny sizes,
    /// `flow.` keys its flow-matching settings.
    fn apply_target(&self, model: &mut FlowConfig, train: &mut TrainConfig) -> anyhow::Result<()> {
        self.apply(&mut model.base, train)?;
        if !self.flow.is_empty() {
            model.flow =
                s2s_policy::settings::with_settings(&model.flow, &self.flow, "flow").map_err(|error| super::bad_input(format!("--set {error}")))?;
        }
        Ok(())
    }
}

/// What `--force` may replace at a training's output: a checkpoint, never a dataset.
fn is_checkpoint_dir(dir: &std::path::Path) -> bool {
    dir.join("checkpoint.json").is_file() && !dir.join("meta/info.json").exists()
}

/// Refuses an --out that is an input or holds something other than a checkpoint, then loads the
/// training data behind a progress bar.
fn guard_and_load(
    out: &std::path::Path,
    paths: &[&std::path::Path],
    inputs: &[&std::path::Path],
    force: bool,
    quiet: bool,
) -> anyhow::Result<TrainingSet> {
    super::guard_output(out, inputs, force, is_checkpoint_dir)?;
    // Every dataset opens (metadata only) before the output directory is created, so a wrong
    // --data leaves nothing behind.
    for path in paths {
        s2s_data::LeRobotDataset::open(path)?;
    }
    let created = !out.exists();
    super::ensure_writable_dir(out)?;
    let loading = super::progress_bar(0, "loading", quiet);
    let set = TrainingSet::load(paths, |done, total| {
        loading.set_length(total as u64);
        loading.set_position(done as u64);
    });
    loading.finish_and_clear();
    if set.is_err() && created {
        // A dataset that fails while its episodes are read leaves no empty output behind.
        let _ = std::fs::remove_dir(out);
    }
    Ok(set?)
}

/// A training's progress bar and its log (every 25 steps), written as `train_log.csv`.
struct Watch {
    bar: indicatif::ProgressBar,
    log: Vec<(u64, f32, f64)>,
}

impl Watch {
    fn new(steps: u64, quiet: bool) -> Watch {
        Watch { bar: super::progress_bar(steps, "train", quiet), log: Vec::new() }
    }

    fn step(&mut self, progress: s2s_policy::TrainProgress) {
        self.bar.set_position(progress.step + 1);
        if progress.step.is_multiple_of(25) {
            self.bar.set_message(format!("loss {:.4}", progress.loss));
            self.log.push((progress.step, progress.loss, progress.learning_rate));
        }
    }

    /// Writes `dir/train_log.csv` and prints what was written.
    fn finish(self, dir: &std::path::Path, summary: &s2s_policy::checkpoint::TrainingSummary, what: &str) -> anyhow::Result<()> {
        self.bar.finish_and_clear();
        let log_path = dir.join("train_log.csv");
        let mut file = std::fs::File::create(&log_path).with_context(|| format!("cannot write {}", log_path.display()))?;
        writeln!(file, "step,loss,learning_rate")?;
        for (step, loss, lr) in &self.log {
            writeln!(file, "{step},{loss},{lr}")?;
        }
        println!(
            "wrote {} ({what}, final loss {:.4}, {:.0} s, {:.1} samples/s)",
            dir.display(),
            summary.final_loss,
            summary.secs,
            (summary.steps as f64 * summary.batch_size as f64) / summary.secs
        );
        Ok(())
    }
}

fn target(args: TargetArgs) -> anyhow::Result<()> {
    let paths: Vec<&std::path::Path> = args.data.iter().map(PathBuf::as_path).collect();
    let mut config =
        TrainConfig { steps: args.steps, batch_size: args.batch_size, learning_rate: args.lr, seed: args.seed, ..TrainConfig::default() };
    let Some(mut model) = FlowConfig::preset(&args.preset, 1, 1, 1) else {
        return Err(super::bad_input(format!("--preset '{}' is not a target-model preset ({})", args.preset, FlowConfig::PRESETS)));
    };
    s2s_policy::flow::check_noise_scale(args.noise_scale).map_err(|error| super::bad_input(format!("--{error}")))?;
    s2s_engine::config::check_epochs("--epochs", args.epochs).map_err(super::bad_input)?;
    model.flow.noise_scale = args.noise_scale;
    let sets = Sets::parse(&args.sets, true)?;
    sets.apply_target(&mut model, &mut config)?;
    config.validate()?;
    let invalid_model = invalid_model("the target model", &args.sets);
    model.validate().map_err(&invalid_model)?;
    if let Some(last_out) = &args.last_out {
        if config.ema_decay == 0.0 {
            return Err(super::bad_input("--last-out needs a weight average (--set train.ema-decay=D with D in (0, 1))"));
        }
        // Neither checkpoint inside the other, nor inside a dataset.
        let mut inputs = paths.clone();
        inputs.push(&args.out);
        super::guard_output(last_out, &inputs, args.force, is_checkpoint_dir)?;
    }
    let set = guard_and_load(&args.out, &paths, &paths, args.force, args.quiet)?;
    let features = &set.features;
    config.steps = s2s_engine::config::steps_with_epochs(config.steps, args.epochs, set.frames(), config.batch_size);
    let encoder = text_encoder(args.t5.as_deref(), args.quiet)?;
    (model.base.cameras, model.base.state_dim, model.base.action_dim) =
        (features.cameras.len(), features.state_names.len(), features.action_names.len());
    model.base.text_dim = encoder.dim();
    model.validate().map_err(&invalid_model)?;
    if !args.quiet {
        eprintln!(
            "training {} target model (flow matching, horizon {}) on {} episodes ({} frames) for {} steps of batch {}",
            args.preset,
            model.base.chunk_len,
            set.episodes.len(),
            set.frames(),
            config.steps,
            config.batch_size
        );
    }
    let mut watch = Watch::new(config.steps, args.quiet);
    let (checkpoint, last) = train_target_keeping_last(&set, &model, &encoder, &config, |progress| watch.step(progress))?;
    if let (Some(last_out), Some(last)) = (&args.last_out, last) {
        super::ensure_writable_dir(last_out)?;
        last.save(last_out)?;
        println!("wrote {} (the last step's weights)", last_out.display());
    }
    checkpoint.save(&args.out)?;
    watch.finish(&args.out, &checkpoint.meta.training, &format!("{} target preset", args.preset))
}
