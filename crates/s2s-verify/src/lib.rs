//! seed2scale's verification layer: a [`Verifier`] scores a rollout 0-10 against a reference
//! seed episode of the same task; rollouts scoring at least gamma are admitted, and anything
//! unscored is never admitted (fail closed).
//!
//! Must not know about burn or MuJoCo: the oracle reads the outcome the simulator recorded in
//! the episode, exactly as a VLM would see only the episode.

pub mod calibration;
pub mod frames;
pub mod learned;
#[cfg(feature = "local-server")]
pub mod local_server;
pub mod parse;
pub mod reference;
pub mod vlm;

use std::path::Path;
use std::time::Instant;

use s2s_data::{Episode, TrajectoryMetrics};
use serde::{Deserialize, Serialize};

pub use learned::{LearnedModel, LearnedSettings, LearnedVerifier, Sight};
pub use vlm::{VlmConfig, VlmVerifier};

/// A scored judgement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// Quality 0-10.
    pub score: f32,
    pub success: bool,
    pub rationale: String,
    /// The verifier's raw answer (a VLM's text; the oracle's measured properties).
    pub raw_response: String,
    pub latency_secs: f64,
}

/// What a verifier says of one rollout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Judgement {
    Scored(Verdict),
    /// No score could be obtained; never admitted.
    Unscored {
        reason: String,
    },
}

impl Judgement {
    pub fn score(&self) -> Option<f32> {
        match self {
            Judgement::Scored(verdict) => Some(verdict.score),
            Judgement::Unscored { .. } => None,
        }
    }

    pub fn success(&self) -> Option<bool> {
        match self {
            Judgement::Scored(verdict) => Some(verdict.success),
            Judgement::Unscored { .. } => None,
        }
    }

    /// Admitted when scored at least `gamma`; unscored rollouts never are.
    pub fn admitted(&self, gamma: f32) -> bool {
        self.score().is_some_and(|score| score >= gamma)
    }
}

/// Scores rollouts.
pub trait Verifier: Send + Sync {
    fn name(&self) -> &str;
    /// Judges `rollout` given a successful `reference` seed episode of the same task.
    fn verify(&self, rollout: &Episode, reference: &Episode) -> Judgement;
    /// Judges many (rollout, reference) pairs; verdicts in the same order. Verifiers that wait
    /// on a server overlap the requests.
    fn verify_batch(&self, items: &[(&Episode, &Episode)]) -> Vec<Judgement> {
        items.iter().map(|(rollout, reference)| self.verify(rollout, reference)).collect()
    }
    /// Whether episodes must carry their camera images (read with their videos).
    fn needs_images(&self) -> bool {
        false
    }
}

/// The built-in verifier kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VerifierKind {
    /// The simulator's success predicate plus a graded quality score (the default).
    Oracle,
    /// Every success scores 10, every failure 0 (the paper's SuperTiny-minus ablation).
    SuccessOnly,
    /// Every rollout scores 10 (admit all, failures included).
    None,
    /// A vision-language model over OpenAI-compatible HTTP (see [`vlm`]).
    Vlm,
    /// The oracle with seeded false positives and false negatives ([`NoisyOracleConfig`]): how
    /// much the loop suffers from a verifier that errs.
    NoisyOracle,
    /// A classifier of the camera frames alone, trained on the seeds' videos and optional
    /// labelled rollouts (see [`learned`]).
    Learned,
}

impl VerifierKind {
    pub fn parse(text: &str) -> Option<VerifierKind> {
        match text {
            "oracle" => Some(VerifierKind::Oracle),
            "success-only" => Some(VerifierKind::SuccessOnly),
            "none" => Some(VerifierKind::None),
            "vlm" => Some(VerifierKind::Vlm),
            "noisy-oracle" => Some(VerifierKind::NoisyOracle),
            "learned" => Some(VerifierKind::Learned),
            _ => None,
        }
    }

    /// The names [`VerifierKind::parse`] accepts, for messages.
    pub const NAMES: &'static str = "oracle, success-only, none, vlm, noisy-oracle, learned";

    pub fn as_str(self) -> &'static str {
        match self {
            VerifierKind::Oracle => "oracle",
            VerifierKind::SuccessOnly => "success-only",
            VerifierKind::None => "none",
            VerifierKind::Vlm => "vlm",
            VerifierKind::NoisyOracle => "noisy-oracle",
            VerifierKind::Learned => "learned",
        }
    }

    /// Whether the verifier sees only what a camera sees (no simulator outcome).
    pub fn sees_only_pixels(self) -> bool {
        matches!(self, VerifierKind::Vlm | VerifierKind::Learned)
    }

    /// Builds the verifier; `vlm` uses `vlm` (or the defaults) and keeps its answers in
    /// `cache_dir` when given; `noisy-oracle` uses `noisy` (or the defaults); the oracle and
    /// the noisy oracle grade with `oracle` (or the defaults); `learned` needs its trained
    /// `learned` model.
    pub fn build(
        self,
        vlm: Option<&VlmConfig>,
        noisy: Option<&NoisyOracleConfig>,
        oracle: Option<&OracleConfig>,
        cache_dir: Option<&Path>,
        learned: Option<&LearnedModel>,
    ) -> Result<Box<dyn Verifier>, String> {
        let oracle = OracleVerifier { config: oracle.cloned().unwrap_or_default() };
        oracle.config.validate()?;
        Ok(match self {
            VerifierKind::Oracle => Box::new(oracle),
            VerifierKind::SuccessOnly => Box::new(SuccessOnlyVerifier),
            VerifierKind::None => Box::new(AdmitAllVerifier),
            VerifierKind::Vlm => Box::new(VlmVerifier::new(vlm.cloned().unwrap_or_default(), cache_dir)?),
            VerifierKind::NoisyOracle => {
                let config = noisy.cloned().unwrap_or_default();
                config.validate()?;
                Box::new(NoisyOracleVerifier { config, oracle })
            }
            VerifierKind::Learned => {
                let model = learned.ok_or("the learned verifier needs a model trained from the task's seeds")?;
                Box::new(LearnedVerifier { model: model.clone(), as_stored: false })
            }
        })
    }
}

impl std::fmt::Display for VerifierKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

fn same_task(rollout: &Episode, reference: &Episode) -> Option<Judgement> {
    (rollout.instruction != reference.instruction).then(|| Judgement::Unscored {
        reason: format!("the reference episode is of another task ('{}', the rollout '{}')", reference.instruction, rollout.instruction),
    })
}

/// The simulator oracle. Success is the task predicate the simulator recorded (held at some step). A failure
/// scores 0. A success starts at 10 and loses, each capped:
///
/// - jerk: 2 per unit of (mean abs jerk / reference's - 1), at most 3;
/// - high-frequency power: 1 per unit of (HF ratio / reference's - 1), at most 2;
/// - time: 2 per unit of (steps to success / the reference's steps to success - 1), at most 2
///   (the reference's length when it has no recorded success step);
/// - table contacts by the arm: 0.2 per control step, at most 2;
/// - a drop on the way: 1;
/// - the object slid on the table before it was lifted ([`Episode::slide_before_lift_m`]):
///   [`OracleConfig::slide_penalty_per_mm`] (default 0: off; 0.5 measured) per mm beyond the
///   reference's slide plus [`OracleConfig::slide_tolerance_mm`] (2 mm), at most 6. A grasp
///   that closes off the object's centre shoves it before it lifts it; such a success is luck
///   the collector might learn to count on (docs/EXPERIMENTS.md, "A grasp that shoves the object"). A camera
///   sees the object move before it leaves the table, so a VLM could be asked the same;
/// - the gripper closed off the object's axis ([`Episode::grasp_offset_m`]):
///   [`OracleConfig::grasp_offset_penalty_per_mm`] (default 0: off) per mm beyond the
///   reference's offset plus [`OracleConfig::grasp_offset_tolerance_mm`] (3 mm), at most 6.
///   The oracle reads both positions from the simulator; a VLM would have to judge a few mm
///   from the wrist camera.
///
/// and never goes below 1, so every success outranks every failure.
#[derive(Debug, Clone, Default)]
pub struct OracleVerifier {
    pub config: OracleConfig,
}

/// `[oracle]`: the oracle's grading settings that are not fixed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct OracleConfig {
    /// Score lost per mm the object slides before the lift beyond the reference's slide plus
    /// `slide-tolerance-mm` (at most 6 in all). Default 0 (off): at 0.5 it admitted half as
    /// many successes and changed nothing measurable on the development grid (docs/EXPERIMENTS.md, "A grasp
    /// that shoves the object").
    #[serde(default = "default_slide_penalty_per_mm")]
    pub slide_penalty_per_mm: f64,
    /// How much further (mm) than the reference the object may slide at no cost. Default 2.
    #[serde(default = "default_slide_tolerance_mm")]
    pub slide_tolerance_mm: f64,
    /// Score lost per mm the tool centre is off the object's axis when the gripper closes,
    /// beyond the reference's offset plus `grasp-offset-tolerance-mm` (at most 6 in all).
    /// Default 0 (off).
    #[serde(default)]
    pub grasp_offset_penalty_per_mm: f64,
    /// How much further (mm) off the axis than the reference a grasp may close at no cost.
    /// Default 3.
    #[serde(default = "default_grasp_offset_tolerance_mm")]
    pub grasp_offset_tolerance_mm: f64,
}

fn default_grasp_offset_tolerance_mm() -> f64 {
    3.0
}

fn default_slide_penalty_per_mm() -> f64 {
    0.0
}

fn default_slide_tolerance_mm() -> f64 {
    2.0
}

impl Default for OracleConfig {
    fn default() -> Self {
        OracleConfig {
            slide_penalty_per_mm: default_slide_penalty_per_mm(),
            slide_tolerance_mm: default_slide_tolerance_mm(),
            grasp_offset_penalty_per_mm: 0.0,
            grasp_offset_tolerance_mm: default_grasp_offset_tolerance_mm(),
        }
    }
}

impl OracleConfig {
    /// Grading as before the slide term existed (what a run saved before it resumes with,
    /// whatever the default).
    pub fn without_slide() -> Self {
        OracleConfig { slide_penalty_per_mm: 0.0, grasp_offset_penalty_per_mm: 0.0, ..OracleConfig::default() }
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(self.slide_penalty_per_mm.is_finite() && (0.0..=10.0).contains(&self.slide_penalty_per_mm)) {
            return Err(format!("oracle.slide-penalty-per-mm must be within 0-10, got {}", self.slide_penalty_per_mm));
        }
        if !(self.slide_tolerance_mm.is_finite() && (0.0..=1000.0).contains(&self.slide_tolerance_mm)) {
            return Err(format!("oracle.slide-tolerance-mm must be within 0-1000, got {}", self.slide_tolerance_mm));
        }
        if !(self.grasp_offset_penalty_per_mm.is_finite() && (0.0..=10.0).contains(&self.grasp_offset_penalty_per_mm)) {
            return Err(format!("oracle.grasp-offset-penalty-per-mm must be within 0-10, got {}", self.grasp_offset_penalty_per_mm));
        }
        if !(self.grasp_offset_tolerance_mm.is_finite() && (0.0..=1000.0).contains(&self.grasp_offset_tolerance_mm)) {
            return Err(format!("oracle.grasp-offset-tolerance-mm must be within 0-1000, got {}", self.grasp_offset_tolerance_mm));
        }
        Ok(())
    }
}

impl OracleVerifier {
    fn score(&self, rollout: &Episode, reference: &Episode) -> Result<(f32, bool, String, String), String> {
        let outcome = rollout.outcome.as_ref().ok_or("the rollout has no recorded outcome (not from the simulator)")?;
        if !outcome.success {
            let rationale =
                if outcome.dropped { "failed: the object was dropped" } else { "failed: the object was never placed, released and at rest" };
            let raw = serde_json::json!({"success": false, "dropped": outcome.dropped, "final_object_pos_m": outcome.final_object_pos_m}).to_string();
            return Ok((0.0, false, rationale.into(), raw));
        }
        let metrics = TrajectoryMetrics::of(&rollout.actions());
        let reference_metrics = TrajectoryMetrics::of(&reference.actions());
        let ratio = |value: f64, reference: f64| if reference > 1e-12 { value / reference } else { 1.0 };
        let jerk_ratio = ratio(metrics.mean_abs_jerk, reference_metrics.mean_abs_jerk);
        let hf_ratio = ratio(metrics.hf_power_ratio, reference_metrics.hf_power_ratio);
        let steps_to_success = f64::from(outcome.success_step.unwrap_or(rollout.len() as u32));
        let reference_steps = reference.outcome.as_ref().and_then(|o| o.success_step).map_or(reference.len(), |s| s as usize);
        let time_ratio = steps_to_success / reference_steps.max(1) as f64;
        let slide_mm = rollout.slide_before_lift_m().map(|m| m * 1000.0);
        let reference_slide_mm = reference.slide_before_lift_m().map_or(0.0, |m| m * 1000.0);
        let OracleConfig { slide_penalty_per_mm, slide_tolerance_mm, grasp_offset_penalty_per_mm, grasp_offset_tolerance_mm } = self.config;
        let beyond = |per_mm: f64, mm: Option<f64>, reference_mm: f64, tolerance_mm: f64| {
            mm.map_or(0.0, |mm| (per_mm * (mm - reference_mm - tolerance_mm)).clamp(0.0, 6.0))
        };
        let slide_penalty = beyond(slide_penalty_per_mm, slide_mm, reference_slide_mm, slide_tolerance_mm);
        let offset_mm = rollout.grasp_offset_m().map(|m| m * 1000.0);
        let reference_offset_mm = reference.grasp_offset_m().map_or(0.0, |m| m * 1000.0);
        let offset_penalty = beyond(grasp_offset_penalty_per_mm, offset_mm, reference_offset_mm, grasp_offset_tolerance_mm);
        let penalties = [
            ("jerk", (2.0 * (jerk_ratio - 1.0)).clamp(0.0, 3.0)),
            ("high-frequency power", (hf_ratio - 1.0).clamp(0.0, 2.0)),
            ("time", (2.0 * (time_ratio - 1.0)).clamp(0.0, 2.0)),
            ("table contacts", (0.2 * f64::from(outcome.table_contact_steps)).min(2.0)),
            ("drop", if outcome.dropped { 1.0 } else { 0.0 }),
            ("slide before the lift", slide_penalty),
            ("grasp off the axis", offset_penalty),
        ];
        let score = (10.0 - penalties.iter().map(|(_, p)| p).sum::<f64>()).max(1.0);
        let notes: Vec<String> = penalties.iter().filter(|(_, p)| *p > 0.0).map(|(name, p)| format!("{name} -{p:.1}")).collect();
        let rationale =
            if notes.is_empty() { "success, as smooth and fast as the reference".to_string() } else { format!("success; {}", notes.join(", ")) };
        let raw = serde_json::json!({
            "success": true, "jerk_ratio": jerk_ratio, "hf_ratio": hf_ratio, "time_ratio": time_ratio,
            "table_contact_steps": outcome.table_contact_steps, "dropped": outcome.dropped, "slide_before_lift_mm": slide_mm,
            "grasp_offset_mm": offset_mm,
        })
        .to_string();
        Ok((score as f32, true, rationale, raw))
    }
}

impl Verifier for OracleVerifier {
    fn name(&self) -> &str {
        "oracle"
    }

    fn verify(&self, rollout: &Episode, reference: &Episode) -> Judgement {
        if let Some(unscored) = same_task(rollout, reference) {
            return unscored;
        }
        let started = Instant::now();
        match self.score(rollout, reference) {
            Ok((score, success, rationale, raw_response)) => {
                Judgement::Scored(Verdict { score, success, rationale, raw_response, latency_secs: started.elapsed().as_secs_f64() })
            }
            Err(reason) => Judgement::Unscored { reason },
        }
    }
}

/// `[noisy-oracle]`: the error rates of [`NoisyOracleVerifier`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct NoisyOracleConfig {
    /// The chance that a failure is scored 10 (admitted at any gamma). Default 0.1.
    #[serde(default = "default_false_positive_rate")]
    pub false_positive_rate: f64,
    /// The chance that a success is scored 0 (rejected). Default 0.
    #[serde(default)]
    pub false_negative_rate: f64,
    /// Which rollouts are flipped derives from this and the rollout's iteration, index and
    /// instruction, so a rerun (or a resume) flips the same ones. Default 0.
    #[serde(default)]
    pub seed: u64,
}

fn default_false_positive_rate() -> f64 {
    0.1
}

impl Default for NoisyOracleConfig {
    fn default() -> Self {
        NoisyOracleConfig { false_positive_rate: default_false_positive_rate(), false_negative_rate: 0.0, seed: 0 }
    }
}

impl NoisyOracleConfig {
    /// Both rates within 0-1, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        for (key, rate) in [("false-positive-rate", self.false_positive_rate), ("false-negative-rate", self.false_negative_rate)] {
            if !(0.0..=1.0).contains(&rate) {
                return Err(format!("noisy-oracle.{key} must be within 0-1, got {rate}"));
            }
        }
        Ok(())
    }
}

/// The oracle read through a noisy channel. Each rollout draws one number in [0, 1) from its
/// own seed ([`NoisyOracleConfig::seed`], its iteration, index and instruction): a failure below
/// the false-positive rate scores 10, a success below the false-negative rate scores 0, and
/// every other verdict is the oracle's. The verdict's `success` is what this verifier claims;
/// the run's precision and recall read the simulator's outcome.
pub struct NoisyOracleVerifier {
    pub config: NoisyOracleConfig,
    /// The oracle whose verdicts are flipped.
    pub oracle: OracleVerifier,
}

impl NoisyOracleVerifier {
    /// The rollout's draw in [0, 1).
    fn draw(&self, rollout: &Episode) -> f64 {
        let p = &rollout.provenance;
        let instruction = rollout.instruction.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
        let iteration = p.iteration.map_or(u64::MAX, u64::from);
        s2s_data::Rng::new(s2s_data::Rng::derive(&[self.config.seed, 0x0015_E0AC, iteration, p.rollout_index, instruction])).uniform()
    }
}

impl Verifier for NoisyOracleVerifier {
    fn name(&self) -> &str {
        "noisy-oracle"
    }

    fn verify(&self, rollout: &Episode, reference: &Episode) -> Judgement {
        let judgement = self.oracle.verify(rollout, reference);
        let Judgement::Scored(verdict) = &judgement else { return judgement };
        let u = self.draw(rollout);
        let flipped = |score: f32, success: bool, what: &str| {
            Judgement::Scored(Verdict {
                score,
                success,
                rationale: format!("noisy oracle: {what} (the oracle said: {})", verdict.rationale),
                raw_response: verdict.raw_response.clone(),
                latency_secs: verdict.latency_secs,
            })
        };
        if !verdict.success && u < self.config.false_positive_rate {
            flipped(10.0, true, "a failure passed (false positive)")
        } else if verdict.success && u < self.config.false_negative_rate {
            flipped(0.0, false, "a success rejected (false negative)")
        } else {
            judgement
        }
    }
}

/// See [`VerifierKind::SuccessOnly`].
pub struct SuccessOnlyVerifier;

impl Verifier for SuccessOnlyVerifier {
    fn name(&self) -> &str {
        "success-only"
    }

    fn verify(&self, rollout: &Episode, reference: &Episode) -> Judgement {
        if let Some(unscored) = same_task(rollout, reference) {
            return unscored;
        }
        match &rollout.outcome {
            Some(outcome) => Judgement::Scored(Verdict {
                score: if outcome.success { 10.0 } else { 0.0 },
                success: outcome.success,
                rationale: if outcome.success { "success".into() } else { "failure".into() },
                raw_response: serde_json::json!({"success": outcome.success}).to_string(),
                latency_secs: 0.0,
            }),
            None => Judgement::Unscored { reason: "the rollout has no recorded outcome".into() },
        }
    }
}

/// See [`VerifierKind::None`].
pub struct AdmitAllVerifier;

impl Verifier for AdmitAllVerifier {
    fn name(&self) -> &str {
        "none"
    }

    fn verify(&self, rollout: &Episode, _reference: &Episode) -> Judgement {
        let success = rollout.success().unwrap_or(false);
        Judgement::Scored(Verdict { score: 10.0, success, rationale: "admit all".into(), raw_response: String::new(), latency_secs: 0.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use s2s_data::{Frame, Origin, Outcome, Provenance};

    fn episode(instruction: &str, success: Option<bool>, wiggle: f32, len: usize) -> Episode {
        Episode {
            task: "t".into(),
            instruction: instruction.into(),
            fps: 15,
            cameras: vec![],
            frames: (0..len)
                .map(|t| {
                    let x = t as f32 / len as f32;
                    let noise = if t % 2 == 0 { wiggle } else { -wiggle };
                    Frame {
                        images: vec![],
                        state: vec![x],
                        environment_state: Vec::new(),
                        action: vec![x * x + noise],
                        timestamp_secs: t as f32 / 15.0,
                    }
                })
                .collect(),
            provenance: Provenance::unverified(Origin::Collector, Some(0), 0, [0.0, 0.0]),
            outcome: success.map(|success| Outcome {
                success,
                final_object_pos_m: [0.0; 3],
                target_pos_m: [0.0; 3],
                dropped: false,
                table_contact_steps: 0,
                success_step: success.then_some(len as u32 - 10),
            }),
        }
    }

    #[test]
    fn oracle_matches_the_predicate_and_grades_successes() {
        let reference = episode("place", Some(true), 0.0, 100);
        let oracle = OracleVerifier::default();
        let smooth = oracle.verify(&episode("place", Some(true), 0.0, 100), &reference);
        let jittery = oracle.verify(&episode("place", Some(true), 0.01, 100), &reference);
        let slow = oracle.verify(&episode("place", Some(true), 0.0, 200), &reference);
        let failed = oracle.verify(&episode("place", Some(false), 0.0, 100), &reference);
        assert_eq!(smooth.success(), Some(true));
        assert_eq!(failed.success(), Some(false));
        assert_eq!(failed.score(), Some(0.0));
        assert!(smooth.score().unwrap() > 9.5, "{smooth:?}");
        assert!(jittery.score().unwrap() < smooth.score().unwrap());
        assert!(slow.score().unwrap() < smooth.score().unwrap());
        assert!(jittery.score().unwrap() >= 1.0);
        assert!(smooth.admitted(8.0) && !failed.admitted(0.5));
    }

    /// `episode` whose object (first three values of each frame's environment state) slides
    /// `slide_mm` along x during the first half, then rises 5 cm.
    fn sliding(slide_mm: f32) -> Episode {
        let mut e = episode("place", Some(true), 0.0, 100);
        for (t, frame) in e.frames.iter_mut().enumerate() {
            let s = (t as f32 / 50.0).min(1.0);
            let z = if t > 50 { 0.02 + 0.05 * (t - 50) as f32 / 50.0 } else { 0.02 };
            frame.environment_state = vec![0.3 + s * slide_mm / 1000.0, 0.1, z];
        }
        e
    }

    #[test]
    fn a_success_that_shoves_the_object_before_lifting_it_is_graded_down() {
        let reference = sliding(1.0);
        assert!((reference.slide_before_lift_m().unwrap() - 0.001).abs() < 1e-6);
        let oracle = OracleVerifier { config: OracleConfig { slide_penalty_per_mm: 0.5, ..OracleConfig::default() } };
        let clean = oracle.verify(&sliding(2.5), &reference);
        let shoved = oracle.verify(&sliding(10.0), &reference);
        let pushed_far = oracle.verify(&sliding(20.0), &reference);
        // Within the tolerance: nothing lost; beyond it, 0.5 per mm.
        assert!(clean.score().unwrap() > 9.5, "{clean:?}");
        assert!((clean.score().unwrap() - shoved.score().unwrap() - 3.5).abs() < 0.05, "{clean:?} {shoved:?}");
        assert!(!pushed_far.admitted(6.0) && pushed_far.success() == Some(true), "{pushed_far:?}");
        let Judgement::Scored(verdict) = &shoved else { panic!("{shoved:?}") };
        assert!(verdict.rationale.contains("slide before the lift"), "{}", verdict.rationale);
        // Without the object's position (a dataset without environment state): no such term.
        let unseen = oracle.verify(&episode("place", Some(true), 0.0, 100), &reference);
        assert_eq!(unseen.score(), clean.score());
        // The default grades as before the term existed.
        assert_eq!(OracleConfig::default(), OracleConfig::without_slide());
        assert_eq!(OracleVerifier::default().verify(&sliding(20.0), &reference).score(), clean.score());
    }

    /// `episode` whose gripper command (the action's last value) closes at step 40, the tool
    /// centre (environment state 7..10) then `offset_mm` beside the object along y.
    fn grasping(offset_mm: f32) -> Episode {
        let mut e = episode("place", Some(true), 0.0, 100);
        for (t, frame) in e.frames.iter_mut().enumerate() {
            *frame.action.last_mut().unwrap() = if t < 40 { 0.08 } else { 0.0 };
            let mut state = vec![0.0; 17];
            state[..3].copy_from_slice(&[0.3, 0.1, 0.02]);
            state[7..10].copy_from_slice(&[0.3, 0.1 + if t == 40 { offset_mm / 1000.0 } else { 0.05 }, 0.02]);
            frame.environment_state = state;
        }
        e
    }

    #[test]
    fn a_success_that_closes_off_the_object_axis_is_graded_down_when_asked() {
        let reference = grasping(0.5);
        assert!((reference.grasp_offset_m().unwrap() - 0.0005).abs() < 1e-6);
        assert_eq!(episode("place", Some(true), 0.0, 100).grasp_offset_m(), None);
        let oracle = OracleVerifier { config: OracleConfig { grasp_offset_penalty_per_mm: 1.0, ..OracleConfig::default() } };
        let centred = oracle.verify(&grasping(3.0), &reference);
        let off = oracle.verify(&grasping(8.5), &reference);
        // Within reference + 3 mm: nothing lost; beyond it 1 per mm (8.5 - 0.5 - 3 = 5).
        assert!((centred.score().unwrap() - off.score().unwrap() - 5.0).abs() < 0.05, "{centred:?} {off:?}");
        let Judgement::Scored(verdict) = &off else { panic!("{off:?}") };
        assert!(verdict.rationale.contains("grasp off the axis"), "{}", verdict.rationale);
        assert!(verdict.raw_response.contains("grasp_offset_mm"), "{}", verdict.raw_response);
        // Off by default.
        assert_eq!(OracleVerifier::default().verify(&grasping(20.0), &reference).score(), centred.score());
        let bad = OracleConfig { grasp_offset_penalty_per_mm: f64::NAN, ..OracleConfig::default() };
        assert!(bad.validate().unwrap_err().contains("oracle.grasp-offset-penalty-per-mm"));
    }

    #[test]
    fn unscored_is_never_admitted() {
        let reference = episode("place", Some(true), 0.0, 50);
        let other_task = OracleVerifier::default().verify(&episode("stack", Some(true), 0.0, 50), &reference);
        assert!(matches!(other_task, Judgement::Unscored { .. }));
        assert!(!other_task.admitted(0.0));
        let no_outcome = SuccessOnlyVerifier.verify(&episode("place", None, 0.0, 50), &reference);
        assert!(matches!(no_outcome, Judgement::Unscored { .. }));
        assert!(!no_outcome.admitted(0.0));
        assert!(AdmitAllVerifier.verify(&episode("place", Some(false), 0.0, 50), &reference).admitted(10.0));
    }

    #[test]
    fn the_noisy_oracle_flips_the_asked_fractions_the_same_way_every_time() {
        let reference = episode("place", Some(true), 0.0, 60);
        let config = NoisyOracleConfig { false_positive_rate: 0.3, false_negative_rate: 0.1, seed: 4 };
        let verifier = VerifierKind::NoisyOracle.build(None, Some(&config), None, None, None).unwrap();
        let n = 2000u64;
        let (mut passed_failures, mut rejected_successes) = (0, 0);
        for index in 0..n {
            for success in [false, true] {
                let mut rollout = episode("place", Some(success), 0.0, 60);
                rollout.provenance.rollout_index = index;
                let judgement = verifier.verify(&rollout, &reference);
                // The same rollout gets the same verdict (a resumed run flips the same ones).
                let again = verifier.verify(&rollout, &reference);
                assert_eq!((judgement.score(), judgement.success()), (again.score(), again.success()));
                match (success, judgement.admitted(6.0)) {
                    (false, true) => {
                        passed_failures += 1;
                        assert_eq!(judgement.score(), Some(10.0));
                        let Judgement::Scored(verdict) = &judgement else { unreachable!() };
                        assert!(verdict.rationale.contains("false positive"), "{verdict:?}");
                    }
                    (true, false) => {
                        rejected_successes += 1;
                        assert_eq!(judgement.score(), Some(0.0));
                    }
                    _ => {}
                }
            }
        }
        let (fp, fnr) = (f64::from(passed_failures) / n as f64, f64::from(rejected_successes) / n as f64);
        assert!((fp - 0.3).abs() < 0.035 && (fnr - 0.1).abs() < 0.025, "false positives {fp}, false negatives {fnr}");
        // At rates 0 it is the oracle; rates outside 0-1 are refused, naming the key.
        let exact = VerifierKind::NoisyOracle
            .build(None, Some(&NoisyOracleConfig { false_positive_rate: 0.0, false_negative_rate: 0.0, seed: 4 }), None, None, None)
            .unwrap();
        let rollout = episode("place", Some(false), 0.0, 60);
        let (noisy, plain) = (exact.verify(&rollout, &reference), OracleVerifier::default().verify(&rollout, &reference));
        assert_eq!((noisy.score(), noisy.success()), (plain.score(), plain.success()));
        let error =
            VerifierKind::NoisyOracle.build(None, Some(&NoisyOracleConfig { false_positive_rate: 1.5, ..config }), None, None, None).err().unwrap();
        assert!(error.contains("noisy-oracle.false-positive-rate"), "{error}");
    }
}
