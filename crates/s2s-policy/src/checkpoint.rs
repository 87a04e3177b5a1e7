//! A checkpoint directory: `model.bpk` (burn's native weights) and `checkpoint.json` (the model
//! config, normalisation statistics, the instruction embeddings, and how it was trained), so a
//! checkpoint rebuilds its own model and runs without the text encoder's weights.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::model::{SuperTiny, SuperTinyConfig};
use crate::samples::Normalizer;
use crate::text::{TextEncoder, hashed_embedding};
use crate::PolicyError;

const FORMAT: &str = "s2s-supertiny-checkpoint-v1";

/// What `checkpoint.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format: String,
    pub model: SuperTinyConfig,
    pub state_norm: Normalizer,
    pub action_norm: Normalizer,
    /// `hashed` or `t5`.
    pub text_encoder: String,
    /// Token embeddings of every instruction seen in training, `[tokens][text_dim]`.
    pub instructions: BTreeMap<String, Vec<Vec<f32>>>,
    pub camera_names: Vec<String>,
    /// Size of the camera images the collector was trained on (what environments render).
    pub source_image_size: u32,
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
}

/// Weights plus everything needed to use them.
pub struct Checkpoint {
    pub meta: CheckpointMeta,
    pub model: SuperTiny,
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
        if let Some(tokens) = self.meta.instructions.get(instruction) {
            return Ok(tokens.clone());
        }
        if self.meta.text_encoder == "hashed" {
            return Ok(hashed_embedding(instruction, self.meta.model.text_dim));
        }
        Err(PolicyError::Checkpoint {
            path: PathBuf::new(),
            message: format!("instruction '{instruction}' was not seen in training and the T5 encoder is not loaded"),
        })
    }

    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        std::fs::create_dir_all(dir).map_err(|e| PolicyError::io(dir, e))?;
        let weights = dir.join("model.bpk");
        self.model.clone().save_file(&weights).map_err(|error| PolicyError::Checkpoint { path: weights.clone(), message: format!("{error:?}") })?;
        let json = serde_json::to_vec_pretty(&self.meta).expect("checkpoint meta serialises");
        let meta_path = dir.join("checkpoint.json");
        let tmp = dir.join("checkpoint.json.tmp");
        std::fs::write(&tmp, json).map_err(|e| PolicyError::io(&tmp, e))?;
        std::fs::rename(&tmp, &meta_path).map_err(|e| PolicyError::io(&meta_path, e))?;
        Ok(())
    }

    /// Loads a checkpoint onto `device`; with `expected_preset`, refuses one of another preset.
    pub fn load(dir: &Path, device: &Device, expected_preset: Option<&str>) -> Result<Checkpoint, PolicyError> {
        let meta_path = dir.join("checkpoint.json");
        let bad = |message: String| PolicyError::Checkpoint { path: dir.to_path_buf(), message };
        let bytes = std::fs::read(&meta_path).map_err(|_| bad("no checkpoint.json: not a collector checkpoint".into()))?;
        let meta: CheckpointMeta = serde_json::from_slice(&bytes).map_err(|error| bad(format!("checkpoint.json is corrupt: {error}")))?;
        if meta.format != FORMAT {
            return Err(bad(format!("format '{}' is not {FORMAT}", meta.format)));
        }
        if let Some(preset) = expected_preset {
            if meta.model.preset != preset {
                return Err(bad(format!("it is a '{}' checkpoint, expected preset '{preset}'", meta.model.preset)));
            }
        }
        let weights = dir.join("model.bpk");
        let model = meta
            .model
            .init(device)
            .try_load_file(&weights)
            .map_err(|error| bad(format!("model.bpk does not match its config ({error:?})")))?;
        Ok(Checkpoint { meta, model })
    }

    pub fn format() -> &'static str {
        FORMAT
    }
}
