//! The paper's VLM-as-a-verifier (its equation 5) over OpenAI-compatible chat completions, as
//! vLLM, SGLang, Ollama and llama.cpp's server speak them.
//!
//! One request per rollout: a few frames of the reference seed and of the rollout (base64 JPEG
//! `image_url` parts, each labelled, in time order; or one `video_url` MP4 part each), then the
//! prompt with the instruction. The answer is parsed by [`crate::parse::parse_answer`]; nothing
//! usable, or no answer after the retries, gives an unscored judgement, which is never admitted.
//!
//! The API key is read from the environment variable the config names and only ever put in the
//! `Authorization` header: never logged, never in an error, never in the cache. The cache keys
//! each answer by the SHA-256 of the request body, so a resumed run, which renders the same
//! rollouts again bit for bit, does not pay twice.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use base64::Engine as _;
use s2s_data::Episode;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use crate::frames::{self, Sampled};
use crate::parse::parse_answer;
use crate::{Judgement, Verdict, Verifier, same_task};

/// The prompt shipped with seed2scale; `prompt = "FILE"` replaces it. `{instruction}` and
/// `{frames}` are substituted.
pub const DEFAULT_PROMPT: &str = include_str!("../prompt.txt");

/// Settings of the `vlm` verifier (`[vlm]` in a run config; flags of `s2s verify`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct VlmConfig {
    /// Base URL of the OpenAI-compatible API (requests go to `{endpoint}/chat/completions`).
    /// Default `http://127.0.0.1:8000/v1` (vLLM's default port).
    #[serde(default = "default_endpoint")]
    pub endpoint: String,
    /// The served model's name. Default `Qwen/Qwen3-VL-8B-Instruct`.
    #[serde(default = "default_model")]
    pub model: String,
    /// The environment variable holding the API key, sent as a bearer token when set. Default
    /// `S2S_VLM_API_KEY`.
    #[serde(default = "default_api_key_env")]
    pub api_key_env: String,
    /// Frames sampled from each of the reference and the rollout, evenly from first to last.
    /// Default 8.
    #[serde(default = "default_frames")]
    pub frames: u32,
    /// Frames are resized to this many pixels square. Default 224.
    #[serde(default = "default_image_size")]
    pub image_size: u32,
    /// The camera shown. Default `front`.
    #[serde(default = "default_camera")]
    pub camera: String,
    /// Send one `video_url` part (an H.264 MP4 of the sampled frames) per episode instead of
    /// images, for servers that take video (vLLM, SGLang). Default false.
    #[serde(default)]
    pub video: bool,
    /// JPEG quality 1-100. Default 85.
    #[serde(default = "default_jpeg_quality")]
    pub jpeg_quality: u8,
    /// Seconds one request may take, end to end. Default 120.
    #[serde(default = "default_timeout_secs")]
    pub timeout_secs: f64,
    /// Retries after a timeout, a connection failure, a 429 or a 5xx. Default 3.
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// First retry delay; doubles each retry (a 429's Retry-After wins). Default 1 s.
    #[serde(default = "default_backoff_secs")]
    pub backoff_secs: f64,
    /// Requests in flight at once. Default 8.
    #[serde(default = "default_concurrency")]
    pub concurrency: usize,
    /// A prompt file replacing the built-in prompt.
    #[serde(default)]
    pub prompt: Option<PathBuf>,
    /// Default 512 (room for a reasoning model's deliberation).
    #[serde(default = "default_max_tokens")]
    pub max_tokens: u32,
    /// Default 0 (deterministic answers, which is what makes the cache sound).
    #[serde(default)]
    pub temperature: f32,
    /// Keep answers in the cache directory (a run's `verifier-cache/`). Default true.
    #[serde(default = "default_true")]
    pub cache: bool,
}

fn default_endpoint() -> String {
    "http://127.0.0.1:8000/v1".into()
}
fn default_model() -> String {
    "Qwen/Qwen3-VL-8B-Instruct".into()
}
fn default_api_key_env() -> String {
    "S2S_VLM_API_KEY".into()
}
fn default_frames() -> u32 {
    8
}
fn default_image_size() -> u32 {
    224
}
fn default_camera() -> String {
    "front".into()
}
fn default_jpeg_quality() -> u8 {
    85
}
fn default_timeout_secs() -> f64 {
    120.0
}
fn default_retries() -> u32 {
    3
}
fn default_backoff_secs() -> f64 {
    1.0
}
fn default_concurrency() -> usize {
    8
}
fn default_max_tokens() -> u32 {
    512
}
fn default_true() -> bool {
    true
}

impl Default for VlmConfig {
    fn default() -> Self {
        toml::from_str("").expect("every key has a default")
    }
}

impl VlmConfig {
    /// Rejects impossible values, naming the key.
    #[allow(clippy::nonminimal_bool, reason = "NaN-safe checks: !(x > 0.0) holds for NaN, x <= 0.0 does not")]
    pub fn validate(&self) -> Result<(), String> {
        let shown = redact_url(&self.endpoint);
        if !(self.endpoint.starts_with("http://") || self.endpoint.starts_with("https://")) {
            return Err(format!("vlm endpoint '{shown}' must start with http:// or https://"));
        }
        if shown != self.endpoint {
            return Err(format!(
                "vlm endpoint '{shown}' holds a user name or password; give the key in the environment variable api-key-env names instead (it is never written to disk)"
            ));
        }
        let uri: ureq::http::Uri = self.url().parse().map_err(|error| format!("vlm endpoint '{shown}' is not a valid URL ({error})"))?;
        if uri.host().is_none_or(str::is_empty) {
            return Err(format!("vlm endpoint '{shown}' has no host"));
        }
        if self.model.trim().is_empty() {
            return Err("vlm model must name the served model".into());
        }
        if self.frames == 0 || self.frames > 64 {
            return Err(format!("vlm frames must be 1-64, got {}", self.frames));
        }
        if !(16..=1024).contains(&self.image_size) || !self.image_size.is_multiple_of(2) {
            return Err(format!("vlm image-size must be even and 16-1024, got {}", self.image_size));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(format!("vlm jpeg-quality must be 1-100, got {}", self.jpeg_quality));
        }
        if !(self.timeout_secs > 0.0 && self.timeout_secs.is_finite()) || !(self.backoff_secs >= 0.0 && self.backoff_secs.is_finite()) {
            return Err("vlm timeout-secs must be positive and backoff-secs non-negative".into());
        }
        if self.timeout_secs > 3600.0 || self.backoff_secs > 60.0 || self.retries > 20 {
            return Err(format!(
                "vlm timeout-secs (at most 3600), backoff-secs (60) or retries (20) is too large: {}, {}, {}",
                self.timeout_secs, self.backoff_secs, self.retries
            ));
        }
        if !(1..=256).contains(&self.concurrency) {
            return Err(format!("vlm concurrency must be 1-256, got {}", self.concurrency));
        }
        if !(1..=32768).contains(&self.max_tokens) || !(self.temperature.is_finite() && (0.0..=2.0).contains(&self.temperature)) {
            return Err(format!("vlm max-tokens must be 1-32768 and temperature 0-2, got {} and {}", self.max_tokens, self.temperature));
        }
        if self.camera.is_empty() || self.api_key_env.is_empty() {
            return Err("vlm camera and api-key-env must not be empty".into());
        }
        if self.camera.len() > 64
            || !self.camera.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
            || self.camera.starts_with('.')
        {
            return Err(format!(
                "vlm camera '{}' must be a camera's name (letters, digits, '-', '_', '.'), such as front or wrist",
                self.camera.chars().take(64).collect::<String>()
            ));
        }
        Ok(())
    }

    /// These settings with `other`'s way of reaching the server (endpoint, key variable,
    /// timeout, retries, backoff, concurrency): what may change when a run resumes, since it
    /// changes no answer.
    pub fn with_transport_of(&self, other: &VlmConfig) -> VlmConfig {
        VlmConfig {
            endpoint: other.endpoint.clone(),
            api_key_env: other.api_key_env.clone(),
            timeout_secs: other.timeout_secs,
            retries: other.retries,
            backoff_secs: other.backoff_secs,
            concurrency: other.concurrency,
            ..self.clone()
        }
    }

    fn url(&self) -> String {
        let base = self.endpoint.trim_end_matches('/');
        if base.ends_with("/chat/completions") { base.to_string() } else { format!("{base}/chat/completions") }
    }
}

/// `url` with any user name and password (`scheme://user:key@host`) taken out, for showing.
pub fn redact_url(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else { return url.to_string() };
    let authority_end = rest.find(['/', '?', '#']).unwrap_or(rest.len());
    match rest[..authority_end].rfind('@') {
        Some(at) => format!("{scheme}://{}", &rest[at + 1..]),
        None => url.to_string(),
    }
}

/// `text` with every occurrence of `secret` replaced, so that a key a server echoes back is
/// never shown, logged, cached or stored in a verdict. Short secrets (under 4 characters) are
/// not searched for: they would blank out ordinary words.
fn redact(text: &str, secret: Option<&str>) -> String {
    match secret {
        Some(secret) if secret.len() >= 4 && text.contains(secret) => text.replace(secret, "[redacted]"),
        _ => text.to_string(),
    }
}

/// Longest wait between two attempts, whatever a server's Retry-After asks.
pub const MAX_RETRY_AFTER_SECS: f64 = 30.0;
/// Largest answer read from the server (a verdict is a few hundred bytes).
pub const MAX_ANSWER_BYTES: u64 = 1 << 20;

/// The `vlm` verifier.
pub struct VlmVerifier {
    config: VlmConfig,
    prompt: String,
    url: String,
    agent: ureq::Agent,
    cache_dir: Option<PathBuf>,
    /// Encoded reference parts, by reference identity (they are the same for every rollout).
    references: Mutex<HashMap<String, Arc<Vec<Value>>>>,
    requests_sent: AtomicUsize,
    cache_hits: AtomicUsize,
}

impl VlmVerifier {
    /// `cache_dir`: where answers are kept (ignored when the config turns the cache off).
    pub fn new(config: VlmConfig, cache_dir: Option<&Path>) -> Result<VlmVerifier, String> {
        config.validate()?;
        let prompt = match &config.prompt {
            Some(path) => {
                s2s_data::read_regular_text(path, 1 << 20).map_err(|error| format!("cannot read the vlm prompt file {}: {error}", path.display()))?
            }
            None => DEFAULT_PROMPT.to_string(),
        };
        if !prompt.contains("{instruction}") {
            return Err("the vlm prompt must contain {instruction}, where the task's instruction goes".into());
        }
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(Duration::from_secs_f64(config.timeout_secs)))
            .http_status_as_error(false)
            // A redirect would replay the POST as a GET without the rollout, and its answer be
            // taken as the verdict: a 3xx is an error instead.
            .max_redirects(0)
            .user_agent(concat!("seed2scale/", env!("CARGO_PKG_VERSION")))
            .build()
            .into();
        let cache_dir = match (config.cache, cache_dir) {
            (true, Some(dir)) => {
                std::fs::create_dir_all(dir).map_err(|error| format!("cannot create the verifier cache {}: {error}", dir.display()))?;
                Some(dir.to_path_buf())
            }
            _ => None,
        };
        let url = config.url();
        Ok(VlmVerifier {
            config,
            prompt,
            url,
            agent,
            cache_dir,
            references: Mutex::new(HashMap::new()),
            requests_sent: AtomicUsize::new(0),
            cache_hits: AtomicUsize::new(0),
        })
    }

    /// HTTP requests sent so far (retries included).
    pub fn requests_sent(&self) -> usize {
        self.requests_sent.load(Ordering::Relaxed)
    }

    /// Answers taken from the cache so far.
    pub fn cache_hits(&self) -> usize {
        self.cache_hits.load(Ordering::Relaxed)
    }

    /// The content parts showing one episode.
    fn episode_parts(&self, episode: &Episode, label: &str, description: &str) -> Result<Vec<Value>, String> {
        let count = self.config.frames as usize;
        let sampled = frames::sample(episode, &self.config.camera, count, self.config.image_size)?;
        let n = sampled.images.len();
        let mut parts = vec![json!({"type": "text", "text": format!("{label}: {description}, {n} frames in time order.")})];
        if self.config.video {
            let duration = episode.frames.last().map_or(1.0, |f| f.timestamp_secs).max(0.1);
            let fps = ((n as f32 / duration).round() as u32).max(1);
            let mp4 = frames::encode_mp4(&sampled, fps)?;
            let url = format!("data:video/mp4;base64,{}", base64::engine::general_purpose::STANDARD.encode(mp4));
            parts.push(json!({"type": "video_url", "video_url": {"url": url}}));
        } else {
            push_image_parts(&mut parts, &sampled, label, self.config.jpeg_quality)?;
        }
        Ok(parts)
    }

    fn reference_parts(&self, reference: &Episode) -> Result<Arc<Vec<Value>>, String> {
        let key =
            format!("{}|{}|{}|{:?}", reference.instruction, reference.len(), reference.provenance.rollout_index, reference.provenance.start_xy_m);
        if let Some(parts) = self.references.lock().expect("not poisoned").get(&key) {
            return Ok(parts.clone());
        }
        let parts = Arc::new(
            self.episode_parts(reference, "Reference", "a successful demonstration of the task")
                .map_err(|error| format!("reference episode: {error}"))?,
        );
        self.references.lock().expect("not poisoned").insert(key, parts.clone());
        Ok(parts)
    }

    /// The request body for one rollout.
    pub fn request_body(&self, rollout: &Episode, reference: &Episode) -> Result<Value, String> {
        let mut content: Vec<Value> = self.reference_parts(reference)?.as_ref().clone();
        content.extend(self.episode_parts(rollout, "Rollout", "the attempt to judge").map_err(|error| format!("rollout: {error}"))?);
        let prompt = self.prompt.replace("{instruction}", &rollout.instruction).replace("{frames}", &self.config.frames.to_string());
        content.push(json!({"type": "text", "text": prompt}));
        Ok(json!({
            "model": self.config.model,
            "messages": [{"role": "user", "content": content}],
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
        }))
    }

    fn cache_path(&self, key: &str) -> Option<PathBuf> {
        self.cache_dir.as_ref().map(|dir| dir.join(format!("{key}.json")))
    }

    /// The model's answer text, from the cache or the server.
    fn answer(&self, body: &[u8]) -> Result<(String, bool), String> {
        let key = hex(&Sha256::digest(body));
        if let Some(path) = self.cache_path(&key)
            && let Ok(bytes) = s2s_data::read_regular_file(&path, 2 * MAX_ANSWER_BYTES)
            && let Ok(entry) = serde_json::from_slice::<Value>(&bytes)
            && let Some(answer) = entry["answer"].as_str()
        {
            self.cache_hits.fetch_add(1, Ordering::Relaxed);
            return Ok((answer.to_string(), true));
        }
        let answer = self.post(body)?;
        if let Some(path) = self.cache_path(&key) {
            let entry = json!({"model": self.config.model, "answer": answer});
            // A cache that cannot be written costs only a repeated request later. Written
            // through a fresh file, so a link planted at the name is replaced, not followed.
            let _ = s2s_data::lerobot::write_atomic(&path, entry.to_string().as_bytes());
        }
        Ok((answer, false))
    }

    /// POSTs with retries; returns the assistant message's text. The whole exchange, waits
    /// included, ends within (retries + 1) x timeout-secs plus the backoff: a server's
    /// Retry-After is honoured only up to [`MAX_RETRY_AFTER_SECS`] and the time left.
    fn post(&self, body: &[u8]) -> Result<String, String> {
        let key = std::env::var(&self.config.api_key_env).ok().filter(|k| !k.is_empty());
        // Whatever the server sends back, an answer or an error, never carries the key on.
        match self.post_with(body, key.as_deref()) {
            Ok(answer) => Ok(redact(&answer, key.as_deref())),
            Err(error) => Err(redact(&error, key.as_deref())),
        }
    }

    fn post_with(&self, body: &[u8], key: Option<&str>) -> Result<String, String> {
        let attempts = self.config.retries + 1;
        let backoff_total: f64 = (0..attempts).map(|a| (self.config.backoff_secs * 2f64.powi(a as i32)).min(MAX_RETRY_AFTER_SECS)).sum();
        let deadline = Instant::now() + Duration::from_secs_f64(self.config.timeout_secs * f64::from(attempts) + backoff_total);
        let mut last_error = String::new();
        for attempt in 0..attempts {
            self.requests_sent.fetch_add(1, Ordering::Relaxed);
            let mut request = self.agent.post(&self.url).header("Content-Type", "application/json");
            if let Some(key) = key {
                request = request.header("Authorization", format!("Bearer {key}"));
            }
            let mut wait = (self.config.backoff_secs * 2f64.powi(attempt as i32)).min(MAX_RETRY_AFTER_SECS);
            match request.send(body) {
                Ok(mut response) => {
                    let status = response.status().as_u16();
                    let retry_after = response.headers().get("retry-after").and_then(|v| v.to_str().ok()).and_then(|v| v.trim().parse::<f64>().ok());
                    let text = match response.body_mut().with_config().limit(MAX_ANSWER_BYTES).read_to_string() {
                        Ok(text) => text,
                        Err(error) => {
                            // A reply cut off, or larger than any answer should be: retried.
                            last_error = match error {
                                ureq::Error::BodyExceedsLimit(_) => format!("the answer from {} is larger than {MAX_ANSWER_BYTES} bytes", self.url),
                                other => format!("the answer from {} was cut off ({other})", self.url),
                            };
                            if attempt + 1 < attempts && Instant::now() + Duration::from_secs_f64(wait) < deadline {
                                std::thread::sleep(Duration::from_secs_f64(wait));
                            }
                            continue;
                        }
                    };
                    if (200..300).contains(&status) {
                        return message_text(&text);
                    }
                    if (300..400).contains(&status) {
                        return Err(format!(
                            "HTTP {status} from {}: a redirect, which is not followed (it would not resend the rollout); set the endpoint to where it leads",
                            self.url
                        ));
                    }
                    last_error = format!("HTTP {status} from {}: {}", self.url, server_message(&text));
                    if !(status == 429 || status == 408 || status >= 500) {
                        return Err(last_error);
                    }
                    if let Some(seconds) = retry_after.filter(|s| s.is_finite()) {
                        wait = seconds.clamp(0.0, MAX_RETRY_AFTER_SECS);
                    }
                }
                Err(ureq::Error::Timeout(_)) => last_error = format!("no answer from {} within {} s", self.url, self.config.timeout_secs),
                Err(error) => last_error = format!("cannot reach {}: {error}", self.url),
            }
            if attempt + 1 < attempts {
                let left = deadline.saturating_duration_since(Instant::now());
                if Duration::from_secs_f64(wait) >= left {
                    return Err(format!("{last_error} (gave up after {} attempts: waiting {wait:.0} s more would pass the time limit)", attempt + 1));
                }
                std::thread::sleep(Duration::from_secs_f64(wait));
            }
        }
        Err(format!("{last_error} (gave up after {attempts} attempts)"))
    }

    fn judge(&self, rollout: &Episode, reference: &Episode) -> Judgement {
        if let Some(unscored) = same_task(rollout, reference) {
            return unscored;
        }
        let started = Instant::now();
        let body = match self.request_body(rollout, reference) {
            Ok(body) => serde_json::to_vec(&body).expect("serialises"),
            Err(reason) => return Judgement::Unscored { reason },
        };
        let (answer, cached) = match self.answer(&body) {
            Ok(answer) => answer,
            Err(reason) => return Judgement::Unscored { reason },
        };
        match parse_answer(&answer) {
            Ok(parsed) => Judgement::Scored(Verdict {
                score: parsed.score,
                success: parsed.success,
                rationale: if cached { format!("{} (cached)", parsed.reason) } else { parsed.reason },
                raw_response: answer,
                latency_secs: started.elapsed().as_secs_f64(),
            }),
            Err(reason) => Judgement::Unscored { reason },
        }
    }
}

fn push_image_parts(parts: &mut Vec<Value>, sampled: &Sampled, label: &str, quality: u8) -> Result<(), String> {
    let n = sampled.images.len();
    for (i, (image, t)) in sampled.images.iter().zip(&sampled.times_secs).enumerate() {
        let jpeg = frames::encode_jpeg(image, quality)?;
        parts.push(json!({"type": "text", "text": format!("{label} frame {}/{n} (t = {t:.1} s)", i + 1)}));
        let url = format!("data:image/jpeg;base64,{}", base64::engine::general_purpose::STANDARD.encode(jpeg));
        parts.push(json!({"type": "image_url", "image_url": {"url": url}}));
    }
    Ok(())
}

/// `choices[0].message.content` of a chat completion (a string, or a list of text parts).
fn message_text(body: &str) -> Result<String, String> {
    let shown = || body.chars().take(120).collect::<String>();
    let value: Value = serde_json::from_str(body).map_err(|_| format!("the server's answer is not JSON: '{}'", shown()))?;
    let content = &value["choices"][0]["message"]["content"];
    match content {
        Value::String(text) => Ok(text.clone()),
        Value::Array(parts) => Ok(parts.iter().filter_map(|p| p["text"].as_str()).collect::<Vec<_>>().join("")),
        _ => Err(format!("the server's answer has no choices[0].message.content: '{}'", shown())),
    }
}

/// The `error.message` of an OpenAI-style error body, else the body's start.
fn server_message(body: &str) -> String {
    serde_json::from_str::<Value>(body)
        .ok()
        .and_then(|v| v["error"]["message"].as_str().or(v["message"].as_str()).map(str::to_string))
        .unwrap_or_else(|| body.chars().take(200).collect())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl Verifier for VlmVerifier {
    fn name(&self) -> &str {
        "vlm"
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn verify(&self, rollout: &Episode, reference: &Episode) -> Judgement {
        self.judge(rollout, reference)
    }

    /// Up to `concurrency` requests in flight; verdicts in the order of `items`.
    fn verify_batch(&self, items: &[(&Episode, &Episode)]) -> Vec<Judgement> {
        let next = AtomicUsize::new(0);
        let results: Mutex<Vec<Option<Judgement>>> = Mutex::new(vec![None; items.len()]);
        let workers = self.config.concurrency.min(items.len());
        std::thread::scope(|scope| {
            for _ in 0..workers {
                scope.spawn(|| {
                    loop {
                        let index = next.fetch_add(1, Ordering::Relaxed);
                        let Some((rollout, reference)) = items.get(index) else { break };
                        let judgement = self.judge(rollout, reference);
                        results.lock().expect("not poisoned")[index] = Some(judgement);
                    }
                });
            }
        });
        results.into_inner().expect("not poisoned").into_iter().map(|j| j.expect("every item judged")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_defaults_and_bad_values() {
        let config = VlmConfig::default();
        assert_eq!(config.url(), "http://127.0.0.1:8000/v1/chat/completions");
        assert!(config.validate().is_ok());
        let bad = VlmConfig { endpoint: "localhost:8000".into(), ..VlmConfig::default() };
        assert!(bad.validate().unwrap_err().contains("http://"));
        let bad = VlmConfig { frames: 0, ..VlmConfig::default() };
        assert!(bad.validate().unwrap_err().contains("frames"));
        assert!(toml::from_str::<VlmConfig>("framez = 3").is_err());
    }

    #[test]
    fn content_of_a_chat_completion() {
        assert_eq!(message_text(r#"{"choices":[{"message":{"content":"hi"}}]}"#).unwrap(), "hi");
        assert_eq!(message_text(r#"{"choices":[{"message":{"content":[{"type":"text","text":"a"},{"type":"text","text":"b"}]}}]}"#).unwrap(), "ab");
        assert!(message_text("<html>").unwrap_err().contains("not JSON"));
        assert!(message_text(r#"{"choices":[]}"#).unwrap_err().contains("no choices"));
        assert_eq!(server_message(r#"{"error":{"message":"The model `x` does not exist."}}"#), "The model `x` does not exist.");
    }
}
