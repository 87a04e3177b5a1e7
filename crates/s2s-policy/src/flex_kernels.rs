//! An inference kernel for the Flex build that gives burn-flex 0.22.1's own results bit for bit
//! with less work: [`max_pool2d`], burn-flex's max pool (the same windows, the same order, the
//! same tie and NaN rules) without its index tensor and per-output window arithmetic, a third
//! of its time (`s2s-bench ops`, BENCHMARKS.md "The max pool at inference").
//!
//! Used at inference only (`model.rs`): training keeps burn's autodiff op, which needs the
//! indices for its backward. The unit test compares it with burn's op bit for bit.

use burn::prelude::*;
use rayon::prelude::*;

/// Output side of a pool window (no dilation, floor mode, symmetric padding).
fn output_side(input: usize, kernel: usize, stride: usize, padding: usize) -> Option<usize> {
    (input + 2 * padding).checked_sub(kernel).map(|span| span / stride + 1)
}

fn values(x: Tensor<4>) -> Vec<f32> {
    x.into_data().try_into_vec::<f32>().expect("an f32 tensor reads as f32 values")
}

/// Max pooling of `x` `[B, C, H, W]` (no dilation, floor mode, `padding` on both sides, which
/// no window reads: the maximum of the window's part inside the input), as burn-flex computes
/// it: the first value of each window in row order, then any later one that is larger or NaN.
/// Equal to burn's `max_pool2d` on Flex bit for bit.
pub fn max_pool2d(x: Tensor<4>, kernel: [usize; 2], stride: [usize; 2], padding: [usize; 2]) -> Tensor<4> {
    let device = x.device();
    let [batch, channels, height, width] = x.dims();
    let out_h = output_side(height, kernel[0], stride[0], padding[0]).expect("max_pool2d: window taller than the padded input");
    let out_w = output_side(width, kernel[1], stride[1], padding[1]).expect("max_pool2d: window wider than the padded input");
    let x = values(x);
    // The valid window rows (columns) of each output row (column).
    let ranges = |out: usize, kernel: usize, stride: usize, padding: usize, input: usize| -> Vec<(usize, usize)> {
        (0..out)
            .map(|o| {
                let first = (o * stride).saturating_sub(padding);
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
            let pool = MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init();
            let ours = values(max_pool2d(x.clone(), [3, 3], [2, 2], [1, 1]));
            let burns = values(pool.forward(x));
            assert_eq!(ours.len(), burns.len(), "{shape:?}");
            let same = ours.iter().zip(&burns).all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
            // Elsewhere (LibTorch) a tie of 0.0 and -0.0 may resolve the other way.
            assert!(same || !flex(), "{shape:?}: not burn-flex's values bit for bit");
            assert!(ours.iter().zip(&burns).all(|(a, b)| a == b || (a.is_nan() && b.is_nan())), "{shape:?}: not burn's values");
            assert!(ours.iter().any(|v| v.is_nan()) == burns.iter().any(|v| v.is_nan()));
        }
    }
}
