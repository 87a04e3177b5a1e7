//! The T5 encoder and tokenizer against reference outputs that Hugging Face `transformers` and
//! `tokenizers` computed once for a tiny random T5 (tests/python/make_t5_fixture.py).
#![allow(clippy::unwrap_used, reason = "tests unwrap: a failure is the test failing")]

use std::path::Path;

use s2s_policy::{T5Encoder, TextEncoder, UnigramTokenizer};

fn fixture() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/tiny-t5"))
}

fn references() -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(fixture().join("reference.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["references"].as_array().unwrap().clone()
}

#[test]
fn tokenizer_matches_huggingface_tokenizers() {
    let tokenizer = UnigramTokenizer::load(&fixture().join("tokenizer.json")).unwrap();
    for reference in references() {
        let mut ids = tokenizer.encode(reference["text"].as_str().unwrap());
        ids.push(tokenizer.eos_id);
        let expected: Vec<u32> = reference["ids"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u32).collect();
        assert_eq!(ids, expected, "{}", reference["text"]);
    }
}

#[test]
fn encoder_matches_transformers_to_1e4() {
    let encoder = T5Encoder::load(fixture()).unwrap();
    let mut worst = 0.0f32;
    for reference in references() {
        let ids: Vec<u32> = reference["ids"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as u32).collect();
        let hidden = encoder.forward(&ids);
        let expected = reference["hidden"].as_array().unwrap();
        assert_eq!(hidden.len(), expected.len());
        for (row, expected_row) in hidden.iter().zip(expected) {
            for (value, e) in row.iter().zip(expected_row.as_array().unwrap()) {
                worst = worst.max((value - e.as_f64().unwrap() as f32).abs());
            }
        }
    }
    assert!(worst < 1e-4, "largest difference from transformers: {worst}");
}

#[test]
fn full_text_encoder_and_missing_tensors() {
    let encoder = TextEncoder::t5_from_dir(fixture()).unwrap();
    assert_eq!(encoder.encode("stack the can").len(), 4);
    assert_eq!(encoder.dim(), 16);

    // Weights lacking a tensor are refused, naming it.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(fixture().join("config.json"), dir.path().join("config.json")).unwrap();
    let bytes = std::fs::read(fixture().join("model.safetensors")).unwrap();
    let tensors = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let kept: Vec<(String, safetensors::tensor::TensorView)> =
        tensors.tensors().into_iter().filter(|(name, _)| !name.contains("block.1.layer.1.DenseReluDense.wo")).collect();
    safetensors::serialize_to_file(kept, None, &dir.path().join("model.safetensors")).unwrap();
    let error = T5Encoder::load(dir.path()).err().expect("must fail").to_string();
    assert!(error.contains("encoder.block.1.layer.1.DenseReluDense.wo.weight"), "{error}");
}

#[test]
fn hashed_embedding_is_deterministic_and_distinguishes_instructions() {
    let encoder = TextEncoder::Hashed { dim: 32 };
    let a = encoder.encode("Grasp the red cylinder");
    assert_eq!(a, encoder.encode("grasp THE red, cylinder"));
    assert_eq!(a.len(), 4);
    assert_ne!(a, encoder.encode("Grasp the blue cylinder"));
}
