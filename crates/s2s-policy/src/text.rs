//! The instruction encoder: a frozen T5 encoder (Hugging Face `t5-small` layout, loaded from
//! safetensors) with its Unigram tokenizer, or, without weights, a documented deterministic
//! embedding. It runs once per distinct instruction, so it is plain Rust (no autodiff).

use std::path::Path;

use safetensors::SafeTensors;
use serde::Deserialize;

use crate::PolicyError;

/// How instructions become memory tokens.
#[allow(clippy::large_enum_variant, reason = "one encoder per process; boxing the T5 weights buys nothing")]
pub enum TextEncoder {
    /// A pre-trained T5 encoder and tokenizer.
    T5 { encoder: T5Encoder, tokenizer: UnigramTokenizer },
    /// No weights: each lower-cased word maps to a fixed pseudo-random unit-variance vector of
    /// `dim` values, seeded by the FNV-1a hash of the word, plus a sinusoidal position code; a
    /// trainable projection follows, so the policy can still tell instructions apart.
    Hashed { dim: usize },
}

/// Width of the hashed stand-in where no T5 is given (T5-small's width).
pub const HASHED_DIM: usize = 512;

impl TextEncoder {
    /// A run's encoder: T5 from `dir` when one is given ([`TextEncoder::t5_from_dir`]), the hashed
    /// stand-in of [`HASHED_DIM`] otherwise.
    pub fn t5_or_hashed(dir: Option<&Path>) -> Result<TextEncoder, PolicyError> {
        match dir {
            Some(dir) => TextEncoder::t5_from_dir(dir),
            None => Ok(TextEncoder::Hashed { dim: HASHED_DIM }),
        }
    }

    /// Loads `config.json`, `model.safetensors` and `tokenizer.json` from `dir`.
    pub fn t5_from_dir(dir: &Path) -> Result<TextEncoder, PolicyError> {
        let encoder = T5Encoder::load(dir)?;
        let tokenizer = UnigramTokenizer::load(&dir.join("tokenizer.json"))?;
        Ok(TextEncoder::T5 { encoder, tokenizer })
    }

    pub fn dim(&self) -> usize {
        match self {
            TextEncoder::T5 { encoder, .. } => encoder.config.d_model,
            TextEncoder::Hashed { dim } => *dim,
        }
    }

    pub fn describe(&self) -> String {
        match self {
            TextEncoder::T5 { encoder, .. } => format!("T5 encoder ({} layers, d_model {})", encoder.config.num_layers, encoder.config.d_model),
            TextEncoder::Hashed { dim } => format!("deterministic hashed word embedding (dim {dim}; no T5 weights given)"),
        }
    }

    /// The instruction's token embeddings, `[tokens][dim]`.
    pub fn encode(&self, instruction: &str) -> Vec<Vec<f32>> {
        match self {
            TextEncoder::T5 { encoder, tokenizer } => {
                let mut ids = tokenizer.encode(instruction);
                ids.push(tokenizer.eos_id);
                encoder.forward(&ids)
            }
            TextEncoder::Hashed { dim } => hashed_embedding(instruction, *dim),
        }
    }
}

fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |hash, byte| (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3))
}

/// See [`TextEncoder::Hashed`].
pub fn hashed_embedding(instruction: &str, dim: usize) -> Vec<Vec<f32>> {
    let words: Vec<String> = instruction.split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(|w| w.to_lowercase()).collect();
    let words = if words.is_empty() { vec![String::new()] } else { words };
    words
        .iter()
        .enumerate()
        .map(|(position, word)| {
            let mut state = fnv1a(word);
            (0..dim)
                .map(|i| {
                    // SplitMix64 stream seeded by the word, Box-Muller for a normal value.
                    let mut next = || {
                        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                        let mut z = state;
                        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
                    };
                    let (u1, u2) = (next().max(1e-300), next());
                    let normal = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
                    let frequency = 1.0 / 10000f64.powf((i / 2 * 2) as f64 / dim as f64);
                    let angle = position as f64 * frequency;
                    let position_code = if i % 2 == 0 { angle.sin() } else { angle.cos() };
                    (normal + 0.5 * position_code) as f32
                })
                .collect()
        })
        .collect()
}

/// The fields of a Hugging Face T5 `config.json` the encoder needs.
#[derive(Debug, Clone, Deserialize)]
pub struct T5Config {
    pub d_model: usize,
    pub d_kv: usize,
    pub d_ff: usize,
    pub num_layers: usize,
    pub num_heads: usize,
    pub relative_attention_num_buckets: usize,
    #[serde(default = "default_max_distance")]
    pub relative_attention_max_distance: usize,
    #[serde(default = "default_eps")]
    pub layer_norm_epsilon: f32,
    #[serde(default = "default_projection")]
    pub feed_forward_proj: String,
}

fn default_max_distance() -> usize {
    128
}
fn default_eps() -> f32 {
    1e-6
}
fn default_projection() -> String {
    "relu".into()
}

/// A row-major matrix `[rows][cols]` (PyTorch's `[out, in]` for linear weights).
#[derive(Debug, Clone)]
struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Matrix {
    /// y = W x for a linear layer without bias.
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        (0..self.rows).map(|r| self.data[r * self.cols..(r + 1) * self.cols].iter().zip(x).map(|(w, v)| w * v).sum()).collect()
    }

    fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.cols..(r + 1) * self.cols]
    }
}

struct Block {
    q: Matrix,
    k: Matrix,
    v: Matrix,
    o: Matrix,
    attention_norm: Vec<f32>,
    /// `wi` (relu) or `wi_0`, `wi_1` (gated-gelu, as in flan-t5).
    wi: Vec<Matrix>,
    wo: Matrix,
    ff_norm: Vec<f32>,
}

/// T5's encoder stack: RMS layer norms, relative position biases from the first block,
/// unscaled dot-product attention, ReLU (or gated-GELU) feed-forward.
pub struct T5Encoder {
    pub config: T5Config,
    embeddings: Matrix,
    relative_bias: Matrix,
    blocks: Vec<Block>,
    final_norm: Vec<f32>,
}

impl T5Encoder {
    /// Loads `config.json` and `model.safetensors` from `dir`; every missing tensor is named.
    pub fn load(dir: &Path) -> Result<T5Encoder, PolicyError> {
        let config_path = dir.join("config.json");
        let config: T5Config = serde_json::from_slice(
            &s2s_data::read_regular_file(&config_path, 1 << 20).map_err(|e| PolicyError::Weights(format!("{}: {e}", config_path.display())))?,
        )
        .map_err(|error| PolicyError::Weights(format!("{}: {error}", config_path.display())))?;
        let weights_path = dir.join("model.safetensors");
        let bytes =
            s2s_data::read_regular_file(&weights_path, 8 << 30).map_err(|e| PolicyError::Weights(format!("{}: {e}", weights_path.display())))?;
        let tensors = SafeTensors::deserialize(&bytes).map_err(|error| PolicyError::Weights(format!("{}: {error}", weights_path.display())))?;
        let mut missing = Vec::new();
        let mut matrix = |names: &[&str], rows: usize, cols: usize| -> Matrix {
            for name in names {
                if let Ok(view) = tensors.tensor(name) {
                    let shape_ok = view.shape() == [rows, cols] || (rows == 1 && view.shape() == [cols]);
                    if view.dtype() == safetensors::Dtype::F32 && shape_ok {
                        let data = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
                        return Matrix { rows, cols, data };
                    }
                    missing.push(format!("{name} (is {:?} {:?}, expected F32 [{rows}, {cols}])", view.dtype(), view.shape()));
                    return Matrix { rows, cols, data: vec![0.0; rows * cols] };
                }
            }
            missing.push(names[0].to_string());
            Matrix { rows, cols, data: vec![0.0; rows * cols] }
        };
        let c = &config;
        let inner = c.num_heads * c.d_kv;
        let vocab = tensors.tensor("shared.weight").map(|t| t.shape()[0]).unwrap_or(0);
        let embeddings = matrix(&["shared.weight", "encoder.embed_tokens.weight"], vocab, c.d_model);
        let relative_bias =
            matrix(&["encoder.block.0.layer.0.SelfAttention.relative_attention_bias.weight"], c.relative_attention_num_buckets, c.num_heads);
        let gated = c.feed_forward_proj.starts_with("gated");
        let mut blocks = Vec::new();
        for i in 0..c.num_layers {
            let p = format!("encoder.block.{i}.layer");
            let attention = |name: &str| format!("{p}.0.SelfAttention.{name}.weight");
            let q = matrix(&[&attention("q")], inner, c.d_model);
            let k = matrix(&[&attention("k")], inner, c.d_model);
            let v = matrix(&[&attention("v")], inner, c.d_model);
            let o = matrix(&[&attention("o")], c.d_model, inner);
            let attention_norm = matrix(&[&format!("{p}.0.layer_norm.weight")], 1, c.d_model).data;
            let wi = if gated {
                vec![
                    matrix(&[&format!("{p}.1.DenseReluDense.wi_0.weight")], c.d_ff, c.d_model),
                    matrix(&[&format!("{p}.1.DenseReluDense.wi_1.weight")], c.d_ff, c.d_model),
                ]
            } else {
                vec![matrix(&[&format!("{p}.1.DenseReluDense.wi.weight")], c.d_ff, c.d_model)]
            };
            let wo = matrix(&[&format!("{p}.1.DenseReluDense.wo.weight")], c.d_model, c.d_ff);
            let ff_norm = matrix(&[&format!("{p}.1.layer_norm.weight")], 1, c.d_model).data;
            blocks.push(Block { q, k, v, o, attention_norm, wi, wo, ff_norm });
        }
        let final_norm = matrix(&["encoder.final_layer_norm.weight"], 1, c.d_model).data;
        if !missing.is_empty() {
            return Err(PolicyError::Weights(format!("{} lacks or mis-shapes tensors: {}", weights_path.display(), missing.join(", "))));
        }
        Ok(T5Encoder { config, embeddings, relative_bias, blocks, final_norm })
    }

    fn rms_norm(&self, x: &[f32], weight: &[f32]) -> Vec<f32> {
        let variance = x.iter().map(|v| v * v).sum::<f32>() / x.len() as f32;
        let scale = 1.0 / (variance + self.config.layer_norm_epsilon).sqrt();
        x.iter().zip(weight).map(|(v, w)| v * scale * w).collect()
    }

    /// Hugging Face's bidirectional relative position bucket of `key - query`.
    fn bucket(&self, relative: i64) -> usize {
        let buckets = (self.config.relative_attention_num_buckets / 2) as i64;
        let mut bucket = if relative > 0 { buckets } else { 0 };
        let n = relative.abs();
        let max_exact = buckets / 2;
        if n < max_exact {
            bucket += n;
        } else {
            let max_distance = self.config.relative_attention_max_distance as f64;
            let large =
                max_exact + ((n as f64 / max_exact as f64).ln() / (max_distance / max_exact as f64).ln() * (buckets - max_exact) as f64) as i64;
            bucket += large.min(buckets - 1);
        }
        bucket as usize
    }

    /// The last hidden state for token `ids`: `[tokens][d_model]`. Unknown ids embed as zeros.
    pub fn forward(&self, ids: &[u32]) -> Vec<Vec<f32>> {
        let c = &self.config;
        let n = ids.len();
        let mut hidden: Vec<Vec<f32>> = ids
            .iter()
            .map(|&id| if (id as usize) < self.embeddings.rows { self.embeddings.row(id as usize).to_vec() } else { vec![0.0; c.d_model] })
            .collect();
        // bias[h][i][j], shared by every block.
        let bias: Vec<Vec<Vec<f32>>> = (0..c.num_heads)
            .map(|h| (0..n).map(|i| (0..n).map(|j| self.relative_bias.row(self.bucket(j as i64 - i as i64))[h]).collect()).collect())
            .collect();
        for block in &self.blocks {
            let normed: Vec<Vec<f32>> = hidden.iter().map(|x| self.rms_norm(x, &block.attention_norm)).collect();
            let q: Vec<Vec<f32>> = normed.iter().map(|x| block.q.apply(x)).collect();
            let k: Vec<Vec<f32>> = normed.iter().map(|x| block.k.apply(x)).collect();
            let v: Vec<Vec<f32>> = normed.iter().map(|x| block.v.apply(x)).collect();
            let mut context = vec![vec![0.0f32; c.num_heads * c.d_kv]; n];
            for h in 0..c.num_heads {
                let span = h * c.d_kv..(h + 1) * c.d_kv;
                for i in 0..n {
                    let scores: Vec<f32> =
                        (0..n).map(|j| q[i][span.clone()].iter().zip(&k[j][span.clone()]).map(|(a, b)| a * b).sum::<f32>() + bias[h][i][j]).collect();
                    let max = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let exp: Vec<f32> = scores.iter().map(|s| (s - max).exp()).collect();
                    let total: f32 = exp.iter().sum();
                    for (j, e) in exp.iter().enumerate() {
                        for (d, value) in v[j][span.clone()].iter().enumerate() {
                            context[i][h * c.d_kv + d] += e / total * value;
                        }
                    }
                }
            }
            for (x, ctx) in hidden.iter_mut().zip(&context) {
                for (a, b) in x.iter_mut().zip(block.o.apply(ctx)) {
                    *a += b;
                }
            }
            for x in hidden.iter_mut() {
                let normed = self.rms_norm(x, &block.ff_norm);
                let activated: Vec<f32> = if block.wi.len() == 2 {
                    let gate = block.wi[0].apply(&normed);
                    let linear = block.wi[1].apply(&normed);
                    gate.iter().zip(&linear).map(|(g, l)| gelu_tanh(*g) * l).collect()
                } else {
                    block.wi[0].apply(&normed).into_iter().map(|v| v.max(0.0)).collect()
                };
                for (a, b) in x.iter_mut().zip(block.wo.apply(&activated)) {
                    *a += b;
                }
            }
        }
        hidden.iter().map(|x| self.rms_norm(x, &self.final_norm)).collect()
    }
}

fn gelu_tanh(x: f32) -> f32 {
    0.5 * x * (1.0 + ((2.0 / std::f32::consts::PI).sqrt() * (x + 0.044715 * x * x * x)).tanh())
}

/// The Unigram model of a Hugging Face `tokenizer.json` (as T5's): Metaspace pre-tokenisation
/// (words split on whitespace, each prefixed with "▁"), then the highest-scoring segmentation of
/// each word by Viterbi over the vocabulary. Characters no piece covers become `<unk>`.
/// Only whitespace is normalised (t5-small's NFKC normaliser is not reproduced).
pub struct UnigramTokenizer {
    pieces: std::collections::HashMap<String, (u32, f64)>,
    max_piece_chars: usize,
    unk_id: u32,
    pub eos_id: u32,
}

impl UnigramTokenizer {
    pub fn load(path: &Path) -> Result<UnigramTokenizer, PolicyError> {
        let bad = |message: String| PolicyError::Weights(format!("{}: {message}", path.display()));
        let json: serde_json::Value =
            serde_json::from_slice(&s2s_data::read_regular_file(path, 256 << 20).map_err(|e| bad(e.to_string()))?).map_err(|e| bad(e.to_string()))?;
        let model = &json["model"];
        if model["type"] != "Unigram" {
            return Err(bad(format!("tokenizer model is {}, expected Unigram", model["type"])));
        }
        let vocab = model["vocab"].as_array().ok_or_else(|| bad("model.vocab is missing".into()))?;
        let mut pieces = std::collections::HashMap::new();
        let mut max_piece_chars = 1;
        for (id, entry) in vocab.iter().enumerate() {
            let piece = entry[0].as_str().ok_or_else(|| bad(format!("vocab entry {id} has no piece")))?;
            let score = entry[1].as_f64().unwrap_or(0.0);
            max_piece_chars = max_piece_chars.max(piece.chars().count());
            pieces.insert(piece.to_string(), (id as u32, score));
        }
        let unk_id = model["unk_id"].as_u64().unwrap_or(2) as u32;
        let eos_id = pieces.get("</s>").map_or(1, |(id, _)| *id);
        Ok(UnigramTokenizer { pieces, max_piece_chars, unk_id, eos_id })
    }

    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut ids = Vec::new();
        for word in text.split_whitespace() {
            let chars: Vec<char> = format!("\u{2581}{word}").chars().collect();
            // best[i]: (score, start of last piece, its id) of the best segmentation of chars[..i].
            let mut best: Vec<Option<(f64, usize, u32)>> = vec![None; chars.len() + 1];
            best[0] = Some((0.0, 0, 0));
            for end in 1..=chars.len() {
                for start in end.saturating_sub(self.max_piece_chars)..end {
                    let Some((prefix, _, _)) = best[start] else { continue };
                    let piece: String = chars[start..end].iter().collect();
                    let candidate = match self.pieces.get(&piece) {
                        Some((id, score)) => Some((prefix + score, start, *id)),
                        // A single uncovered character may always become <unk>, heavily penalised.
                        None if end - start == 1 => Some((prefix - 100.0, start, self.unk_id)),
                        None => None,
                    };
                    if let Some(candidate) = candidate
                        && best[end].is_none_or(|(score, _, _)| candidate.0 > score)
                    {
                        best[end] = Some(candidate);
                    }
                }
            }
            let mut word_ids = Vec::new();
            let mut end = chars.len();
            while end > 0 {
                let (_, start, id) = best[end].expect("every prefix is reachable");
                word_ids.push(id);
                end = start;
            }
            word_ids.reverse();
            // Consecutive unknown characters collapse into one <unk>, as in tokenizers.
            word_ids.dedup_by(|a, b| *a == self.unk_id && *b == self.unk_id);
            ids.extend(word_ids);
        }
        ids
    }
}
