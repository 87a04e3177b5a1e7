//! SuperTiny (the paper's equations 1-3): ResNet image features projected by a 1x1 convolution,
//! instruction tokens from a frozen text encoder, a state MLP, all concatenated into a memory; a
//! transformer decoder over K learnable queries cross-attending to that memory; a linear head
//! giving a K x action-dim chunk.

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::transformer::{TransformerDecoder, TransformerDecoderConfig, TransformerDecoderInput};
use burn::nn::{BatchNorm, BatchNormConfig, GroupNorm, GroupNormConfig, Initializer, Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

/// Every size of the model; saved in checkpoints, so a checkpoint rebuilds its own model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SuperTinyConfig {
    /// The preset this came from (`paper`, `cpu`), for error messages.
    pub preset: String,
    /// Input images are square, this many pixels.
    pub image_size: usize,
    pub cameras: usize,
    /// One ResNet for all cameras (true) or one per camera.
    pub shared_backbone: bool,
    /// Stem convolution kernel and stride; ResNet-18: 7 and 2, followed by a 3x3/2 max pool.
    pub stem_kernel: usize,
    pub stem_stride: usize,
    pub stem_max_pool: bool,
    /// Channels of the stem and the four stages (ResNet-18: 64, 64, 128, 256, 512).
    pub widths: Vec<usize>,
    /// Basic blocks per stage (ResNet-18: 2, 2, 2, 2).
    pub blocks: Vec<usize>,
    /// The trunk's normalisation: `batch` (ResNet's own; a checkpoint written before the key
    /// existed has it) or `group` (about one group per 8 channels: no running statistics, so
    /// training and inference normalise alike).
    #[serde(default)]
    pub norm: NormKind,
    /// Spatial-softmax keypoints per camera (0: none, the default and what checkpoints written
    /// before the key have): a 1x1 convolution of the second-to-last stage's feature map gives
    /// this many heat maps, each softmax-normalised into the expected (x, y) of its peak, and
    /// the 2 x keypoints coordinates become one more memory token per camera.
    #[serde(default)]
    pub keypoints: usize,
    /// Two channels of pixel coordinates (x and y in [-1, 1]) appended to every image before the
    /// stem (CoordConv), so that the trunk's features can say where as well as what.
    #[serde(default)]
    pub coord_channels: bool,
    /// Whether the decoder sees the robot's state (true: the state MLP's token, as in ACT and
    /// every checkpoint written before the key existed). False feeds the state MLP zeros, so the
    /// state token is a constant and the policy acts from the images and the instruction alone
    /// (the parameters are the same either way).
    #[serde(default = "yes")]
    pub state_input: bool,
    pub d_model: usize,
    pub heads: usize,
    pub decoder_layers: usize,
    pub d_ff: usize,
    pub dropout: f64,
    /// K, the action chunk length.
    pub chunk_len: usize,
    pub state_dim: usize,
    pub action_dim: usize,
    /// Width of the text encoder's token embeddings.
    pub text_dim: usize,
    /// Instructions are padded or cut to this many tokens.
    pub max_text_tokens: usize,
}

impl SuperTinyConfig {
    /// The paper's SuperTiny: full ResNet-18 (shared across cameras), T5-small width text,
    /// a 2-layer d_model-256 decoder, K = 30: about 48M parameters with the frozen t5-small
    /// encoder, as in the paper's efficiency table.
    pub fn paper(cameras: usize, state_dim: usize, action_dim: usize) -> Self {
        SuperTinyConfig {
            preset: "paper".into(),
            image_size: 224,
            cameras,
            shared_backbone: true,
            stem_kernel: 7,
            stem_stride: 2,
            stem_max_pool: true,
            widths: vec![64, 64, 128, 256, 512],
            blocks: vec![2, 2, 2, 2],
            norm: NormKind::Batch,
            keypoints: 0,
            coord_channels: false,
            state_input: true,
            d_model: 256,
            heads: 8,
            decoder_layers: 2,
            d_ff: 1024,
            dropout: 0.1,
            chunk_len: 30,
            state_dim,
            action_dim,
            text_dim: 512,
            max_text_tokens: 24,
        }
    }

    /// Sized so that a training run on seeds plus a few hundred rollouts takes minutes on 2 CPU
    /// cores: 96x96 input with coordinate channels, a quarter-width one-block-per-stage ResNet
    /// with group norm, d_model 128. Both were chosen on the development grid, trained on 100
    /// expert demonstrations over three training seeds (docs/EXPERIMENTS.md, "The collector's ceiling"): the
    /// coordinate channels 53/120 against 21/120 without them, group norm 76/120 against 42/120
    /// with batch norm; in the loop, group norm holds its level where batch norm falls.
    pub fn cpu(cameras: usize, state_dim: usize, action_dim: usize) -> Self {
        SuperTinyConfig {
            preset: "cpu".into(),
            image_size: 96,
            coord_channels: true,
            norm: NormKind::Group,
            stem_kernel: 5,
            widths: vec![16, 16, 32, 64, 128],
            blocks: vec![1, 1, 1, 1],
            d_model: 128,
            heads: 4,
            d_ff: 256,
            ..Self::paper(cameras, state_dim, action_dim)
        }
    }

    pub fn preset(name: &str, cameras: usize, state_dim: usize, action_dim: usize) -> Option<Self> {
        Preset::parse(name).map(|preset| preset.config(cameras, state_dim, action_dim))
    }

    /// Rejects sizes that cannot build a model (a checkpoint.json may come from anyone), naming
    /// the key.
    pub fn validate(&self) -> Result<(), String> {
        let range = |name: &str, value: usize, low: usize, high: usize| {
            if (low..=high).contains(&value) { Ok(()) } else { Err(format!("{name} = {value} is not within {low}-{high}")) }
        };
        range("image-size", self.image_size, 16, 1024)?;
        range("cameras", self.cameras, 1, 16)?;
        range("stem-kernel", self.stem_kernel, 1, 15)?;
        range("stem-stride", self.stem_stride, 1, 8)?;
        range("d-model", self.d_model, 1, 4096)?;
        range("heads", self.heads, 1, 64)?;
        if !self.d_model.is_multiple_of(self.heads) {
            return Err(format!("heads = {} does not divide d-model = {}", self.heads, self.d_model));
        }
        range("decoder-layers", self.decoder_layers, 1, 64)?;
        range("d-ff", self.d_ff, 1, 65536)?;
        range("chunk-len", self.chunk_len, 1, 1000)?;
        range("state-dim", self.state_dim, 1, 4096)?;
        range("action-dim", self.action_dim, 1, 4096)?;
        range("text-dim", self.text_dim, 1, 4096)?;
        range("max-text-tokens", self.max_text_tokens, 1, 512)?;
        range("keypoints", self.keypoints, 0, 1024)?;
        if !(self.dropout.is_finite() && (0.0..1.0).contains(&self.dropout)) {
            return Err(format!("dropout = {} is not within [0, 1)", self.dropout));
        }
        if self.blocks.is_empty() || self.widths.len() != self.blocks.len() + 1 {
            return Err(format!("widths ({}) must be one more than blocks ({}), and blocks non-empty", self.widths.len(), self.blocks.len()));
        }
        for &width in &self.widths {
            range("widths[i]", width, 1, 4096)?;
        }
        for &blocks in &self.blocks {
            range("blocks[i]", blocks, 1, 64)?;
        }
        let parameters = self.approx_parameters();
        if parameters > 500_000_000 {
            return Err(format!("the model would have about {parameters} parameters, more than the 500M this engine builds"));
        }
        if self.stem_kernel > self.image_size + 2 * (self.stem_kernel / 2) || self.feature_side() == 0 {
            return Err(format!("image-size {} leaves no feature map after the stem and {} stages", self.image_size, self.blocks.len()));
        }
        Ok(())
    }

    /// An upper bound on the parameter count, computed without building the model (so a
    /// checkpoint.json asking for a huge one is refused before any memory is taken).
    pub fn approx_parameters(&self) -> usize {
        let mut backbone = self.stem_kernel.saturating_pow(2).saturating_mul(5).saturating_mul(*self.widths.first().unwrap_or(&0));
        for (i, blocks) in self.blocks.iter().enumerate() {
            let (w_in, w_out) = (*self.widths.get(i).unwrap_or(&0), *self.widths.get(i + 1).unwrap_or(&0));
            backbone = backbone
                .saturating_add(blocks.saturating_mul(18).saturating_mul(w_out.saturating_pow(2)))
                .saturating_add(9usize.saturating_mul(w_in).saturating_mul(w_out))
                .saturating_add(4 * w_out);
        }
        let backbones = if self.shared_backbone { 1 } else { self.cameras };
        let d = self.d_model;
        let decoder = self
            .decoder_layers
            .saturating_mul(8usize.saturating_mul(d.saturating_pow(2)).saturating_add(2usize.saturating_mul(d).saturating_mul(self.d_ff)));
        let heads_and_inputs = d.saturating_mul(
            self.chunk_len
                .saturating_mul(self.action_dim)
                .saturating_add(self.chunk_len)
                .saturating_add(self.text_dim)
                .saturating_add(self.state_dim)
                .saturating_add(*self.widths.last().unwrap_or(&0)),
        );
        let keypoints = self.keypoints.saturating_mul(self.widths.iter().copied().max().unwrap_or(0).saturating_add(1).saturating_add(2 * d));
        backbone.saturating_mul(backbones).saturating_add(decoder).saturating_add(heads_and_inputs).saturating_add(keypoints)
    }

    /// Side of the backbone's output feature map.
    pub fn feature_side(&self) -> usize {
        let mut side = (self.image_size + 2 * (self.stem_kernel / 2) - self.stem_kernel) / self.stem_stride + 1;
        if self.stem_max_pool {
            side = (side + 2 - 3) / 2 + 1;
        }
        for _ in 1..self.blocks.len() {
            side = (side + 2 - 3) / 2 + 1;
        }
        side
    }

    /// Memory tokens: image tokens (and a keypoint token, if any) of every camera, text
    /// tokens, one state token.
    pub fn memory_tokens(&self) -> usize {
        self.cameras * (self.feature_side().pow(2) + usize::from(self.keypoints > 0)) + self.max_text_tokens + 1
    }

    /// Channels of the feature map the keypoints are computed from (the second-to-last stage's
    /// output, or the last stage's when there is only one).
    fn keypoint_channels(&self) -> usize {
        self.widths[self.blocks.len().saturating_sub(1).max(1)]
    }

    pub fn init(&self, device: &Device) -> SuperTiny {
        let backbones = if self.shared_backbone { 1 } else { self.cameras };
        let d = self.d_model;
        let feature_tokens = self.feature_side().pow(2);
        let embedding = |rows: usize| Param::from_tensor(Tensor::random([rows, d], burn::tensor::Distribution::Normal(0.0, 0.02), device));
        SuperTiny {
            backbones: (0..backbones).map(|_| ResNet::new(self, device)).collect(),
            projection: Conv2dConfig::new([*self.widths.last().expect("widths"), d], [1, 1]).init(device),
            image_position: embedding(feature_tokens),
            camera_embedding: embedding(self.cameras),
            text_projection: LinearConfig::new(self.text_dim, d).init(device),
            text_position: embedding(self.max_text_tokens),
            state_in: LinearConfig::new(self.state_dim, d).init(device),
            state_out: LinearConfig::new(d, d).init(device),
            state_position: embedding(1),
            queries: embedding(self.chunk_len),
            keypoint_conv: (self.keypoints > 0).then(|| Conv2dConfig::new([self.keypoint_channels(), self.keypoints], [1, 1]).init(device)),
            keypoint_proj: (self.keypoints > 0).then(|| LinearConfig::new(2 * self.keypoints, d).init(device)),
            decoder: TransformerDecoderConfig::new(d, self.d_ff, self.heads, self.decoder_layers)
                .with_dropout(self.dropout)
                .with_norm_first(true)
                .init(device),
            head: LinearConfig::new(d, self.action_dim).with_initializer(Initializer::Normal { mean: 0.0, std: 0.01 }).init(device),
            chunk_len: self.chunk_len,
            action_dim: self.action_dim,
            cameras: self.cameras,
            state_input: self.state_input,
        }
    }
}

/// The trunk's normalisation layers (see [`SuperTinyConfig::norm`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormKind {
    #[default]
    Batch,
    Group,
}

/// One normalisation layer of the trunk: exactly one of the two is present. Two options of
/// one field each rather than a wrapper, so that a batch-norm trunk keeps the parameter names
/// (`bn1.gamma`, ...) that checkpoints written before group norm existed have.
fn norm_layer(kind: NormKind, channels: usize, device: &Device) -> (Option<BatchNorm>, Option<GroupNorm>) {
    match kind {
        NormKind::Batch => (Some(BatchNormConfig::new(channels).init(device)), None),
        NormKind::Group => (None, Some(GroupNormConfig::new(norm_groups(channels), channels).init(device))),
    }
}

fn yes() -> bool {
    true
}

/// Groups of a group norm over `channels`: about one per 8 channels, and always a divisor of
/// `channels` (burn refuses any other).
pub fn norm_groups(channels: usize) -> usize {
    (1..=(channels / 8).max(1)).rev().find(|groups| channels.is_multiple_of(*groups)).unwrap_or(1)
}

fn normalise(layer: (&Option<BatchNorm>, &Option<GroupNorm>), x: Tensor<4>) -> Tensor<4> {
    match layer {
        (Some(batch), _) => batch.forward(x),
        (None, Some(group)) => group.forward(x),
        (None, None) => x,
    }
}

/// A ResNet basic block: two 3x3 convolutions with normalisation, and a projected shortcut
/// when the shape changes.
#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv2d,
    bn1: Option<BatchNorm>,
    gn1: Option<GroupNorm>,
    conv2: Conv2d,
    bn2: Option<BatchNorm>,
    gn2: Option<GroupNorm>,
    downsample: Option<(Conv2d, Option<BatchNorm>)>,
    downsample_gn: Option<GroupNorm>,
}

impl BasicBlock {
    fn new(in_channels: usize, out_channels: usize, stride: usize, norm: NormKind, device: &Device) -> Self {
        let conv3 = |cin: usize, cout: usize, s: usize| {
            Conv2dConfig::new([cin, cout], [3, 3])
                .with_stride([s, s])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .with_bias(false)
                .init(device)
        };
        let projected = stride != 1 || in_channels != out_channels;
        let conv1 = conv3(in_channels, out_channels, stride);
        let (bn1, gn1) = norm_layer(norm, out_channels, device);
        let conv2 = conv3(out_channels, out_channels, 1);
        let (bn2, gn2) = norm_layer(norm, out_channels, device);
        let (downsample, downsample_gn) = if projected {
            let conv = Conv2dConfig::new([in_channels, out_channels], [1, 1]).with_stride([stride, stride]).with_bias(false).init(device);
            let (batch, group) = norm_layer(norm, out_channels, device);
            (Some((conv, batch)), group)
        } else {
            (None, None)
        };
        BasicBlock { conv1, bn1, gn1, conv2, bn2, gn2, downsample, downsample_gn }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let out = relu(normalise((&self.bn1, &self.gn1), conv_forward(&self.conv1, x.clone())));
        let out = normalise((&self.bn2, &self.gn2), conv_forward(&self.conv2, out));
        let shortcut = match &self.downsample {
            Some((conv, batch)) => normalise((batch, &self.downsample_gn), conv.forward(x)),
            None => x,
        };
        relu(out + shortcut)
    }
}

/// ResNet trunk (no classifier): stem, then stages of basic blocks, stride 2 from stage 2 on.
#[derive(Module, Debug)]
pub struct ResNet {
    stem: Conv2d,
    stem_bn: Option<BatchNorm>,
    stem_gn: Option<GroupNorm>,
    pool: Option<MaxPool2d>,
    stages: Vec<Vec<BasicBlock>>,
    coord_channels: bool,
}

/// Coordinates from -1 to 1 across `side` cells (cell centres).
fn cell_coordinates(side: usize) -> impl Iterator<Item = f32> {
    (0..side).map(move |i| (2.0 * i as f32 + 1.0) / side as f32 - 1.0)
}

/// The x and the y of every cell of a `height` x `width` grid, row by row.
fn grid_coordinates(height: usize, width: usize) -> (Vec<f32>, Vec<f32>) {
    let xs = (0..height).flat_map(|_| cell_coordinates(width)).collect();
    let ys = cell_coordinates(height).flat_map(|y| std::iter::repeat_n(y, width)).collect();
    (xs, ys)
}

/// Per heat map of `logits` `[B, N, H, W]`, the softmax-weighted mean (x, y) of its cell
/// centres (in [-1, 1]): `[B, 2N]`, x and y of each map in turn.
fn spatial_softmax(logits: Tensor<4>) -> Tensor<2> {
    let [batch, maps, height, width] = logits.dims();
    let weights = burn::tensor::activation::softmax(logits.reshape([batch, maps, height * width]), 2);
    let device = weights.device();
    let (xs, ys) = grid_coordinates(height, width);
    let axis = |values: Vec<f32>| Tensor::<1>::from_data(TensorData::new(values, [height * width]), &device).reshape([1, 1, height * width]);
    let x = (weights.clone() * axis(xs)).sum_dim(2);
    let y = (weights * axis(ys)).sum_dim(2);
    Tensor::cat(vec![x, y], 2).reshape([batch, 2 * maps])
}

/// `[B, C, H, W]` with two channels appended: x (across the width) and y, in [-1, 1].
fn with_coordinates(x: Tensor<4>) -> Tensor<4> {
    let [batch, _, height, width] = x.dims();
    let (xs, ys) = grid_coordinates(height, width);
    let coordinates = Tensor::<1>::from_data(TensorData::new([xs, ys].concat(), [2 * height * width]), &x.device())
        .reshape([1, 2, height, width])
        .repeat_dim(0, batch);
    Tensor::cat(vec![x, coordinates], 1)
}

impl ResNet {
    fn new(config: &SuperTinyConfig, device: &Device) -> Self {
        let k = config.stem_kernel;
        let pad = k / 2;
        let stem = Conv2dConfig::new([3 + 2 * usize::from(config.coord_channels), config.widths[0]], [k, k])
            .with_stride([config.stem_stride, config.stem_stride])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .with_bias(false)
            .init(device);
        let pool = config
            .stem_max_pool
            .then(|| MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init());
        let mut stages = Vec::new();
        let mut channels = config.widths[0];
        for (stage, &count) in config.blocks.iter().enumerate() {
            let out = config.widths[stage + 1];
            let blocks = (0..count)
                .map(|i| {
                    let stride = if stage > 0 && i == 0 { 2 } else { 1 };
                    let block = BasicBlock::new(channels, out, stride, config.norm, device);
                    channels = out;
                    block
                })
                .collect();
            stages.push(blocks);
        }
        let (stem_bn, stem_gn) = norm_layer(config.norm, config.widths[0], device);
        ResNet { stem, stem_bn, stem_gn, pool, stages, coord_channels: config.coord_channels }
    }

    /// The last stage's feature map, and the second-to-last stage's (the last's when there is
    /// one stage) when `tap` asks for it.
    fn forward(&self, x: Tensor<4>, tap: bool) -> (Tensor<4>, Option<Tensor<4>>) {
        let x = if self.coord_channels { with_coordinates(x) } else { x };
        let mut x = relu(normalise((&self.stem_bn, &self.stem_gn), stem_forward(&self.stem, x)));
        if let Some(pool) = &self.pool {
            x = max_pool_forward(pool, x);
        }
        let tap_stage = self.stages.len().saturating_sub(2);
        let mut tapped = None;
        for (index, stage) in self.stages.iter().enumerate() {
            for block in stage {
                x = block.forward(x);
            }
            if tap && index == tap_stage {
                tapped = Some(x.clone());
            }
        }
        (x, tapped)
    }
}

/// burn-flex sends a convolution with at most this many output channels (and at most 4 input
/// channels: every RGB stem) down a direct "small-channel" kernel that is 3-4 times slower than
/// its im2col + gemm path (`s2s-bench ops`, BENCHMARKS.md).
const FLEX_SMALL_CHANNEL_OUT: usize = 16;

/// The stem convolution. Where burn-flex would take its slow small-channel path, one zero output
/// channel is appended to the weight and sliced off the result: the same convolution, through
/// the gemm path (forward 29 -> 8 ms, forward + backward 81 -> 35 ms, for the cpu preset's stem
/// at batch 16). The parameters, and so checkpoints, are unchanged; the appended channel is a
/// constant, so gradients are those of the plain convolution. A stem with coordinate channels
/// (5 input channels, the cpu preset since they were added) takes the gemm path as it is.
fn stem_forward(stem: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let weight = stem.weight.val();
    let [out_channels, in_channels, kh, kw] = weight.dims();
    let PaddingConfig2d::Explicit(top, left, bottom, right) = stem.padding else {
        return stem.forward(x);
    };
    if in_channels > 4 || out_channels > FLEX_SMALL_CHANNEL_OUT || stem.bias.is_some() {
        return stem.forward(x);
    }
    let options = burn::tensor::ops::ConvOptions::new_with_padding(stem.stride, [(top, bottom), (left, right)], stem.dilation, stem.groups);
    let zero = Tensor::<4>::zeros([1, in_channels, kh, kw], &weight.device());
    let widened = Tensor::cat(vec![weight, zero], 0);
    burn::tensor::module::conv2d(x, widened, None, options).narrow(1, 0, out_channels)
}

/// Whether `x` goes through one of the Flex build's inference-only paths: the Flex build, and
/// no autodiff (training always runs burn's ops).
fn on_flex_at_inference(x: &Tensor<4>) -> bool {
    crate::train::backend_name() == "flex" && !x.is_autodiff()
}

/// `[height, width]` padding of an explicit padding that is the same on both sides of each axis.
fn symmetric_padding(padding: &PaddingConfig2d) -> Option<[usize; 2]> {
    match *padding {
        PaddingConfig2d::Explicit(top, left, bottom, right) => (top == bottom && left == right).then_some([top, left]),
        _ => None,
    }
}

/// The stem's max pool: burn's, but at inference on Flex [`crate::flex_kernels::max_pool2d`],
/// the same values bit for bit in 0.26-0.58 of the time (burn-flex's also builds the indices its
/// backward needs). Training keeps burn's op, whose backward routes the gradient.
fn max_pool_forward(pool: &MaxPool2d, x: Tensor<4>) -> Tensor<4> {
    match symmetric_padding(&pool.padding) {
        Some(padding)
            if on_flex_at_inference(&x)
                && pool.dilation == [1, 1]
                && !pool.ceil_mode
                && crate::flex_kernels::max_pool2d_takes(&x, pool.kernel_size, pool.stride, padding) =>
        {
            crate::flex_kernels::max_pool2d(x, pool.kernel_size, pool.stride, padding)
        }
        _ => pool.forward(x),
    }
}

/// Output channels from which [`conv_forward`] runs a trunk convolution as [`conv2d_im2col`] at
/// inference on Flex: ResNet-18's last stage (the paper preset), where burn-flex re-lays the
/// whole weight (2.4M values at 512 channels) on one thread at every call and then runs one
/// narrow matrix product per image. `s2s-bench ops` (BENCHMARKS.md, "The last stage's
/// convolutions as one matrix product"): 0.53-0.75 of Flex's forward time at 96 and 224 px,
/// batch 1 and 8. Narrower convolutions, where the two paths trade places with the shape, keep
/// burn's.
pub const IM2COL_MIN_OUT_CHANNELS: usize = 512;

/// A trunk convolution: burn's, but at inference on Flex (no autodiff, the Flex build) a 3x3
/// convolution with at least [`IM2COL_MIN_OUT_CHANNELS`] outputs goes through
/// [`conv2d_im2col`]. The same function up to rounding; training (autodiff) is always burn's,
/// whose backward is the faster one.
fn conv_forward(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let [out_channels, _, kh, kw] = conv.weight.val().dims();
    match symmetric_padding(&conv.padding) {
        Some(padding)
            if on_flex_at_inference(&x)
                && out_channels >= IM2COL_MIN_OUT_CHANNELS
                && [kh, kw] == [3, 3]
                && conv.bias.is_none()
                && conv.groups == 1
                && conv.dilation == [1, 1] =>
        {
            conv2d_im2col(x, conv.weight.val(), conv.stride, padding)
        }
        _ => conv.forward(x),
    }
}

/// A convolution (no bias, no dilation, one group) as an explicit im2col and one matrix product
/// over the whole batch: `x` `[B, C, H, W]`, `weight` `[O, C, kh, kw]`, `padding` zeros on both
/// sides of height and width. The columns are laid out `[C * kh * kw, B * Ho * Wo]`, rows in the
/// weight's own order, so the weight is used as it lies.
pub fn conv2d_im2col(x: Tensor<4>, weight: Tensor<4>, stride: [usize; 2], padding: [usize; 2]) -> Tensor<4> {
    let [batch, channels, _, _] = x.dims();
    let [out_channels, _, kh, kw] = weight.dims();
    let x = if padding == [0, 0] {
        x
    } else {
        x.pad([(0, 0), (0, 0), (padding[0], padding[0]), (padding[1], padding[1])], burn::tensor::ops::PadMode::Constant(0.0))
    };
    // [B, C, Ho, W', kh] then [B, C, Ho, Wo, kh, kw]
    let windows: Tensor<6> = x.unfold::<5, _>(2, kh, stride[0]).unfold(3, kw, stride[1]);
    let [_, _, out_h, out_w, _, _] = windows.dims();
    let columns = windows.permute([1, 4, 5, 0, 2, 3]).reshape([channels * kh * kw, batch * out_h * out_w]);
    let product = weight.reshape([out_channels, channels * kh * kw]).matmul(columns);
    product.reshape([out_channels, batch, out_h, out_w]).swap_dims(0, 1)
}

/// The SuperTiny collector network.
#[derive(Module, Debug)]
pub struct SuperTiny {
    backbones: Vec<ResNet>,
    projection: Conv2d,
    image_position: Param<Tensor<2>>,
    camera_embedding: Param<Tensor<2>>,
    text_projection: Linear,
    text_position: Param<Tensor<2>>,
    state_in: Linear,
    state_out: Linear,
    state_position: Param<Tensor<2>>,
    queries: Param<Tensor<2>>,
    keypoint_conv: Option<Conv2d>,
    keypoint_proj: Option<Linear>,
    decoder: TransformerDecoder,
    head: Linear,
    chunk_len: usize,
    action_dim: usize,
    cameras: usize,
    state_input: bool,
}

/// One batch of inputs, already on the model's device.
pub struct SuperTinyInput {
    /// `[B, cameras, 3, H, W]`, values in [-1, 1].
    pub images: Tensor<5>,
    /// `[B, state_dim]`, normalised.
    pub state: Tensor<2>,
    /// `[B, max_text_tokens, text_dim]`.
    pub text: Tensor<3>,
    /// `[B, max_text_tokens]`, true where a text token is padding.
    pub text_pad: Tensor<2, Bool>,
}

impl SuperTiny {
    /// Predicts `[B, K, action_dim]` normalised actions.
    pub fn forward(&self, input: SuperTinyInput) -> Tensor<3> {
        let batch = input.images.dims()[0];
        let (memory, pad) = self.memory(input);
        let queries = self.queries.val().unsqueeze_dim::<3>(0).repeat_dim(0, batch);
        self.decode(queries, memory, pad)
    }

    /// The decoder's memory, `[B, tokens, d_model]`: image tokens of every camera, the
    /// instruction's tokens and one state token; and its padding mask `[B, tokens]`.
    pub(crate) fn memory(&self, input: SuperTinyInput) -> (Tensor<3>, Tensor<2, Bool>) {
        let [batch, cameras, _, _, _] = input.images.dims();
        let d = self.image_position.val().dims()[1];
        let mut memory = Vec::with_capacity(cameras + 2);
        // One pass for a single sample's cameras (see `camera_features`); a batch of samples
        // already spreads over the cores, and for the cpu preset at batch 8 one pass of 16
        // images was slower than two of 8 (10.6 against 8.6 ms per sample, BENCHMARKS.md).
        // Measured on Flex only; other backends keep their passes as they were.
        let flex = crate::train::backend_name() == "flex";
        let one_batch = flex && batch == 1 && self.backbones.len() == 1 && !input.images.is_autodiff();
        let per_camera = self.camera_features(input.images, one_batch);
        for (camera, (features, tapped)) in per_camera.into_iter().enumerate() {
            let [_, _, fh, fw] = features.dims();
            let tokens = features.reshape([batch, d, fh * fw]).swap_dims(1, 2);
            let camera_code = self.camera_embedding.val().narrow(0, camera, 1).unsqueeze_dim::<3>(0);
            memory.push(tokens + self.image_position.val().unsqueeze_dim::<3>(0) + camera_code.clone());
            if let Some(token) = tapped.and_then(|map| self.keypoint_token(map)) {
                memory.push(token + camera_code);
            }
        }
        let text = self.text_projection.forward(input.text) + self.text_position.val().unsqueeze_dim::<3>(0);
        memory.push(text);
        let state = if self.state_input { input.state } else { input.state.zeros_like() };
        let state =
            self.state_out.forward(relu(self.state_in.forward(state))).unsqueeze_dim::<3>(1) + self.state_position.val().unsqueeze_dim::<3>(0);
        memory.push(state);
        let memory = Tensor::cat(memory, 1);
        let image_tokens = memory.dims()[1] - input.text_pad.dims()[1] - 1;
        let device = memory.device();
        let pad = Tensor::cat(
            vec![
                Tensor::<2, Bool>::from_data(TensorData::new(vec![false; batch * image_tokens], [batch, image_tokens]), &device),
                input.text_pad,
                Tensor::<2, Bool>::from_data(TensorData::new(vec![false; batch], [batch, 1]), &device),
            ],
            1,
        );
        (memory, pad)
    }

    /// Every camera's projected feature map `[B, d_model, h, w]` of `images` `[B, cameras, 3, H,
    /// W]`, and the tapped map for its keypoint token when there is one. `one_batch` (only for a
    /// shared trunk at inference on Flex) runs all cameras' images through the trunk as one batch, camera
    /// by camera: burn-flex spreads a convolution over the images of its batch, so for a single
    /// sample two cameras use both cores where two passes of one image each used one. No layer of the trunk
    /// mixes images at inference (batch norm uses its running statistics), so each image's
    /// values are those of a pass of its own: bit for bit where burn-flex's kernels run (the
    /// cpu preset, tested), up to rounding where [`conv2d_im2col`]'s one matrix product over the
    /// batch does (the paper preset's last stage).
    fn camera_features(&self, images: Tensor<5>, one_batch: bool) -> Vec<(Tensor<4>, Option<Tensor<4>>)> {
        let [batch, cameras, channels, height, width] = images.dims();
        let tap = self.keypoint_conv.is_some();
        if one_batch {
            let images = images.swap_dims(0, 1).reshape([cameras * batch, channels, height, width]);
            let (features, tapped) = self.backbones[0].forward(images, tap);
            let features = self.projection.forward(features);
            let camera = |map: &Tensor<4>, camera: usize| map.clone().narrow(0, camera * batch, batch);
            return (0..cameras).map(|c| (camera(&features, c), tapped.as_ref().map(|map| camera(map, c)))).collect();
        }
        (0..cameras)
            .map(|camera| {
                let images = images.clone().narrow(1, camera, 1).reshape([batch, channels, height, width]);
                let (features, tapped) = self.backbones[camera.min(self.backbones.len() - 1)].forward(images, tap);
                (self.projection.forward(features), tapped)
            })
            .collect()
    }

    /// The keypoint token `[B, 1, d_model]` of one camera's feature map `[B, C, H, W]`.
    fn keypoint_token(&self, map: Tensor<4>) -> Option<Tensor<3>> {
        let (conv, proj) = (self.keypoint_conv.as_ref()?, self.keypoint_proj.as_ref()?);
        Some(proj.forward(spatial_softmax(conv.forward(map))).unsqueeze_dim::<3>(1))
    }

    /// The decoder over `tokens` `[B, K, d_model]` cross-attending to `memory`, then the head.
    pub(crate) fn decode(&self, tokens: Tensor<3>, memory: Tensor<3>, pad: Tensor<2, Bool>) -> Tensor<3> {
        let decoded = self.decoder.forward(TransformerDecoderInput::new(tokens, memory).memory_mask_pad(pad));
        self.head.forward(decoded)
    }

    /// The learned query (position) embeddings, `[K, d_model]`.
    pub(crate) fn queries(&self) -> Tensor<2> {
        self.queries.val()
    }

    pub fn chunk_len(&self) -> usize {
        self.chunk_len
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    pub fn cameras(&self) -> usize {
        self.cameras
    }
}

/// The built-in collector sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Small enough to train on a laptop-class CPU (the default).
    Cpu,
    /// The paper's sizes.
    Paper,
}

impl Preset {
    /// The names [`Preset::parse`] accepts, for messages.
    pub const NAMES: &'static str = "cpu, paper";

    pub fn parse(text: &str) -> Option<Preset> {
        match text {
            "cpu" => Some(Preset::Cpu),
            "paper" => Some(Preset::Paper),
            _ => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Preset::Cpu => "cpu",
            Preset::Paper => "paper",
        }
    }

    pub fn config(self, cameras: usize, state_dim: usize, action_dim: usize) -> SuperTinyConfig {
        match self {
            Preset::Cpu => SuperTinyConfig::cpu(cameras, state_dim, action_dim),
            Preset::Paper => SuperTinyConfig::paper(cameras, state_dim, action_dim),
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::GradientsParams;
    use burn::tensor::Distribution;

    fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
        tensor.into_data().try_to_vec::<f32>().expect("f32 values")
    }

    fn max_difference(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    #[test]
    fn the_widened_stem_is_the_plain_convolution_forward_and_backward() {
        let device = crate::train::device().autodiff();
        device.seed(3);
        let stem =
            Conv2dConfig::new([3, 16], [5, 5]).with_stride([2, 2]).with_padding(PaddingConfig2d::Explicit(2, 2, 2, 2)).with_bias(false).init(&device);
        let x = Tensor::<4>::random([2, 3, 21, 19], Distribution::Normal(0.0, 1.0), &device);
        let plain = stem.forward(x.clone());
        let widened = stem_forward(&stem, x);
        assert_eq!(plain.dims(), widened.dims());
        assert_eq!(plain.dims(), [2, 16, 11, 10]);
        let difference = max_difference(&values(plain.clone()), &values(widened.clone()));
        assert!(difference < 1e-4, "outputs differ by {difference}");
        // The same weight gradient under a loss that weighs every output differently.
        let weights = Tensor::<4>::random(plain.dims(), Distribution::Normal(0.0, 1.0), &device);
        let grad = |out: Tensor<4>| {
            let grads = GradientsParams::from_grads((out * weights.clone()).sum().backward(), &stem);
            values(grads.get::<4>(stem.weight.id).expect("the stem's weight has a gradient"))
        };
        let (plain_grad, widened_grad) = (grad(plain), grad(widened));
        let difference = max_difference(&plain_grad, &widened_grad);
        assert!(difference < 1e-3, "weight gradients differ by {difference}");
        assert!(plain_grad.iter().any(|g| g.abs() > 1e-3), "the gradient is not trivially zero");
    }

    #[test]
    fn im2col_convolution_is_burns_convolution() {
        let device = crate::train::device();
        device.seed(5);
        // (input [B, C, H, W], output channels, kernel, stride, padding): odd and even sides,
        // both strides, no padding, a batch of one and of three.
        for (shape, out, k, stride, pad) in
            [([3, 6, 9, 7], 5, 3, 1, 1), ([1, 4, 8, 8], 7, 3, 2, 1), ([2, 3, 10, 11], 4, 5, 2, 2), ([2, 5, 6, 6], 3, 3, 1, 0)]
        {
            let conv = Conv2dConfig::new([shape[1], out], [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .with_bias(false)
                .init(&device);
            let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &device);
            let plain = conv.forward(x.clone());
            let im2col = conv2d_im2col(x, conv.weight.val(), [stride, stride], [pad, pad]);
            assert_eq!(plain.dims(), im2col.dims(), "{shape:?} k{k}/{stride} pad {pad}");
            let difference = max_difference(&values(plain), &values(im2col));
            assert!(difference < 1e-4, "{shape:?} k{k}/{stride} pad {pad}: outputs differ by {difference}");
        }
    }

    #[test]
    fn wide_convolutions_take_im2col_only_at_inference() {
        let build = |device: &Device| {
            device.seed(6);
            Conv2dConfig::new([8, IM2COL_MIN_OUT_CHANNELS], [3, 3]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).with_bias(false).init(device)
        };
        // Training: burn's own convolution, bit for bit.
        let autodiff = crate::train::device().autodiff();
        let conv = build(&autodiff);
        let x = Tensor::<4>::random([2, 8, 3, 3], Distribution::Normal(0.0, 1.0), &autodiff);
        assert_eq!(values(conv_forward(&conv, x.clone())), values(conv.forward(x)));
        // Inference: on Flex the im2col product, which equals burn's up to rounding.
        let plain = crate::train::device();
        let conv = build(&plain);
        let x = Tensor::<4>::random([2, 8, 3, 3], Distribution::Normal(0.0, 1.0), &plain);
        let (ours, burns) = (values(conv_forward(&conv, x.clone())), values(conv.forward(x.clone())));
        assert!(max_difference(&ours, &burns) < 1e-4);
        if crate::train::backend_name() == "flex" {
            assert_eq!(ours, values(conv2d_im2col(x, conv.weight.val(), [1, 1], [1, 1])));
        }
        // Narrower: burn's at inference too.
        let narrow = Conv2dConfig::new([8, IM2COL_MIN_OUT_CHANNELS - 1], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_bias(false)
            .init(&plain);
        let x = Tensor::<4>::random([1, 8, 4, 4], Distribution::Normal(0.0, 1.0), &plain);
        assert_eq!(values(conv_forward(&narrow, x.clone())), values(narrow.forward(x)));
    }

    #[test]
    fn the_stem_pool_gives_burns_values_at_inference_and_in_training() {
        let pool = MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init();
        let device = crate::train::device();
        device.seed(9);
        let x = Tensor::<4>::random([3, 4, 11, 10], Distribution::Normal(0.0, 1.0), &device);
        let ours = max_pool_forward(&pool, x.clone());
        assert_eq!(ours.dims(), [3, 4, 6, 5]);
        assert_eq!(values(ours), values(pool.forward(x.clone())));
        // In training the gradient reaches the input, one per window's maximum, as through burn's.
        let autodiff = device.autodiff();
        let x = Tensor::<4>::from_data(x.into_data(), &autodiff).require_grad();
        let weights = Tensor::<4>::random([3, 4, 6, 5], Distribution::Normal(0.0, 1.0), &autodiff);
        let grad = |out: Tensor<4>| values(x.grad(&(out * weights.clone()).sum().backward()).expect("the input has a gradient"));
        let (ours, burns) = (grad(max_pool_forward(&pool, x.clone())), grad(pool.forward(x.clone())));
        assert_eq!(ours, burns);
        assert!(ours.iter().filter(|g| **g != 0.0).count() >= 6 * 5, "a gradient for every window");
    }

    fn small(config: SuperTinyConfig) -> SuperTinyConfig {
        SuperTinyConfig { image_size: 32, d_model: 16, heads: 2, d_ff: 16, chunk_len: 4, text_dim: 8, max_text_tokens: 3, ..config }
    }

    #[test]
    fn one_trunk_pass_for_all_cameras_gives_each_image_its_own_values() {
        let device = crate::train::device();
        // Both presets, and the cpu preset with keypoint tokens (the tapped maps split too).
        for (preset, keypoints) in [(Preset::Cpu, 0), (Preset::Paper, 0), (Preset::Cpu, 2)] {
            device.seed(8);
            let config = SuperTinyConfig { keypoints, ..small(preset.config(2, 4, 3)) };
            let model = config.init(&device);
            let images = input(&config, 3, &device).images;
            let together = model.camera_features(images.clone(), true);
            let apart = model.camera_features(images, false);
            for (camera, ((a, a_tap), (b, b_tap))) in together.into_iter().zip(apart).enumerate() {
                assert_eq!(a_tap.is_some(), keypoints > 0);
                let maps = [(a, b)].into_iter().chain(a_tap.zip(b_tap));
                for (a, b) in maps {
                    assert_eq!(a.dims(), b.dims());
                    let (a, b) = (values(a), values(b));
                    if preset == Preset::Cpu && crate::train::backend_name() == "flex" {
                        // Narrower than IM2COL_MIN_OUT_CHANNELS: burn-flex's kernels, image by image.
                        assert!(a == b, "{preset:?} camera {camera}: not bit for bit");
                    }
                    let difference = max_difference(&a, &b);
                    assert!(difference < 1e-4, "{preset:?} camera {camera}: differ by {difference}");
                }
            }
        }
    }

    fn input(config: &SuperTinyConfig, batch: usize, device: &Device) -> SuperTinyInput {
        let side = config.image_size;
        SuperTinyInput {
            images: Tensor::random([batch, config.cameras, 3, side, side], Distribution::Uniform(-1.0, 1.0), device),
            state: Tensor::random([batch, config.state_dim], Distribution::Normal(0.0, 1.0), device),
            text: Tensor::random([batch, config.max_text_tokens, config.text_dim], Distribution::Normal(0.0, 1.0), device),
            text_pad: Tensor::from_data(TensorData::new(vec![false; batch * config.max_text_tokens], [batch, config.max_text_tokens]), device),
        }
    }

    #[test]
    fn keypoints_coordinates_and_group_norm_build_and_add_their_token() {
        let device = crate::train::device();
        device.seed(5);
        let plain = small(SuperTinyConfig { coord_channels: false, ..SuperTinyConfig::cpu(2, 3, 4) });
        let options = SuperTinyConfig { keypoints: 6, coord_channels: true, norm: NormKind::Group, ..plain.clone() };
        options.validate().expect("a valid config");
        for config in [&plain, &options] {
            let model = config.init(&device);
            let (memory, pad) = model.memory(input(config, 3, &device));
            assert_eq!(memory.dims(), [3, config.memory_tokens(), config.d_model]);
            assert_eq!(pad.dims(), [3, config.memory_tokens()]);
            assert_eq!(model.forward(input(config, 3, &device)).dims(), [3, config.chunk_len, config.action_dim]);
        }
        assert_eq!(options.memory_tokens(), plain.memory_tokens() + 2, "one keypoint token per camera");
        // Widths that 8 does not divide evenly still get a group count that divides them.
        for (channels, groups) in [(16, 2), (25, 1), (50, 5), (128, 16), (3, 1)] {
            assert_eq!(norm_groups(channels), groups, "{channels} channels");
        }
        let odd = SuperTinyConfig { widths: vec![10, 25, 50, 30, 12], ..options.clone() };
        assert_eq!(odd.init(&device).forward(input(&odd, 2, &device)).dims(), [2, odd.chunk_len, odd.action_dim]);
        // The options change the parameters: a coordinate-channel stem takes 5 channels.
        let stem_weights = |config: &SuperTinyConfig| config.init(&device).backbones[0].stem.weight.val().dims();
        assert_eq!(stem_weights(&plain)[1], 3);
        assert_eq!(stem_weights(&options)[1], 5);
    }

    #[test]
    fn without_state_input_the_prediction_ignores_the_state() {
        let device = crate::train::device();
        let with_state = small(SuperTinyConfig { dropout: 0.0, ..SuperTinyConfig::cpu(1, 3, 4) });
        let without = SuperTinyConfig { state_input: false, ..with_state.clone() };
        // One model and one input each; only the state differs between the two forwards (the
        // generator is shared with tests running in parallel, so nothing is drawn twice).
        let inputs_differ = |config: &SuperTinyConfig| {
            let model = config.init(&device);
            let batch = input(config, 1, &device);
            let predict = |state: f32| {
                let input = SuperTinyInput {
                    images: batch.images.clone(),
                    state: Tensor::full([1, config.state_dim], state, &device),
                    text: batch.text.clone(),
                    text_pad: batch.text_pad.clone(),
                };
                values(model.forward(input))
            };
            max_difference(&predict(-2.0), &predict(3.0))
        };
        assert!(inputs_differ(&with_state) > 1e-4, "the state moves the prediction of a model that reads it");
        assert!(inputs_differ(&without) < 1e-6, "a model without state input ignores it");
    }

    #[test]
    fn a_config_written_before_the_options_existed_reads_as_the_old_model() {
        let mut json = serde_json::to_value(SuperTinyConfig::cpu(2, 8, 8)).expect("serialises");
        for key in ["norm", "keypoints", "coord-channels", "state-input"] {
            json.as_object_mut().expect("an object").remove(key);
        }
        let config: SuperTinyConfig = serde_json::from_value(json).expect("an old config reads");
        // The cpu preset has had coordinate channels and group norm since; an old checkpoint's
        // model has neither.
        assert_eq!(config, SuperTinyConfig { coord_channels: false, norm: NormKind::Batch, ..SuperTinyConfig::cpu(2, 8, 8) });
        assert_eq!((config.norm, config.keypoints, config.coord_channels, config.state_input), (NormKind::Batch, 0, false, true));
        let bad = SuperTinyConfig { keypoints: 5000, ..SuperTinyConfig::cpu(2, 8, 8) };
        assert!(bad.validate().unwrap_err().contains("keypoints"));
    }

    #[test]
    fn spatial_softmax_finds_the_hot_cell_of_each_map() {
        let device = crate::train::device();
        // Two 4x4 maps, each large in one cell: map 0 at row 1, column 2; map 1 at row 3,
        // column 0. The keypoints are those cells' centres.
        let mut logits = vec![0.0f32; 32];
        logits[4 + 2] = 50.0;
        logits[16 + 12] = 50.0;
        let keypoints = spatial_softmax(Tensor::<4>::from_data(TensorData::new(logits, [1, 2, 4, 4]), &device));
        let values = keypoints.into_data().try_to_vec::<f32>().expect("f32 values");
        let expected = [0.25, -0.25, -0.75, 0.75];
        assert!(max_difference(&values, &expected) < 1e-4, "{values:?}");
        // A flat map gives the centre.
        let flat = spatial_softmax(Tensor::<4>::zeros([1, 1, 3, 5], &device)).into_data().try_to_vec::<f32>().expect("f32 values");
        assert!(max_difference(&flat, &[0.0, 0.0]) < 1e-5, "{flat:?}");
    }
}
