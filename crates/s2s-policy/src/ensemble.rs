//! Exponential temporal ensembling over overlapping action chunks (the paper's equation 4):
//!
//! a_t = sum_k w_k A_{t-k}[k] / sum_k w_k,   w_k = exp(-lambda k),
//!
//! over every chunk A_s predicted at step s that still covers step t (t - s < K); k = t - s is
//! how many steps ago the chunk was predicted, so newer predictions weigh more. With a query
//! interval n > 1 a chunk is predicted every n steps and the overlaps are ensembled.
//!
//! With n > 1 a new chunk takes most of the weight at once (at n = 10 and lambda 0.1 about two
//! thirds), so the executed action jumps at every query: the collector's recorded trajectories
//! then carry a kink every n steps, and the loop trains on them. A fade-in of F steps scales a
//! chunk's weight by min(1, (k + 1) / F), so a new chunk takes over over F steps instead; F = 1
//! is the plain equation 4.

use std::collections::VecDeque;

/// Ensembles the chunks of one environment.
#[derive(Debug, Clone)]
pub struct TemporalEnsembler {
    chunk_len: usize,
    action_dim: usize,
    lambda: f64,
    /// Steps over which a new chunk's weight ramps up (1: at once, the paper's equation 4).
    fade_in: usize,
    /// (step the chunk was predicted at, its K x A actions row-major), oldest first.
    chunks: VecDeque<(u32, Vec<f32>)>,
}

impl TemporalEnsembler {
    pub fn new(chunk_len: usize, action_dim: usize, lambda: f64) -> Self {
        TemporalEnsembler { chunk_len, action_dim, lambda, fade_in: 1, chunks: VecDeque::new() }
    }

    /// Ramps each new chunk's weight up linearly over `steps` steps (0 and 1: no ramp).
    pub fn with_fade_in(mut self, steps: usize) -> Self {
        self.fade_in = steps.max(1);
        self
    }

    pub fn reset(&mut self) {
        self.chunks.clear();
    }

    /// Adds the chunk predicted at `step` (K x A values, row-major).
    pub fn add(&mut self, step: u32, chunk: Vec<f32>) {
        assert_eq!(chunk.len(), self.chunk_len * self.action_dim, "a chunk has K x A values");
        self.chunks.push_back((step, chunk));
    }

    /// The ensembled action for `step`, or `None` when no chunk covers it.
    pub fn action(&mut self, step: u32) -> Option<Vec<f32>> {
        // Chunks that ended before `step` can never contribute again.
        while self.chunks.front().is_some_and(|(start, _)| (step - start) as usize >= self.chunk_len) {
            self.chunks.pop_front();
        }
        let mut sum = vec![0.0f64; self.action_dim];
        let mut total_weight = 0.0;
        for (start, chunk) in &self.chunks {
            if *start > step {
                continue;
            }
            let age = (step - start) as usize;
            let ramp = ((age + 1) as f64 / self.fade_in as f64).min(1.0);
            let weight = ramp * (-self.lambda * age as f64).exp();
            let row = &chunk[age * self.action_dim..(age + 1) * self.action_dim];
            for (acc, &value) in sum.iter_mut().zip(row) {
                *acc += weight * f64::from(value);
            }
            total_weight += weight;
        }
        (total_weight > 0.0).then(|| sum.into_iter().map(|v| (v / total_weight) as f32).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_example() {
        // K = 3, one action dimension, lambda = ln 2 so the weights are 1, 1/2, 1/4 by age.
        let mut ensembler = TemporalEnsembler::new(3, 1, std::f64::consts::LN_2);
        ensembler.add(0, vec![10.0, 20.0, 30.0]);
        // Step 0: only chunk 0 (age 0): 10.
        assert!((ensembler.action(0).unwrap()[0] - 10.0).abs() < 1e-5);
        ensembler.add(1, vec![40.0, 50.0, 60.0]);
        // Step 1: chunk 1 age 0 (w 1) gives 40, chunk 0 age 1 (w 1/2) gives 20:
        // (40 + 10) / 1.5 = 33.333.
        assert!((ensembler.action(1).unwrap()[0] - 100.0 / 3.0).abs() < 1e-4);
        ensembler.add(2, vec![70.0, 80.0, 90.0]);
        // Step 2: 70 (w 1), 50 (w 1/2), 30 (w 1/4): (70 + 25 + 7.5) / 1.75 = 58.571.
        assert!((ensembler.action(2).unwrap()[0] - 102.5 / 1.75).abs() < 1e-4);
        // Step 3, no new chunk: chunk 0 expired; 80 (age 1, w 1/2) and 60 (age 2, w 1/4):
        // (40 + 15) / 0.75 = 73.333.
        assert!((ensembler.action(3).unwrap()[0] - 55.0 / 0.75).abs() < 1e-4);
    }

    #[test]
    fn query_every_n_steps_covers_the_gaps() {
        // K = 4, query every 2 steps, two action dimensions, lambda 0 (plain average).
        let mut ensembler = TemporalEnsembler::new(4, 2, 0.0);
        ensembler.add(0, vec![0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0]);
        assert_eq!(ensembler.action(1).unwrap(), vec![1.0, 1.0]);
        ensembler.add(2, vec![10.0, 10.0, 11.0, 11.0, 12.0, 12.0, 13.0, 13.0]);
        // Step 3: chunk 0 row 3 (3) and chunk 2 row 1 (11): mean 7.
        assert_eq!(ensembler.action(3).unwrap(), vec![7.0, 7.0]);
        // Step 6 is past both chunks' ends: nothing.
        assert!(ensembler.action(6).is_none());
    }

    #[test]
    fn a_fade_in_hands_over_to_a_new_chunk_gradually() {
        // K = 4, query every 2 steps, lambda 0, fade-in 2: a chunk weighs 1/2 at age 0, then 1.
        let mut ensembler = TemporalEnsembler::new(4, 1, 0.0).with_fade_in(2);
        ensembler.add(0, vec![0.0, 0.0, 0.0, 0.0]);
        // Alone, its weight does not matter.
        assert_eq!(ensembler.action(0).unwrap(), vec![0.0]);
        ensembler.add(2, vec![6.0, 6.0, 6.0, 6.0]);
        // Step 2: 0 (age 2, w 1) and 6 (age 0, w 1/2): 3 / 1.5 = 2, not the plain mean 3.
        assert!((ensembler.action(2).unwrap()[0] - 2.0).abs() < 1e-6);
        // Step 3: both at full weight: 3.
        assert!((ensembler.action(3).unwrap()[0] - 3.0).abs() < 1e-6);
        // Fade-in 1 is the plain equation: step 2 gives the plain mean.
        let mut plain = TemporalEnsembler::new(4, 1, 0.0).with_fade_in(1);
        plain.add(0, vec![0.0; 4]);
        plain.add(2, vec![6.0; 4]);
        assert!((plain.action(2).unwrap()[0] - 3.0).abs() < 1e-6);
    }

    #[test]
    fn a_fade_in_over_the_query_interval_shrinks_the_jump_at_each_query() {
        // A chunk every 10 steps, lambda 0.1 (the defaults), all of them 0 but the third, which
        // is 1: the largest step-to-step change of the executed action, with and without a
        // fade-in over the query interval.
        let largest_jump = |fade: usize| {
            let mut ensembler = TemporalEnsembler::new(30, 1, 0.1).with_fade_in(fade);
            let mut previous: Option<f32> = None;
            let mut largest = 0.0f32;
            for step in 0..60u32 {
                if step % 10 == 0 {
                    ensembler.add(step, vec![if step == 20 { 1.0 } else { 0.0 }; 30]);
                }
                let action = ensembler.action(step).unwrap()[0];
                if let Some(p) = previous {
                    largest = largest.max((action - p).abs());
                }
                previous = Some(action);
            }
            largest
        };
        let (plain, faded) = (largest_jump(1), largest_jump(10));
        // Plain: the new chunk takes 1 / (1 + e^-1 + e^-2) = 0.665 of the weight at once.
        assert!((plain - 0.665).abs() < 0.01, "the plain ensemble jumps by two thirds of the disagreement: {plain}");
        // Faded: a tenth of its weight at first, 0.166 of the mix, then more each step.
        assert!(faded < 0.3 * plain, "fading in over 10 steps: {faded} against {plain}");
    }
}
