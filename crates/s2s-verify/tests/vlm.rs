//! The `vlm` verifier against a real HTTP server on loopback that checks every request's shape
//! (model, messages, number and order of images, each a JPEG of the configured size) and answers
//! from a script keyed by the case name in the instruction.
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use base64::Engine as _;
use s2s_data::{Episode, Frame, Image, Origin, Outcome, Provenance};
use s2s_verify::local_server::{LocalServer, Reply, Request};
use s2s_verify::{Judgement, Verifier, VlmConfig, VlmVerifier};

const MODEL: &str = "test-vlm";

fn episode(instruction: &str, len: usize, shade: u8) -> Episode {
    let image = |t: usize, camera: u8| {
        let rgb = (0..48 * 48).flat_map(|p| [shade.wrapping_add(t as u8), (p % 48) as u8 * 5, camera * 100]).collect();
        Image::new(48, 48, rgb)
    };
    Episode {
        task: "t".into(),
        instruction: instruction.into(),
        fps: 15,
        cameras: vec!["front".into(), "wrist".into()],
        frames: (0..len)
            .map(|t| Frame {
                images: vec![image(t, 0), image(t, 1)],
                state: vec![0.0; 8],
                environment_state: Vec::new(),
                action: vec![t as f32; 8],
                timestamp_secs: t as f32 / 15.0,
            })
            .collect(),
        provenance: Provenance::unverified(Origin::Collector, Some(0), shade.into(), [0.0, 0.0]),
        outcome: Some(Outcome {
            success: true,
            final_object_pos_m: [0.0; 3],
            target_pos_m: [0.0; 3],
            dropped: false,
            table_contact_steps: 0,
            success_step: Some(3),
        }),
    }
}

fn pair(case: &str) -> (Episode, Episode) {
    let instruction = format!("put the cylinder in the box [case:{case}]");
    (episode(&instruction, 40, 7), episode(&instruction, 30, 1))
}

/// What the server saw: problems with request shapes, and requests per case.
#[derive(Default)]
struct Seen {
    violations: Vec<String>,
    attempts: HashMap<String, usize>,
}

fn text_of(request: &serde_json::Value) -> String {
    request["messages"][0]["content"].as_array().into_iter().flatten().filter_map(|p| p["text"].as_str()).collect::<Vec<_>>().join("\n")
}

/// Checks one request's shape; returns its case name.
fn check_shape(request: &Request, frames: usize, size: usize, violations: &mut Vec<String>) -> String {
    let Some(body) = request.json() else {
        violations.push("body is not JSON".into());
        return String::new();
    };
    if request.method != "POST" || request.path != "/v1/chat/completions" {
        violations.push(format!("{} {}", request.method, request.path));
    }
    let text = text_of(&body);
    let case = text.split("[case:").nth(1).and_then(|rest| rest.split(']').next()).unwrap_or("").to_string();
    let parts = body["messages"][0]["content"].as_array().cloned().unwrap_or_default();
    if body["messages"].as_array().map(Vec::len) != Some(1) || body["messages"][0]["role"] != "user" {
        violations.push(format!("{case}: expected one user message"));
    }
    if parts.last().and_then(|p| p["text"].as_str()).is_none_or(|t| !t.contains("put the cylinder in the box")) {
        violations.push(format!("{case}: the prompt with the instruction is not the last part"));
    }
    let videos = parts.iter().filter(|p| p["type"] == "video_url").count();
    if videos > 0 {
        for part in parts.iter().filter(|p| p["type"] == "video_url") {
            let url = part["video_url"]["url"].as_str().unwrap_or_default();
            let mp4 = url.strip_prefix("data:video/mp4;base64,").and_then(|b| base64::engine::general_purpose::STANDARD.decode(b).ok());
            if mp4.as_ref().is_none_or(|m| m.len() < 12 || &m[4..8] != b"ftyp") {
                violations.push(format!("{case}: a video part is not a base64 MP4"));
            }
        }
        if videos != 2 {
            violations.push(format!("{case}: {videos} videos, expected 2"));
        }
        return case;
    }
    // Images: a label, then the image, reference frames first, each set in time order.
    let mut labels = Vec::new();
    let mut images = 0;
    for (i, part) in parts.iter().enumerate() {
        if part["type"] != "image_url" {
            continue;
        }
        images += 1;
        labels.push(parts.get(i.wrapping_sub(1)).and_then(|p| p["text"].as_str()).unwrap_or("").to_string());
        let url = part["image_url"]["url"].as_str().unwrap_or_default();
        let Some(jpeg) = url.strip_prefix("data:image/jpeg;base64,").and_then(|b| base64::engine::general_purpose::STANDARD.decode(b).ok()) else {
            violations.push(format!("{case}: image {images} is not a base64 JPEG data URL"));
            continue;
        };
        let mut decoder = zune_jpeg::JpegDecoder::new(zune_jpeg::zune_core::bytestream::ZCursor::new(&jpeg));
        match decoder.decode() {
            Ok(pixels) => {
                let (w, h) = decoder.dimensions().unwrap_or((0, 0));
                if (w, h) != (size, size) || pixels.len() != size * size * 3 {
                    violations.push(format!("{case}: image {images} is {w}x{h}, expected {size}x{size}"));
                }
            }
            Err(error) => violations.push(format!("{case}: image {images} does not decode: {error}")),
        }
    }
    let expected: Vec<String> =
        (1..=frames).map(|i| format!("Reference frame {i}/{frames}")).chain((1..=frames).map(|i| format!("Rollout frame {i}/{frames}"))).collect();
    if images != 2 * frames || labels.iter().zip(&expected).any(|(label, prefix)| !label.starts_with(prefix.as_str())) {
        violations.push(format!("{case}: images {images}, labels {labels:?}"));
    }
    case
}

/// Starts the scripted server. `frames`/`size`: the shape every request must have.
fn scripted_server(frames: usize, size: usize) -> (LocalServer, Arc<Mutex<Seen>>) {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let handler_seen = seen.clone();
    let server = LocalServer::start(move |request| {
        let mut seen = handler_seen.lock().unwrap();
        let mut violations = Vec::new();
        let case = check_shape(request, frames, size, &mut violations);
        seen.violations.extend(violations);
        let attempt = {
            let count = seen.attempts.entry(case.clone()).or_default();
            *count += 1;
            *count
        };
        let model = request.json().and_then(|b| b["model"].as_str().map(str::to_string)).unwrap_or_default();
        if model != MODEL {
            return Reply::error(404, &format!("The model `{model}` does not exist."));
        }
        if case == "keyed" && request.headers.get("authorization").map(String::as_str) != Some("Bearer secret-123") {
            return Reply::error(401, "missing or wrong API key");
        }
        match (case.as_str(), attempt) {
            ("good" | "keyed" | "video" | "batch", _) => Reply::chat(r#"{"score": 8, "success": true, "reason": "placed cleanly"}"#),
            ("fenced", _) => Reply::chat("Sure.\n```json\n{\"score\": 7.5, \"success\": true, \"reason\": \"a little slow\"}\n```"),
            ("prose", _) => Reply::chat("The cylinder ends up next to the box, not in it. Score: 2"),
            ("garbage", _) => Reply::chat("I'm sorry, I can't help with that."),
            ("out-of-range", _) => Reply::chat(r#"{"score": 42, "success": true}"#),
            ("slow", _) => Reply::chat(r#"{"score": 9, "success": true}"#).after(Duration::from_secs(6)),
            ("flaky", 1 | 2) => Reply::error(500, "worker crashed"),
            ("flaky", _) => Reply::chat(r#"{"score": 6, "success": true, "reason": "ok"}"#),
            ("limited", 1) => Reply::error(429, "rate limited").with_header("Retry-After", "1"),
            ("limited", _) => Reply::chat(r#"{"score": 9, "success": true}"#),
            ("stubborn", _) => Reply::error(429, "come back tomorrow").with_header("Retry-After", "100000"),
            _ => Reply::error(400, &format!("unknown case '{case}'")),
        }
    })
    .unwrap();
    (server, seen)
}

fn config(server: &LocalServer) -> VlmConfig {
    VlmConfig {
        endpoint: server.url(),
        model: MODEL.into(),
        frames: 4,
        image_size: 32,
        timeout_secs: 5.0,
        retries: 3,
        backoff_secs: 0.01,
        cache: false,
        ..VlmConfig::default()
    }
}

fn verdict(judgement: &Judgement) -> (f32, bool) {
    match judgement {
        Judgement::Scored(v) => (v.score, v.success),
        Judgement::Unscored { reason } => panic!("unscored: {reason}"),
    }
}

fn unscored_reason(judgement: &Judgement) -> &str {
    match judgement {
        Judgement::Unscored { reason } => reason,
        Judgement::Scored(v) => panic!("scored {v:?}"),
    }
}

#[test]
fn scripted_answers_give_the_right_verdicts() {
    let (server, seen) = scripted_server(4, 32);
    let verifier = VlmVerifier::new(config(&server), None).unwrap();
    let cases = ["good", "fenced", "prose", "garbage", "out-of-range", "flaky"];
    let pairs: Vec<(Episode, Episode)> = cases.iter().map(|c| pair(c)).collect();
    let items: Vec<(&Episode, &Episode)> = pairs.iter().map(|(r, s)| (r, s)).collect();
    let judgements = verifier.verify_batch(&items);
    assert_eq!(verdict(&judgements[0]), (8.0, true));
    assert_eq!(verdict(&judgements[1]), (7.5, true));
    assert_eq!(verdict(&judgements[2]), (2.0, false));
    assert!(unscored_reason(&judgements[3]).contains("no score"), "{:?}", judgements[3]);
    assert!(unscored_reason(&judgements[4]).contains("outside 0-10"), "{:?}", judgements[4]);
    assert_eq!(verdict(&judgements[5]), (6.0, true));
    if let Judgement::Scored(v) = &judgements[0] {
        assert_eq!(v.rationale, "placed cleanly");
        assert!(v.raw_response.contains("\"score\": 8"));
    }
    // Fail closed: nothing unscored is admitted, even at gamma 0.
    for judgement in &judgements {
        assert_eq!(judgement.admitted(0.0), judgement.score().is_some());
    }
    assert!(judgements[0].admitted(6.0) && !judgements[2].admitted(6.0));
    let seen = seen.lock().unwrap();
    assert!(seen.violations.is_empty(), "{:?}", seen.violations);
    assert_eq!(seen.attempts["flaky"], 3, "two 500s, then the answer");
    assert_eq!(seen.attempts["good"], 1);
}

#[test]
fn timeouts_rate_limits_wrong_models_and_dead_endpoints() {
    let (server, seen) = scripted_server(4, 32);
    // A slow answer past the timeout, retried once, is unscored.
    let impatient = VlmVerifier::new(VlmConfig { timeout_secs: 0.5, retries: 1, ..config(&server) }, None).unwrap();
    let (rollout, reference) = pair("slow");
    let started = Instant::now();
    let reason = unscored_reason(&impatient.verify(&rollout, &reference)).to_string();
    assert!(reason.contains("within 0.5 s") && reason.contains("2 attempts"), "{reason}");
    assert!(started.elapsed() < Duration::from_secs(5), "gave up at the timeout, not after the answer: {:?}", started.elapsed());

    // 429 with Retry-After: 1 waits that long (not the 10 ms backoff), then succeeds.
    let verifier = VlmVerifier::new(config(&server), None).unwrap();
    let (rollout, reference) = pair("limited");
    let started = Instant::now();
    assert_eq!(verdict(&verifier.verify(&rollout, &reference)), (9.0, true));
    assert!(started.elapsed() >= Duration::from_millis(950), "{:?}", started.elapsed());

    // Retry-After: 100000 does not hang the verifier: waits are capped and the exchange ends
    // within its time limit ((retries + 1) x timeout plus the backoff).
    let bounded = VlmVerifier::new(VlmConfig { timeout_secs: 0.5, retries: 2, ..config(&server) }, None).unwrap();
    let (rollout, reference) = pair("stubborn");
    let started = Instant::now();
    let reason = unscored_reason(&bounded.verify(&rollout, &reference)).to_string();
    assert!(reason.contains("429") && reason.contains("time limit"), "{reason}");
    assert!(started.elapsed() < Duration::from_secs(3), "{:?}", started.elapsed());

    // A wrong model name is a 404: not retried, unscored with the server's message.
    let wrong = VlmVerifier::new(VlmConfig { model: "qwen-typo".into(), ..config(&server) }, None).unwrap();
    let (rollout, reference) = pair("wrong-model");
    let reason = unscored_reason(&wrong.verify(&rollout, &reference)).to_string();
    assert!(reason.contains("404") && reason.contains("qwen-typo` does not exist"), "{reason}");
    assert_eq!(seen.lock().unwrap().attempts["wrong-model"], 1);

    // A reference of another task: unscored, and no request is sent.
    let (rollout, _) = pair("good");
    let (_, other) = pair("other-task");
    let before = server.requests();
    assert!(unscored_reason(&verifier.verify(&rollout, &other)).contains("another task"));
    assert_eq!(server.requests(), before);

    // Nothing listens: unscored, naming the endpoint.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dead = VlmVerifier::new(VlmConfig { endpoint: format!("http://127.0.0.1:{port}/v1"), retries: 1, ..config(&server) }, None).unwrap();
    let reason = unscored_reason(&dead.verify(&rollout, &pair("good").1)).to_string();
    assert!(reason.contains("cannot reach") && reason.contains(&port.to_string()), "{reason}");
    assert!(seen.lock().unwrap().violations.is_empty());
}

#[test]
fn the_cache_answers_a_resumed_run_and_the_key_stays_secret() {
    let (server, seen) = scripted_server(4, 32);
    let cache = std::env::temp_dir().join(format!("s2s-vlm-cache-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&cache);
    // SAFETY: this variable is read only by this test's verifiers.
    unsafe { std::env::set_var("S2S_VLM_TEST_KEY", "secret-123") };
    let keyed = VlmConfig { api_key_env: "S2S_VLM_TEST_KEY".into(), cache: true, ..config(&server) };
    let (rollout, reference) = pair("keyed");
    let first = VlmVerifier::new(keyed.clone(), Some(&cache)).unwrap();
    assert_eq!(verdict(&first.verify(&rollout, &reference)), (8.0, true));
    assert_eq!(first.verify(&rollout, &reference).score(), Some(8.0));
    // A new verifier over the same directory: what a resumed run builds.
    let resumed = VlmVerifier::new(keyed.clone(), Some(&cache)).unwrap();
    let again = resumed.verify(&rollout, &reference);
    assert_eq!(again.score(), Some(8.0));
    assert!(matches!(&again, Judgement::Scored(v) if v.rationale.ends_with("(cached)")));
    assert_eq!(seen.lock().unwrap().attempts["keyed"], 1, "one request, two cache hits");
    assert_eq!(first.cache_hits() + resumed.cache_hits(), 2);
    // A different rollout is a different request.
    let (mut other, _) = pair("keyed");
    other.frames.truncate(20);
    assert_eq!(resumed.verify(&other, &reference).score(), Some(8.0));
    assert_eq!(seen.lock().unwrap().attempts["keyed"], 2);
    for entry in std::fs::read_dir(&cache).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        assert!(!text.contains("secret-123"));
    }
    // Without the key the server refuses; the reason does not echo any key.
    let unkeyed = VlmVerifier::new(VlmConfig { api_key_env: "S2S_VLM_TEST_KEY_UNSET".into(), ..keyed }, None).unwrap();
    let reason = unscored_reason(&unkeyed.verify(&other, &reference)).to_string();
    assert!(reason.contains("401") && !reason.contains("secret"), "{reason}");
    let _ = std::fs::remove_dir_all(&cache);
}

#[test]
fn video_parts_and_the_concurrency_limit() {
    let (server, seen) = scripted_server(4, 32);
    let video = VlmVerifier::new(VlmConfig { video: true, ..config(&server) }, None).unwrap();
    let (rollout, reference) = pair("video");
    assert_eq!(verdict(&video.verify(&rollout, &reference)), (8.0, true));

    let (slow_server, slow_seen) = {
        let seen = Arc::new(Mutex::new(0usize));
        let counter = seen.clone();
        let server = LocalServer::start(move |_| {
            *counter.lock().unwrap() += 1;
            Reply::chat(r#"{"score": 8, "success": true}"#).after(Duration::from_millis(150))
        })
        .unwrap();
        (server, seen)
    };
    let limited = VlmVerifier::new(VlmConfig { concurrency: 3, ..config(&slow_server) }, None).unwrap();
    let pairs: Vec<(Episode, Episode)> = (0..9).map(|_| pair("batch")).collect();
    let items: Vec<(&Episode, &Episode)> = pairs.iter().map(|(r, s)| (r, s)).collect();
    let judgements = limited.verify_batch(&items);
    assert!(judgements.iter().all(|j| j.score() == Some(8.0)));
    assert_eq!(*slow_seen.lock().unwrap(), 9);
    assert!(slow_server.max_in_flight() <= 3 && slow_server.max_in_flight() >= 2, "{}", slow_server.max_in_flight());
    assert!(seen.lock().unwrap().violations.is_empty(), "{:?}", seen.lock().unwrap().violations);
}

#[test]
fn a_key_the_server_echoes_back_is_never_shown_cached_or_stored() {
    // A server that puts the Authorization header into its 401 message, and into a 200 answer.
    let echo = |request: &Request| {
        let auth = request.headers.get("authorization").cloned().unwrap_or_default();
        if request.path.contains("denied") {
            Reply::error(401, &format!("bad key {auth}"))
        } else {
            Reply::chat(&format!("{{\"score\": 8, \"success\": true, \"reason\": \"you sent {auth}\"}}"))
        }
    };
    let server = LocalServer::start(echo).unwrap();
    let cache = tempfile::tempdir().unwrap();
    // SAFETY: this variable is read only by this test's verifiers.
    unsafe { std::env::set_var("S2S_VLM_ECHO_KEY", "sk-echo-4242") };
    let keyed = VlmConfig { api_key_env: "S2S_VLM_ECHO_KEY".into(), retries: 0, cache: true, ..config(&server) };
    let (rollout, reference) = pair("echo");
    let denied = VlmVerifier::new(VlmConfig { endpoint: format!("{}/denied", server.url()), ..keyed.clone() }, None).unwrap();
    let reason = unscored_reason(&denied.verify(&rollout, &reference)).to_string();
    assert!(reason.contains("401") && reason.contains("[redacted]") && !reason.contains("sk-echo-4242"), "{reason}");
    let verifier = VlmVerifier::new(keyed, Some(cache.path())).unwrap();
    let judgement = verifier.verify(&rollout, &reference);
    let stored = serde_json::to_string(&judgement).unwrap();
    assert!(judgement.score() == Some(8.0) && !stored.contains("sk-echo-4242") && stored.contains("[redacted]"), "{stored}");
    for entry in std::fs::read_dir(cache.path()).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        assert!(!text.contains("sk-echo-4242"), "{text}");
    }
    // A key in the endpoint's URL is refused up front, and the refusal does not show it.
    let url = server.url().replacen("http://", "http://user:sk-in-url-99@", 1);
    let error = VlmVerifier::new(VlmConfig { endpoint: url, ..config(&server) }, None).err().unwrap();
    assert!(error.contains("api-key-env") && !error.contains("sk-in-url-99"), "{error}");
    assert_eq!(s2s_verify::vlm::redact_url("https://u:k@host:1/v1?x=@"), "https://host:1/v1?x=@");
}

#[test]
fn a_redirect_is_not_followed_and_never_scored() {
    // 301 and 302 would replay the POST as a GET without the rollout; that GET's answer must
    // not become a verdict.
    for status in [301u16, 302, 303, 307, 308] {
        let server = LocalServer::start(move |request: &Request| {
            if request.method == "POST" {
                Reply { status, headers: vec![("Location".into(), "/elsewhere/chat/completions".into())], body: String::new(), delay: Duration::ZERO }
            } else {
                Reply::chat("{\"score\": 8, \"success\": true, \"reason\": \"never saw it\"}")
            }
        })
        .unwrap();
        let verifier = VlmVerifier::new(VlmConfig { retries: 0, ..config(&server) }, None).unwrap();
        let (rollout, reference) = pair("redirect");
        let judgement = verifier.verify(&rollout, &reference);
        assert!(!judgement.admitted(0.0), "{status}: {judgement:?}");
        let reason = unscored_reason(&judgement).to_string();
        assert!(reason.contains(&status.to_string()) && reason.contains("redirect"), "{reason}");
        assert_eq!(server.requests(), 1, "{status}: the redirect was followed");
    }
}

#[test]
fn an_endpoint_that_is_not_a_url_and_a_camera_that_is_a_path_are_refused_up_front() {
    for endpoint in ["http://[::1", "http://", "http:///v1"] {
        let error = VlmConfig { endpoint: endpoint.into(), ..VlmConfig::default() }.validate().unwrap_err();
        assert!(error.contains("endpoint"), "{endpoint}: {error}");
    }
    for camera in ["../../etc", "/front", ".", "a/b"] {
        let error = VlmConfig { camera: camera.into(), ..VlmConfig::default() }.validate().unwrap_err();
        assert!(error.contains("camera"), "{camera}: {error}");
    }
}
