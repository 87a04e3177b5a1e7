//! A checkpoint directory: `model.bpk` (burn's native weights) and `checkpoint.json` (the model
//! config, normalisation statistics, the instruction embeddings, and how it was trained), so a
//! checkpoint rebuilds its own model and runs without the text encoder's weights.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::PolicyError;
use crate::model::{SuperTiny, SuperTinyConfig};
use crate::samples::Normalizer;
use crate::text::{TextEncoder, hashed_embedding};

const FORMAT: &str = "s2s-supertiny-checkpoint-v1";

/// The kinds of policy a checkpoint may hold (`family` in checkpoint.json).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyFamily {
    /// The SuperTiny collector (ResNet-18 features, text and state encoders, a transformer
    /// decoder of action chunks). Checkpoints written before families were named hold one.
    #[default]
    SuperTiny,
    /// The flow-matching target model (SmolVLA-style; `crate::flow`).
    FlowMatching,
}

impl PolicyFamily {
    pub const NAMES: &'static str = "super-tiny, flow-matching";

    pub fn as_str(self) -> &'static str {
        match self {
            PolicyFamily::SuperTiny => "super-tiny",
            PolicyFamily::FlowMatching => "flow-matching",
        }
    }
}

/// Largest checkpoint.json read (the instruction embeddings make it a few MB at most).
const MAX_META_BYTES: u64 = 256 << 20;

/// The family `dir`'s checkpoint.json names, read before anything else is: an unknown family is
/// an error naming the known ones, never a guess.
pub fn read_family(dir: &Path) -> Result<PolicyFamily, PolicyError> {
    family_of(&read_meta_value(dir)?, dir)
}

/// `dir/checkpoint.json` as JSON (size-limited).
fn read_meta_value(dir: &Path) -> Result<serde_json::Value, PolicyError> {
    let bad = |message: String| PolicyError::Checkpoint { path: dir.to_path_buf(), message };
    let meta_path = dir.join("checkpoint.json");
    let meta = std::fs::metadata(&meta_path).map_err(|_| bad("no checkpoint.json: not a policy checkpoint".into()))?;
    if !meta.is_file() {
        return Err(bad("checkpoint.json is not a plain file (a directory, pipe or device)".into()));
    }
    let size = meta.len();
    if size > MAX_META_BYTES {
        return Err(bad(format!("checkpoint.json is {size} bytes, too large to be one")));
    }
    let bytes = std::fs::read(&meta_path).map_err(|e| PolicyError::io(&meta_path, e))?;
    serde_json::from_slice(&bytes).map_err(|error| bad(format!("checkpoint.json is corrupt: {error}")))
}

/// The family a parsed checkpoint.json names (none: super-tiny).
fn family_of(value: &serde_json::Value, dir: &Path) -> Result<PolicyFamily, PolicyError> {
    let bad = |message: String| PolicyError::Checkpoint { path: dir.to_path_buf(), message };
    match value.get("family") {
        None => Ok(PolicyFamily::SuperTiny),
        Some(family) => serde_json::from_value(family.clone()).map_err(|_| {
            bad(format!("checkpoint.json names the policy family {family}, which this build does not know (known: {})", PolicyFamily::NAMES))
        }),
    }
}

/// What `checkpoint.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format: String,
    /// Which kind of policy the weights are (absent in older checkpoints: SuperTiny).
    #[serde(default)]
    pub family: PolicyFamily,
    /// The flow-matching family's own settings (`model` then holds its shared sizes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow: Option<crate::flow::FlowSettings>,
    pub model: SuperTinyConfig,
    pub state_norm: Normalizer,
    pub action_norm: Normalizer,
    /// `hashed` or `t5`.
    pub text_encoder: String,
    /// Token embeddings of every instruction seen in training, `[tokens][text_dim]`.
    pub instructions: BTreeMap<String, Vec<Vec<f32>>>,
    pub camera_names: Vec<String>,
    /// Size of the camera images the collector was trained on (what environments render): the
    /// width, and the height where it differs (absent in square and older checkpoints).
    pub source_image_size: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_image_height: Option<u32>,
    pub training: TrainingSummary,
}

/// How the weights were obtained.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrainingSummary {
    pub steps: u64,
    pub batch_size: usize,
    pub episodes: usize,
    pub frames: usize,
    pub final_loss: f32,
    pub seed: u64,
    pub secs: f64,
    /// Every optimisation setting, as [`crate::TrainConfig`] wrote them (absent in checkpoints
    /// written before they were recorded). Kept as plain JSON: informational, so a later change of
    /// the settings never makes a checkpoint unreadable.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<serde_json::Value>,
}

/// Weights plus everything needed to use them.
pub struct Checkpoint {
    pub meta: CheckpointMeta,
    pub model: SuperTiny,
}

impl CheckpointMeta {
    /// (width, height) of the images the collector was trained on.
    pub fn source_size(&self) -> (u32, u32) {
        (self.source_image_size, self.source_image_height.unwrap_or(self.source_image_size))
    }

    /// The token embeddings of `instruction`: stored ones, or (for the hashed encoder) computed.
    pub fn instruction_tokens(&self, instruction: &str) -> Result<Vec<Vec<f32>>, PolicyError> {
        if let Some(tokens) = self.instructions.get(instruction) {
            return Ok(tokens.clone());
        }
        if self.text_encoder == "hashed" {
            return Ok(hashed_embedding(instruction, self.model.text_dim));
        }
        Err(PolicyError::Checkpoint {
            path: PathBuf::new(),
            message: format!("instruction '{instruction}' was not seen in training and the T5 encoder is not loaded"),
        })
    }

    /// Checks what checkpoint.json says before anything is built from it (it may come from
    /// anyone): the model's sizes, and that the normalisers and embeddings fit them.
    pub fn validate(&self) -> Result<(), String> {
        match (self.family, &self.flow) {
            (PolicyFamily::SuperTiny, None) => self.model.validate()?,
            (PolicyFamily::FlowMatching, Some(flow)) => crate::flow::FlowConfig { base: self.model.clone(), flow: flow.clone() }.validate()?,
            (family, _) => {
                return Err(format!("a {} checkpoint with flow settings {}", family.as_str(), if self.flow.is_some() { "given" } else { "missing" }));
            }
        }
        let model = &self.model;
        for (name, norm, dims) in [("state-norm", &self.state_norm, model.state_dim), ("action-norm", &self.action_norm, model.action_dim)] {
            if norm.mean.len() != dims || norm.std.len() != dims {
                return Err(format!("{name} has {}/{} values, the model {dims}", norm.mean.len(), norm.std.len()));
            }
            if norm.mean.iter().any(|v| !v.is_finite()) || norm.std.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(format!("{name} holds a non-finite mean or a std that is not positive"));
            }
        }
        if !["hashed", "t5"].contains(&self.text_encoder.as_str()) {
            return Err(format!("text-encoder '{}' is not hashed or t5", self.text_encoder.chars().take(40).collect::<String>()));
        }
        for (instruction, tokens) in &self.instructions {
            if tokens.is_empty() || tokens.iter().any(|t| t.len() != model.text_dim || t.iter().any(|v| !v.is_finite())) {
                return Err(format!(
                    "the embedding of '{}' is not tokens of {} finite values",
                    instruction.chars().take(60).collect::<String>(),
                    model.text_dim
                ));
            }
        }
        if self.camera_names.len() != model.cameras {
            return Err(format!("{} camera names for a model of {} cameras", self.camera_names.len(), model.cameras));
        }
        let (width, height) = self.source_size();
        if !(1..=4096).contains(&width) || !(1..=4096).contains(&height) {
            return Err(format!("source image size {width}x{height} is not within 1-4096"));
        }
        Ok(())
    }
}

impl Checkpoint {
    pub fn new(meta: CheckpointMeta, model: SuperTiny) -> Self {
        Checkpoint { meta, model }
    }

    /// Embeds `instructions` with `encoder` (padded later, at batch time).
    pub fn embed_instructions(encoder: &TextEncoder, instructions: &[String]) -> BTreeMap<String, Vec<Vec<f32>>> {
        instructions.iter().map(|text| (text.clone(), encoder.encode(text))).collect()
    }

    /// The token embeddings of `instruction`: stored ones, or (for the hashed encoder) computed.
    pub fn instruction_tokens(&self, instruction: &str) -> Result<Vec<Vec<f32>>, PolicyError> {
        self.meta.instruction_tokens(instruction)
    }

    /// Writes the weights, then `checkpoint.json` (the completion marker). burn writes
    /// `model.bpk` to a scratch file, fsyncs it and renames it into place; `checkpoint.json`
    /// goes the same way here, and the directory is fsynced last, so a crash leaves the old
    /// checkpoint or the new one, never a torn file.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        save_parts(dir, self.model.clone(), &self.meta)
    }

    /// Loads a SuperTiny checkpoint onto `device`; refuses one of another family, and with
    /// `expected_preset`, one of another preset.
    pub fn load(dir: &Path, device: &Device, expected_preset: Option<&str>) -> Result<Checkpoint, PolicyError> {
        let meta = load_meta(dir, PolicyFamily::SuperTiny, expected_preset)?;
        let model = load_weights(dir, meta.model.init(device))?;
        Ok(Checkpoint { meta, model })
    }

    /// The checked checkpoint.json of a SuperTiny checkpoint, without its weights.
    pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, PolicyError> {
        load_meta(dir, PolicyFamily::SuperTiny, None)
    }

    pub fn format() -> &'static str {
        FORMAT
    }
}

/// Reads and checks `dir`'s checkpoint.json for a checkpoint of `family` (and, when given, of
/// `expected_preset`): the family first, so a checkpoint of another family is named as such.
pub(crate) fn load_meta(dir: &Path, family: PolicyFamily, expected_preset: Option<&str>) -> Result<CheckpointMeta, PolicyError> {
    let bad = |message: String| PolicyError::Checkpoint { path: dir.to_path_buf(), message };
    let value = read_meta_value(dir)?;
    let found = family_of(&value, dir)?;
    if found != family {
        return Err(bad(format!("it holds a {} policy; a {} checkpoint is needed here", found.as_str(), family.as_str())));
    }
    let meta: CheckpointMeta = serde_json::from_value(value).map_err(|error| bad(format!("checkpoint.json is corrupt: {error}")))?;
    if meta.format != FORMAT {
        return Err(bad(format!("format '{}' is not {FORMAT}", meta.format.chars().take(60).collect::<String>())));
    }
    meta.validate().map_err(|message| bad(format!("checkpoint.json: {message}")))?;
    if let Some(preset) = expected_preset
        && meta.model.preset != preset
    {
        return Err(bad(format!("it is a '{}' checkpoint, expected preset '{preset}'", meta.model.preset)));
    }
    Ok(meta)
}

/// Largest weights file read (the paper preset's weights are a few hundred MB).
const MAX_WEIGHTS_BYTES: u64 = 8 << 30;

/// The key of checkpoint.json that holds model.bpk's SHA-256 (hex). Checkpoints written before it
/// was recorded have none and load unchecked.
const WEIGHTS_SHA256: &str = "weights-sha256";

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Loads `dir/model.bpk` into `model` (built from the checkpoint's own config), after checking
/// that it is a plain file of bounded size whose SHA-256 is the one checkpoint.json recorded.
pub(crate) fn load_weights<M: burn::module::Module>(dir: &Path, model: M) -> Result<M, PolicyError> {
    let bad = |message: String| PolicyError::Checkpoint { path: dir.to_path_buf(), message };
    let weights = dir.join("model.bpk");
    let bytes = s2s_data::read_regular_file(&weights, MAX_WEIGHTS_BYTES).map_err(|error| bad(format!("model.bpk: {error}")))?;
    if let Some(expected) = read_meta_value(dir)?.get(WEIGHTS_SHA256) {
        let expected = expected.as_str().ok_or_else(|| bad(format!("checkpoint.json's {WEIGHTS_SHA256} is not a string")))?;
        if sha256_hex(&bytes) != expected {
            return Err(bad(format!("model.bpk does not match the checksum checkpoint.json recorded ({WEIGHTS_SHA256}): the weights are damaged")));
        }
    }
    drop(bytes);
    model.try_load_file(&weights).map_err(|error| PolicyError::Checkpoint {
        path: dir.to_path_buf(),
        message: format!("model.bpk does not match its config ({})", first_line(&error.to_string())),
    })
}

/// Writes the weights, then `checkpoint.json` (the completion marker). burn writes `model.bpk`
/// to a scratch file, fsyncs it and renames it into place; `checkpoint.json` goes the same way
/// here, and the directory is fsynced last, so a crash leaves the old checkpoint or the new one.
pub(crate) fn save_parts<M: burn::module::Module>(dir: &Path, model: M, meta: &CheckpointMeta) -> Result<(), PolicyError> {
    std::fs::create_dir_all(dir).map_err(|e| PolicyError::io(dir, e))?;
    let weights = dir.join("model.bpk");
    model
        .save_file(&weights)
        .map_err(|error| PolicyError::Checkpoint { path: weights.clone(), message: format!("cannot write the weights: {error}") })?;
    let synced = |path: &Path| std::fs::File::open(path).and_then(|f| f.sync_all()).map_err(|e| PolicyError::io(path, e));
    let written = s2s_data::read_regular_file(&weights, MAX_WEIGHTS_BYTES).map_err(|e| PolicyError::io(&weights, e))?;
    let mut value = serde_json::to_value(meta).expect("checkpoint meta serialises");
    value.as_object_mut().expect("checkpoint meta is an object").insert(WEIGHTS_SHA256.into(), sha256_hex(&written).into());
    let json = serde_json::to_vec_pretty(&value).expect("checkpoint meta serialises");
    let meta_path = dir.join("checkpoint.json");
    let tmp = dir.join("checkpoint.json.tmp");
    std::fs::write(&tmp, json).map_err(|e| PolicyError::io(&tmp, e))?;
    synced(&tmp)?;
    std::fs::rename(&tmp, &meta_path).map_err(|e| PolicyError::io(&meta_path, e))?;
    synced(dir)?;
    Ok(())
}

/// The first line of a (possibly very long) backend message, cut to a readable length.
fn first_line(text: &str) -> String {
    let line = text.lines().next().unwrap_or("");
    if line.chars().count() > 200 { format!("{}...", line.chars().take(200).collect::<String>()) } else { line.to_string() }
}
