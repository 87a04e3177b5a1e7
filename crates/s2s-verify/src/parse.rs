//! Reading a score out of a VLM's answer. Models asked for JSON answer with plain JSON, JSON in
//! a Markdown fence, JSON after a `<think>` block, or prose ("I'd give it 7/10"). In that order
//! of trust: the first JSON object with a `score` wins; otherwise a number tied to the word
//! "score" or written as "N/10" / "N out of 10"; otherwise nothing.

/// A score read from an answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Parsed {
    pub score: f32,
    /// The model's success call; when it gave none, `score >= 5`.
    pub success: bool,
    pub reason: String,
    /// How the score was found: `json`, `fenced-json` or `prose`.
    pub form: &'static str,
}

/// Scores within this of the range are clamped into it (rounding in the model's output);
/// anything further out is rejected.
const RANGE_SLACK: f64 = 0.05;

/// Parses `answer`; `Err` carries why nothing usable was found.
pub fn parse_answer(answer: &str) -> Result<Parsed, String> {
    let text = strip_thinking(answer);
    let fenced = fenced_blocks(&text);
    let candidates = fenced.iter().map(|block| (block.as_str(), "fenced-json")).chain(std::iter::once((text.as_str(), "json")));
    for (candidate, form) in candidates {
        for object in json_objects(candidate) {
            if let Some(parsed) = from_json(&object, form)? {
                return Ok(parsed);
            }
        }
    }
    if let Some(score) = score_in_prose(&text) {
        let score = check_range(score)?;
        let reason: String = text.trim().chars().take(300).collect();
        return Ok(Parsed { score, success: score >= 5.0, reason, form: "prose" });
    }
    let shown: String = text.trim().chars().take(80).collect();
    Err(if shown.is_empty() { "the answer is empty".to_string() } else { format!("no score in the answer: '{shown}'") })
}

fn check_range(score: f64) -> Result<f32, String> {
    if !score.is_finite() || !(-RANGE_SLACK..=10.0 + RANGE_SLACK).contains(&score) {
        return Err(format!("score {score} is outside 0-10"));
    }
    Ok(score.clamp(0.0, 10.0) as f32)
}

/// Removes `<think>...</think>` blocks (reasoning models put their deliberation there).
fn strip_thinking(answer: &str) -> String {
    let mut out = String::new();
    let mut rest = answer;
    while let Some(start) = rest.find("<think>") {
        out.push_str(&rest[..start]);
        match rest[start..].find("</think>") {
            Some(end) => rest = &rest[start + end + "</think>".len()..],
            None => return out,
        }
    }
    out.push_str(rest);
    out
}

/// Bodies of ``` fences, in order.
fn fenced_blocks(text: &str) -> Vec<String> {
    let mut blocks = Vec::new();
    let mut parts = text.split("```");
    parts.next();
    while let Some(body) = parts.next() {
        // Drop the language tag on the fence's first line.
        let body = match body.find('\n') {
            Some(newline) if !body[..newline].contains('{') => &body[newline + 1..],
            _ => body,
        };
        blocks.push(body.to_string());
        parts.next();
    }
    blocks
}

/// At most this many `{` are tried as the start of an object that then fails to parse: each
/// try scans to its closing brace, so a garbled answer of nested braces would otherwise cost
/// time quadratic in its length (seconds for a 1 MB answer).
const MAX_FAILED_OBJECTS: usize = 32;

/// Every balanced `{...}` span of `text` that parses as a JSON object, outermost first.
fn json_objects(text: &str) -> Vec<serde_json::Map<String, serde_json::Value>> {
    let bytes = text.as_bytes();
    let mut objects = Vec::new();
    let mut start = 0;
    let mut failed = 0;
    while let Some(offset) = text[start..].find('{') {
        if failed >= MAX_FAILED_OBJECTS {
            break;
        }
        let open = start + offset;
        let mut depth = 0usize;
        let mut in_string = false;
        let mut escaped = false;
        let mut close = None;
        for (i, &byte) in bytes.iter().enumerate().skip(open) {
            if in_string {
                match byte {
                    _ if escaped => escaped = false,
                    b'\\' => escaped = true,
                    b'"' => in_string = false,
                    _ => {}
                }
                continue;
            }
            match byte {
                b'"' => in_string = true,
                b'{' => depth += 1,
                b'}' => {
                    depth -= 1;
                    if depth == 0 {
                        close = Some(i);
                        break;
                    }
                }
                _ => {}
            }
        }
        match close {
            Some(close) => {
                if let Ok(serde_json::Value::Object(map)) = serde_json::from_str(&text[open..=close]) {
                    objects.push(map);
                    start = close + 1;
                } else {
                    failed += 1;
                    start = open + 1;
                }
            }
            None => break,
        }
    }
    objects
}

/// `Ok(None)` when the object has no score key; `Err` when it has one that is unusable.
fn from_json(object: &serde_json::Map<String, serde_json::Value>, form: &'static str) -> Result<Option<Parsed>, String> {
    let Some(value) = ["score", "rating", "quality"].iter().find_map(|key| object.get(*key)) else { return Ok(None) };
    let score = match value {
        serde_json::Value::Number(number) => number.as_f64(),
        serde_json::Value::String(text) => text.trim().trim_end_matches("/10").trim().parse::<f64>().ok(),
        _ => None,
    }
    .ok_or_else(|| format!("the score {value} is not a number"))?;
    let score = check_range(score)?;
    let success = match object.get("success") {
        Some(serde_json::Value::Bool(flag)) => *flag,
        Some(serde_json::Value::String(text)) => matches!(text.trim().to_ascii_lowercase().as_str(), "true" | "yes" | "success" | "1"),
        Some(serde_json::Value::Number(number)) => number.as_f64().is_some_and(|n| n > 0.0),
        _ => score >= 5.0,
    };
    let reason = ["reason", "rationale", "explanation", "reasoning"]
        .iter()
        .find_map(|key| object.get(*key))
        .map(|value| value.as_str().map_or_else(|| value.to_string(), str::to_string))
        .unwrap_or_default();
    Ok(Some(Parsed { score, success, reason, form }))
}

/// A number after "score" (within a few words), or before "/10" or "out of 10".
fn score_in_prose(text: &str) -> Option<f64> {
    let lower = text.to_ascii_lowercase();
    let numbers = numbers_in(&lower);
    // "N/10", "N / 10", "N out of 10".
    for &(_, end, value) in &numbers {
        let after = lower[end..].trim_start();
        if after.starts_with("/10") || after.starts_with("/ 10") || after.starts_with("out of 10") {
            return Some(value);
        }
    }
    // "score: 7", "score of 7", "score is 7.5", "scored 6".
    let mut from = 0;
    while let Some(offset) = lower[from..].find("score") {
        let at = from + offset + "score".len();
        if let Some(&(start, _, value)) = numbers.iter().find(|(start, _, _)| *start >= at) {
            let between = &lower[at..start];
            if between.len() <= 12 && between.chars().all(|c| c.is_alphabetic() || c.is_whitespace() || ":=*-\"'".contains(c)) {
                return Some(value);
            }
        }
        from = at;
    }
    None
}

/// (start, end, value) of every decimal number in `text`.
fn numbers_in(text: &str) -> Vec<(usize, usize, f64)> {
    let bytes = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let negative = bytes[i] == b'-' && i + 1 < bytes.len() && bytes[i + 1].is_ascii_digit() && (i == 0 || !bytes[i - 1].is_ascii_alphanumeric());
        if bytes[i].is_ascii_digit() || negative {
            let start = i;
            i += 1;
            while i < bytes.len() && (bytes[i].is_ascii_digit() || (bytes[i] == b'.' && i + 1 < bytes.len() && bytes[i + 1].is_ascii_digit())) {
                i += 1;
            }
            // An exponent belongs to the number ("1e400" is not a 1).
            if i < bytes.len() && bytes[i] == b'e' {
                let digits = i + 1 + usize::from(matches!(bytes.get(i + 1), Some(b'+' | b'-')));
                if bytes.get(digits).is_some_and(u8::is_ascii_digit) {
                    i = digits;
                    while i < bytes.len() && bytes[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            if let Ok(value) = text[start..i].parse::<f64>() {
                out.push((start, i, value));
            }
        } else {
            i += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_fenced_thinking_and_prose_answers() {
        let plain = parse_answer(r#"{"score": 8, "success": true, "reason": "placed cleanly"}"#).unwrap();
        assert_eq!((plain.score, plain.success, plain.reason.as_str(), plain.form), (8.0, true, "placed cleanly", "json"));
        let fenced =
            parse_answer("Here you go:\n```json\n{\"score\": 3.5, \"success\": false, \"reason\": \"missed {the box}\"}\n```\nThanks").unwrap();
        assert_eq!((fenced.score, fenced.success, fenced.form), (3.5, false, "fenced-json"));
        assert_eq!(fenced.reason, "missed {the box}");
        let thinking = parse_answer("<think>maybe {\"score\": 1}?</think>{\"score\": \"9\", \"success\": \"yes\"}").unwrap();
        assert_eq!((thinking.score, thinking.success), (9.0, true));
        let prose = parse_answer("The robot grasps the cylinder and drops it in the box. I'd rate it 7/10.").unwrap();
        assert_eq!((prose.score, prose.success, prose.form), (7.0, true, "prose"));
        assert_eq!(parse_answer("Score: 2. The object was dropped.").unwrap().score, 2.0);
        assert_eq!(parse_answer("the score is 4.5 out of ten").unwrap().score, 4.5);
        assert_eq!(parse_answer("{\"score\": 10.02}").unwrap().score, 10.0);
    }

    #[test]
    fn garbage_missing_and_out_of_range_scores_are_errors() {
        assert!(parse_answer("I cannot see the video.").unwrap_err().contains("no score"));
        assert!(parse_answer("").unwrap_err().contains("empty"));
        assert!(parse_answer("{\"success\": true}").is_err());
        assert!(parse_answer("{\"score\": 15, \"success\": true}").unwrap_err().contains("outside 0-10"));
        assert!(parse_answer("{\"score\": -3}").unwrap_err().contains("outside 0-10"));
        assert!(parse_answer("{\"score\": \"high\"}").unwrap_err().contains("not a number"));
        assert!(parse_answer("It scores 42 out of 10").unwrap_err().contains("outside"));
        // A number too large for JSON is not read as its leading digit.
        assert!(parse_answer("{\"score\": 1e400}").unwrap_err().contains("outside 0-10"));
        assert_eq!(parse_answer("score: 7e-1").unwrap().score, 0.7);
    }

    #[test]
    fn nested_braces_are_given_up_on_after_a_bounded_number_of_tries() {
        // 20 000 nested braces: each '{' used to be scanned to its close (seconds of CPU for a
        // long answer); the search now gives up after a few and the prose score is found.
        let garbage = format!("{}{} score: 6", "{".repeat(20_000), "}".repeat(20_000));
        assert_eq!(parse_answer(&garbage).unwrap().score, 6.0);
        assert!(json_objects(&garbage).is_empty());
        // Objects after a few failed tries are still found.
        let answer = format!("{} {{\"score\": 8}}", "{oops} ".repeat(5));
        assert_eq!(parse_answer(&answer).unwrap().score, 8.0);
    }
}
