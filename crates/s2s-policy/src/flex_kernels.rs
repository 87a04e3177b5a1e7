//! An inference kernel for the Flex build that gives burn-flex 0.22.1's own results bit for bit
//! with less work: [`max_pool2d`], burn-flex's max pool (the same windows, the same order, the
//! same tie and NaN rules) without its index tensor and per-output window arithmetic, 0.26-0.58
//! of its time (`s2s-bench ops`, BENCHMARKS.md "The stem's max pool as a kernel of its own").
//!
//! Used at inference only (`model.rs`): training keeps burn's autodiff op, which needs the
//! indices for its backward. The unit test compares it with burn's op bit for bit.

use burn::prelude::*;
use rayon::prelude::*;

/// Output side of a pool window (no dilation, floor mode, symmetric padding); 0 where the
/// padded input is shorter than the window, as burn-flex's `pool_output_size`.
fn output_side(input: usize, kernel: usize, stride: usize, padding: usize) -> usize {
    (input + 2 * padding).checked_sub(kernel).map_or(0, |span| span / stride + 1)
}

fn values(x: Tensor<4>) -> Vec<f32> {
    x.into_data().try_into_vec::<f32>().expect("an f32 tensor reads as f32 values")
}

/// Whether [`max_pool2d`] takes these arguments: an f32 input (burn's default float), windows
/// and strides of at least 1, and padding of at most half the window (PyTorch's rule; the
/// model's stem pool is 3x3, stride 2, padding 1). Elsewhere use burn's pool.
pub fn max_pool2d_takes(x: &Tensor<4>, kernel: [usize; 2], stride: [usize; 2], padding: [usize; 2]) -> bool {
    x.dtype() == burn::tensor::DType::F32 && (0..2).all(|axis| kernel[axis] >= 1 && stride[axis] >= 1 && 2 * padding[axis] <= kernel[axis])
}

/// Max pooling of `x` `[B, C, H, W]` (no dilation, floor mode, `padding` on both sides, which
/// no window reads: the maximum of the window's part inside the input), as burn-flex computes
/// it: the first value of each window in row order, then any later one that is larger or NaN.
/// Equal to burn's `max_pool2d` on Flex bit for bit. Panics unless [`max_pool2d_takes`] holds.
pub fn max_pool2d(x: Tensor<4>, kernel: [usize; 2], stride: [usize; 2], padding: [usize; 2]) -> Tensor<4> {
    assert!(
        max_pool2d_takes(&x, kernel, stride, padding),
        "max_pool2d: an f32 input, windows and strides of at least 1 and padding of at most half the window"
    );
    let device = x.device();
    let [batch, channels, height, width] = x.dims();
    let out_h = output_side(height, kernel[0], stride[0], padding[0]);
    let out_w = output_side(width, kernel[1], stride[1], padding[1]);
    if batch * channels * out_h * out_w == 0 {
        return Tensor::<4>::empty([batch, channels, out_h, out_w], &device);
    }
    let x = values(x);
    // The valid window rows (columns) of each output row (column).
    let ranges = |out: usize, kernel: usize, stride: usize, padding: usize, input: usize| -> Vec<(usize, usize)> {
        (0..out)
            .map(|o| {
                let first = (o * stride).saturating_sub(padding).min(input);
                let last = (o * stride + kernel).saturating_sub(padding).min(input);
                (first, last.max(first))
            })
            .collect()
    };
    let rows = ranges(out_h, kernel[0], stride[0], padding[0], height);
    let cols = ranges(out_w, kernel[1], stride[1], padding[1], width);
    let mut output = vec![0.0f32; batch * channels * out_h * out_w];
    output.par_chunks_mut(out_h * out_w).zip(x.par_chunks(height * width)).for_each(|(out, plane)| {
        for (oy, &(y0, y1)) in rows.iter().enumerate() {
            for (ox, &(x0, x1)) in cols.iter().enumerate() {
                let mut best = f32::NEG_INFINITY;
                let mut first = true;
                for y in y0..y1 {
                    for &value in &plane[y * width + x0..y * width + x1] {
                        if first || value > best || value.is_nan() {
                            best = value;
                            first = false;
                        }
                    }
                }
                out[oy * out_w + ox] = best;
            }
        }
    });
    Tensor::<4>::from_data(TensorData::new(output, [batch, channels, out_h, out_w]), &device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::PaddingConfig2d;
    use burn::nn::pool::MaxPool2dConfig;
    use burn::tensor::Distribution;

    fn flex() -> bool {
        crate::train::backend_name() == "flex"
    }

    #[test]
    fn max_pool_is_burn_flexs_bit_for_bit() {
        let device = crate::train::device();
        device.seed(13);
        for shape in [[3, 16, 48, 48], [1, 2, 7, 9], [2, 3, 2, 2], [1, 1, 1, 1]] {
            let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &device);
            // Ties, negative zeros and a NaN, which burn-flex resolves in window order.
            let mut data = values(x);
            let len = data.len();
            for (i, value) in data.iter_mut().enumerate().step_by(5) {
                *value = if i % 2 == 0 { 0.0 } else { -0.0 };
            }
            if len > 40 {
                data[17] = f32::NAN;
                data[40] = -1e30;
            }
            let x = Tensor::<4>::from_data(TensorData::new(data, shape), &device);
            // The model's stem pool, and one whose axes differ in window, stride and padding.
            for (kernel, stride, padding) in [([3, 3], [2, 2], [1, 1]), ([3, 2], [1, 2], [1, 0])] {
                let pool = MaxPool2dConfig::new(kernel)
                    .with_strides(stride)
                    .with_padding(PaddingConfig2d::Explicit(padding[0], padding[1], padding[0], padding[1]))
                    .init();
                let ours = max_pool2d(x.clone(), kernel, stride, padding);
                let burns = pool.forward(x.clone());
                assert_eq!(ours.dims(), burns.dims(), "{shape:?} {kernel:?}/{stride:?} pad {padding:?}");
                let (ours, burns) = (values(ours), values(burns));
                let same = ours.iter().zip(&burns).all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
                // Elsewhere (LibTorch) a tie of 0.0 and -0.0 may resolve the other way.
                assert!(same || !flex(), "{shape:?}: not burn-flex's values bit for bit");
                assert!(ours.iter().zip(&burns).all(|(a, b)| a == b || (a.is_nan() && b.is_nan())), "{shape:?}: not burn's values");
                assert!(ours.iter().any(|v| v.is_nan()) == burns.iter().any(|v| v.is_nan()));
            }
        }
    }

    #[test]
    fn max_pool_refuses_what_it_does_not_take() {
        let x = Tensor::<4>::zeros([1, 1, 4, 4], &crate::train::device());
        assert!(max_pool2d_takes(&x, [3, 3], [2, 2], [1, 1]));
        assert!(!max_pool2d_takes(&x, [3, 3], [2, 2], [2, 1]), "padding over half the window");
        assert!(!max_pool2d_takes(&x, [0, 3], [2, 2], [0, 0]), "an empty window");
        assert!(!max_pool2d_takes(&x, [3, 3], [0, 2], [1, 1]), "a zero stride");
        // A window larger than the padded input: no outputs, as burn-flex gives.
        assert_eq!(max_pool2d(x, [3, 3], [1, 1], [0, 0]).dims(), [1, 1, 2, 2]);
        let small = Tensor::<4>::zeros([1, 1, 1, 1], &crate::train::device());
        assert_eq!(max_pool2d(small, [3, 3], [1, 1], [0, 0]).dims(), [1, 1, 0, 0]);
    }
}
