//! Data-parallel training steps on the CPU (`TrainConfig::parts = 2`; off by default).
//!
//! burn's Flex backend runs the small convolutions and element-wise ops of our presets mostly on
//! one core (about 130 % CPU while training; BENCHMARKS.md). With 2 parts a step splits its
//! batch in two, each run on its own fork of the model (the same weights, a graph of its own).
//! The calling thread runs the forward passes one after the other; as the first finishes, a
//! helper thread takes its backward pass, which overlaps the second forward. The calling thread
//! runs the last part's backward itself. The gradients are summed in the parts' order and the
//! optimiser steps once. Each part's loss is divided by the whole batch's count of valid values,
//! so the parts' losses and gradients add up to the batch's.
//!
//! Determinism: only forward passes draw random numbers (dropout, from the backend's one seeded
//! generator), and they all run on the calling thread, in order; batch norm's running
//! statistics are updated there too, once per part. Batch norm normalises each part with its
//! own statistics, as on several devices, so 2 parts train a (slightly) different model than 1.
//!
//! Measured on 2 cores (BENCHMARKS.md): +4-14 % samples/s for the cpu presets, 4 parts slower
//! than 1 (Flex's per-op cost grows as the batch shrinks). That is too little to change the
//! default and the models it trains.

use std::sync::mpsc::{Receiver, Sender, channel};

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// The sizes of `parts` parts of a batch of `batch_size` (the first part takes the remainder).
pub(crate) fn part_sizes(batch_size: usize, parts: usize) -> Vec<usize> {
    let parts = parts.clamp(1, batch_size.max(1));
    let base = batch_size / parts;
    (0..parts).map(|i| if i == 0 { batch_size - base * (parts - 1) } else { base }).collect()
}

type Job = Box<dyn FnOnce() -> (GradientsParams, Tensor<1>) + Send>;

/// The helper thread of a training run: it runs backward passes, in the order given.
pub(crate) struct Helper {
    jobs: Sender<Job>,
    results: Receiver<(GradientsParams, Tensor<1>)>,
}

impl Helper {
    fn start(&self, job: Job) {
        // A send fails only when the helper has panicked; `finish` reports it.
        let _ = self.jobs.send(job);
    }

    /// The gradients and loss of the oldest job not yet finished.
    fn finish(&self) -> (GradientsParams, Tensor<1>) {
        match self.results.recv() {
            Ok(result) => result,
            Err(_) => panic!("the training helper thread stopped (it panicked; its message is above)"),
        }
    }
}

/// Runs `body` with a helper thread when the batch is split, `None` when it is not.
pub(crate) fn with_helper<R>(batch_size: usize, parts: usize, body: impl FnOnce(Option<&Helper>) -> R) -> R {
    if part_sizes(batch_size, parts).len() < 2 {
        return body(None);
    }
    std::thread::scope(|scope| {
        let (job_tx, job_rx) = channel::<Job>();
        let (result_tx, result_rx) = channel();
        std::thread::Builder::new()
            .name("s2s-train-helper".into())
            .spawn_scoped(scope, move || {
                for job in job_rx {
                    if result_tx.send(job()).is_err() {
                        break;
                    }
                }
            })
            .expect("the operating system refused a thread");
        let helper = Helper { jobs: job_tx, results: result_rx };
        body(Some(&helper))
        // `helper` drops here: the job channel closes and the thread ends before the scope.
    })
}

/// The gradients (and loss, detached) of one training step over `parts`: `loss` of each part
/// on a fork of `model`, backward passes on `helper` where there is one (see the module docs).
pub(crate) fn step_gradients<M, P>(
    helper: Option<&Helper>,
    model: &M,
    parts: Vec<P>,
    device: &burn::tensor::Device,
    loss: impl Fn(&M, P) -> Tensor<1>,
) -> (GradientsParams, Tensor<1>)
where
    M: Module + 'static,
{
    let count = parts.len();
    let mut queued = 0;
    let mut own = None;
    for (index, part) in parts.into_iter().enumerate() {
        let replica = if count > 1 { model.clone().fork(device) } else { model.clone() };
        let part_loss = loss(&replica, part);
        match helper {
            Some(helper) if index + 1 < count => {
                helper.start(Box::new(move || (GradientsParams::from_grads(part_loss.backward(), &replica), part_loss.detach())));
                queued += 1;
            }
            _ => own = Some((GradientsParams::from_grads(part_loss.backward(), &replica), part_loss.detach())),
        }
    }
    let mut total: Option<(GradientsParams, Tensor<1>)> = None;
    let results = (0..queued).map(|_| helper.map(Helper::finish).expect("jobs were queued on a helper")).chain(own);
    for (grads, loss) in results {
        total = Some(match total {
            None => (grads, loss),
            Some((sum, sum_loss)) => (sum_gradients(model, sum, grads), sum_loss + loss),
        });
    }
    total.expect("a batch has at least one part")
}

/// `a + b`, per parameter of `model` (a parameter with a gradient in one only keeps it).
fn sum_gradients<M: Module>(model: &M, a: GradientsParams, b: GradientsParams) -> GradientsParams {
    struct Sum {
        a: GradientsParams,
        b: GradientsParams,
        out: GradientsParams,
    }
    impl ModuleVisitor for Sum {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let id = param.id;
            let sum = match (self.a.remove::<D>(id), self.b.remove::<D>(id)) {
                (Some(x), Some(y)) => Some(x + y),
                (Some(x), None) | (None, Some(x)) => Some(x),
                (None, None) => None,
            };
            if let Some(sum) = sum {
                self.out.register::<D>(id, sum);
            }
        }
    }
    let mut visitor = Sum { a, b, out: GradientsParams::new() };
    model.visit(&mut visitor);
    visitor.out
}

#[cfg(test)]
mod tests {
    use super::part_sizes;

    #[test]
    fn parts_cover_the_batch() {
        for batch in 1..40 {
            for parts in 1..4 {
                let sizes = part_sizes(batch, parts);
                assert_eq!(sizes.iter().sum::<usize>(), batch);
                assert_eq!(sizes.len(), parts.min(batch));
                assert!(sizes.iter().all(|&s| s >= 1));
            }
        }
    }
}
