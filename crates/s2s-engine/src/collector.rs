//! The collector as a simulator controller: one batched forward for every environment that
//! needs a new chunk, exponential temporal ensembling per environment.

use std::collections::BTreeMap;

use s2s_policy::{Policy, PolicyInput, TemporalEnsembler};
use s2s_sim::{BatchController, Observation, SimError};

/// How the collector turns chunks into actions.
#[derive(Debug, Clone, Copy)]
pub struct EnsembleSettings {
    /// Predict a new chunk every this many steps (1: every step).
    pub query_every: u32,
    /// Decay of the ensembling weights exp(-lambda * age).
    pub lambda: f64,
    /// Ramp each new chunk's weight up over the query interval instead of at once, so the
    /// executed action does not jump at each query (no effect at `query_every` 1).
    pub fade_in: bool,
}

impl EnsembleSettings {
    /// Rejects settings that would end episodes early or weigh chunks by nonsense, naming them.
    pub fn validate(&self, chunk_len: usize) -> Result<(), String> {
        if self.query_every == 0 || self.query_every as usize > chunk_len {
            return Err(format!(
                "query-every must be 1-{chunk_len} (the chunk length): a larger value runs out of actions, got {}",
                self.query_every
            ));
        }
        if !(self.lambda.is_finite() && (0.0..=10.0).contains(&self.lambda)) {
            return Err(format!("lambda must be a number within 0-10, got {}", self.lambda));
        }
        Ok(())
    }

    /// A new ensembler for one environment's chunks.
    pub fn ensembler(&self, chunk_len: usize, action_dim: usize) -> TemporalEnsembler {
        let fade = if self.fade_in { self.query_every as usize } else { 1 };
        TemporalEnsembler::new(chunk_len, action_dim, self.lambda).with_fade_in(fade)
    }
}

/// Query every 10 steps: on the development grid no worse than every step (53/240 against 43/240
/// over six collectors, docs/EXPERIMENTS.md "How often to query") at a tenth of the forwards, which are
/// most of a rollout step's time.
impl Default for EnsembleSettings {
    fn default() -> Self {
        EnsembleSettings { query_every: 10, lambda: 0.1, fade_in: false }
    }
}

/// Refuses a collector that does not fit `sim`'s cameras, state and action (before any
/// environment starts, so the message names the checkpoint and the task, not a failed step).
pub fn check_policy_fits(policy: &dyn Policy, sim: &s2s_sim::SimModel) -> Result<(), s2s_policy::PolicyError> {
    policy.check_compatible(&s2s_sim::CAMERAS, s2s_sim::STATE_DIM, s2s_sim::ACTION_DIM).map_err(|error| match error {
        s2s_policy::PolicyError::Checkpoint { path, message } => {
            s2s_policy::PolicyError::Checkpoint { path, message: format!("{message} ({})", sim.task.name()) }
        }
        other => other,
    })
}

/// Runs any policy over the pool: one batched forward for every environment that needs a new
/// chunk. A collector's chunks are ensembled (`settings`); a receding-horizon policy (the target
/// model) executes the first n actions of each chunk, then predicts again.
pub struct PolicyController<'a> {
    policy: &'a dyn Policy,
    instruction: String,
    settings: EnsembleSettings,
    ensemblers: BTreeMap<usize, TemporalEnsembler>,
    /// Receding horizon: per environment, the step its chunk was predicted at and the chunk.
    plans: BTreeMap<usize, (u32, Vec<f32>)>,
    /// Forward passes run and environments they served (for latency reports).
    pub forwards: u64,
    pub queried_envs: u64,
}

impl<'a> PolicyController<'a> {
    pub fn new(policy: &'a dyn Policy, instruction: &str, settings: EnsembleSettings) -> Self {
        PolicyController {
            policy,
            instruction: instruction.to_string(),
            settings,
            ensemblers: BTreeMap::new(),
            plans: BTreeMap::new(),
            forwards: 0,
            queried_envs: 0,
        }
    }
}

impl BatchController for PolicyController<'_> {
    fn begin(&mut self, env: usize, _first: &Observation, _seed: u64) {
        self.plans.remove(&env);
        self.ensemblers.insert(env, self.settings.ensembler(self.policy.chunk_len(), self.policy.action_dim()));
    }

    fn act(&mut self, batch: &[(usize, &Observation)]) -> Result<Vec<Option<Vec<f32>>>, SimError> {
        if let Some(execute) = self.policy.receding_horizon() {
            return self.act_receding(batch, execute.max(1) as u32);
        }
        let query_every = self.settings.query_every.max(1);
        let due: Vec<&(usize, &Observation)> = batch.iter().filter(|(_, o)| o.step % query_every == 0).collect();
        for ((env, observation), chunk) in due.iter().zip(self.predict_due(&due)?) {
            self.ensemblers.get_mut(env).expect("begun").add(observation.step, chunk);
        }
        Ok(batch.iter().map(|(env, observation)| self.ensemblers.get_mut(env).and_then(|ensembler| ensembler.action(observation.step))).collect())
    }
}

impl PolicyController<'_> {
    /// One batched forward for the environments that need a chunk (none: no forward).
    fn predict_due(&mut self, due: &[&(usize, &Observation)]) -> Result<Vec<Vec<f32>>, SimError> {
        if due.is_empty() {
            return Ok(Vec::new());
        }
        let inputs: Vec<PolicyInput> =
            due.iter().map(|(_, o)| PolicyInput { images: &o.images, state: &o.state, instruction: &self.instruction }).collect();
        let chunks = self.policy.predict(&inputs).map_err(|error| SimError::Controller(error.to_string()))?;
        self.forwards += 1;
        self.queried_envs += due.len() as u64;
        Ok(chunks)
    }

    fn act_receding(&mut self, batch: &[(usize, &Observation)], execute: u32) -> Result<Vec<Option<Vec<f32>>>, SimError> {
        let due: Vec<&(usize, &Observation)> =
            batch.iter().filter(|(env, o)| self.plans.get(env).is_none_or(|(start, _)| o.step >= start + execute)).collect();
        for ((env, observation), chunk) in due.iter().zip(self.predict_due(&due)?) {
            self.plans.insert(*env, (observation.step, chunk));
        }
        let action_dim = self.policy.action_dim();
        Ok(batch
            .iter()
            .map(|(env, observation)| {
                let (start, chunk) = self.plans.get(env)?;
                let offset = (observation.step - start) as usize * action_dim;
                chunk.get(offset..offset + action_dim).map(<[f32]>::to_vec)
            })
            .collect())
    }
}
