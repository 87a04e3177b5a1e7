//! The collector as a simulator controller: one batched forward for every environment that
//! needs a new chunk, exponential temporal ensembling per environment.

use std::collections::BTreeMap;

use s2s_policy::{CollectorPolicy, PolicyInput, TemporalEnsembler};
use s2s_sim::{BatchController, Observation, SimError};

/// How the collector turns chunks into actions.
#[derive(Debug, Clone, Copy)]
pub struct EnsembleSettings {
    /// Predict a new chunk every this many steps (1: every step).
    pub query_every: u32,
    /// Decay of the ensembling weights exp(-lambda * age).
    pub lambda: f64,
}

impl Default for EnsembleSettings {
    fn default() -> Self {
        EnsembleSettings { query_every: 1, lambda: 0.1 }
    }
}

pub struct PolicyController<'a> {
    policy: &'a CollectorPolicy,
    instruction: String,
    settings: EnsembleSettings,
    ensemblers: BTreeMap<usize, TemporalEnsembler>,
    /// Forward passes run and environments they served (for latency reports).
    pub forwards: u64,
    pub queried_envs: u64,
}

impl<'a> PolicyController<'a> {
    pub fn new(policy: &'a CollectorPolicy, instruction: &str, settings: EnsembleSettings) -> Self {
        PolicyController { policy, instruction: instruction.to_string(), settings, ensemblers: BTreeMap::new(), forwards: 0, queried_envs: 0 }
    }
}

impl BatchController for PolicyController<'_> {
    fn begin(&mut self, env: usize, _first: &Observation, _seed: u64) {
        let config = self.policy.config();
        self.ensemblers.insert(env, TemporalEnsembler::new(config.chunk_len, config.action_dim, self.settings.lambda));
    }

    fn act(&mut self, batch: &[(usize, &Observation)]) -> Result<Vec<Option<Vec<f32>>>, SimError> {
        let query_every = self.settings.query_every.max(1);
        let due: Vec<&(usize, &Observation)> = batch.iter().filter(|(_, o)| o.step % query_every == 0).collect();
        if !due.is_empty() {
            let inputs: Vec<PolicyInput> = due
                .iter()
                .map(|(_, o)| PolicyInput { images: &o.images, state: &o.state, instruction: &self.instruction })
                .collect();
            let chunks = self.policy.predict(&inputs).map_err(|error| SimError::Controller(error.to_string()))?;
            self.forwards += 1;
            self.queried_envs += due.len() as u64;
            for ((env, observation), chunk) in due.iter().zip(chunks) {
                self.ensemblers.get_mut(env).expect("begun").add(observation.step, chunk);
            }
        }
        Ok(batch
            .iter()
            .map(|(env, observation)| self.ensemblers.get_mut(env).and_then(|ensembler| ensembler.action(observation.step)))
            .collect())
    }
}
