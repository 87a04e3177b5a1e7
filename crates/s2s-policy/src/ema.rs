//! An exponential moving average of a model's weights while it trains (`TrainConfig::ema_decay`).
//!
//! After each optimiser step the average moves towards the new weights, a <- d a + (1 - d) w,
//! with d = min(decay, (1 + n) / (10 + n)) after n earlier updates: the first steps, whose
//! weights are far from any useful model, are soon forgotten (the warm-up of TensorFlow's
//! `ExponentialMovingAverage` with `num_updates`). A checkpoint trained with an average holds it
//! in place of the last step's weights: a readout over about the last 1 / (1 - decay) steps,
//! less dependent on where the last few batches left the weights. Diffusion Policy evaluates its
//! average the same way. Only float parameters are averaged; buffers (batch norm's running
//! statistics) are the last step's.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::tensor::Tensor;

/// The running average of a model's float parameters, each flattened, by parameter id.
pub(crate) struct WeightAverage {
    decay: f32,
    updates: u64,
    values: HashMap<ParamId, Tensor<1>>,
}

impl WeightAverage {
    /// `None` for a decay of 0 (no average: the checkpoint is the last step's weights).
    pub(crate) fn new(decay: f32) -> Option<WeightAverage> {
        (decay > 0.0).then(|| WeightAverage { decay, updates: 0, values: HashMap::new() })
    }

    /// The weight of the old average in the next update.
    fn next_decay(&self) -> f32 {
        let n = self.updates as f32;
        self.decay.min((1.0 + n) / (10.0 + n))
    }

    /// Moves the average towards `model`'s parameters (read from a copy outside any autodiff
    /// graph, so the average records none).
    pub(crate) fn update<M: Module>(&mut self, model: &M) {
        struct Update<'a> {
            values: &'a mut HashMap<ParamId, Tensor<1>>,
            decay: f32,
        }
        impl ModuleVisitor for Update<'_> {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let value = param.val();
                let len = value.dims().iter().product::<usize>();
                let value = value.reshape([len]);
                let average = match self.values.remove(&param.id) {
                    Some(old) => old.mul_scalar(self.decay) + value.mul_scalar(1.0 - self.decay),
                    None => value,
                };
                self.values.insert(param.id, average);
            }
        }
        let decay = self.next_decay();
        model.valid().visit(&mut Update { values: &mut self.values, decay });
        self.updates += 1;
    }

    /// `model` with the average in place of each averaged parameter.
    pub(crate) fn apply<M: Module>(&self, model: M) -> M {
        struct Apply<'a> {
            values: &'a HashMap<ParamId, Tensor<1>>,
        }
        impl ModuleMapper for Apply<'_> {
            fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
                match self.values.get(&param.id) {
                    Some(average) => param.map(|value| average.clone().reshape(value.dims())),
                    None => param,
                }
            }
        }
        model.map(&mut Apply { values: &self.values })
    }
}

#[cfg(test)]
mod tests {
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::TensorData;

    use super::*;

    fn weights(linear: &Linear) -> Vec<f32> {
        linear.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    fn with_weights(linear: Linear, value: f32) -> Linear {
        let (d_in, d_out) = (linear.weight.dims()[0], linear.weight.dims()[1]);
        let device = linear.weight.device();
        let mut linear = linear;
        linear.weight = linear.weight.map(|_| Tensor::<2>::from_data(TensorData::new(vec![value; d_in * d_out], [d_in, d_out]), &device));
        linear
    }

    #[test]
    fn the_average_follows_the_warm_up_and_the_decay() {
        let device = crate::train::device();
        let linear = with_weights(LinearConfig::new(3, 2).with_bias(false).init(&device), 0.0);
        assert!(WeightAverage::new(0.0).is_none(), "decay 0 keeps no average");
        let mut average = WeightAverage::new(0.5).unwrap();
        // The first update takes the weights as they are.
        average.update(&linear);
        assert_eq!(weights(&average.apply(linear.clone())), vec![0.0; 6]);
        // The second: d = min(0.5, 2 / 11) = 2 / 11, towards 1.
        let linear = with_weights(linear, 1.0);
        average.update(&linear);
        let expected = 1.0 - 2.0 / 11.0;
        for value in weights(&average.apply(linear.clone())) {
            assert!((value - expected).abs() < 1e-6, "{value} against {expected}");
        }
        // Once the warm-up passes the cap (n >= 8), d = 0.5.
        for _ in 0..8 {
            average.update(&linear);
        }
        assert_eq!(average.next_decay(), 0.5);
        let before = weights(&average.apply(linear.clone()))[0];
        let linear = with_weights(linear, 3.0);
        average.update(&linear);
        let after = weights(&average.apply(linear.clone()))[0];
        assert!((after - (0.5 * before + 0.5 * 3.0)).abs() < 1e-6, "{after}");
        // Shapes survive the flattening.
        assert_eq!(average.apply(linear).weight.dims(), [3, 2]);
    }
}
