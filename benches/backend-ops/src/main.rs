//! The op table of `s2s-bench ops` (the collector trunk's convolutions, norms and pool at the
//! presets' shapes) timed on burn's Flex backend and on its NdArray backend, op by op in one
//! process, so load on the machine affects both alike. One JSON line per op and backend: the
//! median of REPEATS runs (after 2 warm-up runs) of the forward, and of forward + backward.
//!
//!     cargo run --release --manifest-path benches/backend-ops/Cargo.toml -- cpu|paper [REPEATS]
//!
//! `cpu`: the cpu preset at 96 px, batch 16 (32 images: two cameras), group norm, the stem with
//! its two coordinate channels. `paper`: the paper preset at 224 px, batch 8 (16 images).
use burn::nn::conv::Conv2dConfig;
use burn::nn::pool::MaxPool2dConfig;
use burn::nn::{BatchNormConfig, GroupNormConfig, PaddingConfig2d};
use burn::tensor::{Device, Distribution, Tensor, activation::relu};
use std::time::Instant;

type Op = Box<dyn Fn(Tensor<4>) -> Tensor<4>>;
type Builder = Box<dyn Fn(&Device) -> Op>;

fn conv(cin: usize, cout: usize, k: usize, s: usize) -> Builder {
    Box::new(move |d| {
        let p = k / 2;
        let c =
            Conv2dConfig::new([cin, cout], [k, k]).with_stride([s, s]).with_padding(PaddingConfig2d::Explicit(p, p, p, p)).with_bias(false).init(d);
        Box::new(move |x| c.forward(x))
    })
}
fn gn(ch: usize, groups: usize) -> Builder {
    Box::new(move |d| {
        let g = GroupNormConfig::new(groups, ch).init(d);
        Box::new(move |x| relu(g.forward(x)))
    })
}
fn bn(ch: usize) -> Builder {
    Box::new(move |d| {
        let b = BatchNormConfig::new(ch).init(d);
        Box::new(move |x| relu(b.forward(x)))
    })
}
fn pool() -> Builder {
    Box::new(|_| {
        let p = MaxPool2dConfig::new([3, 3]).with_strides([2, 2]).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1)).init();
        Box::new(move |x| p.forward(x))
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time(device: &Device, b: &Builder, shape: [usize; 4], repeats: usize) -> (f64, f64) {
    let op = b(device);
    let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), device);
    let mut f = Vec::new();
    for r in 0..repeats + 2 {
        let t = Instant::now();
        let _ = op(x.clone()).sum().into_scalar::<f32>();
        if r >= 2 {
            f.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let ad = device.clone().autodiff();
    let op = b(&ad);
    let x = Tensor::<4>::random(shape, Distribution::Normal(0.0, 1.0), &ad).require_grad();
    let mut fb = Vec::new();
    for r in 0..repeats + 2 {
        let t = Instant::now();
        let g = op(x.clone()).sum().backward();
        drop(g);
        if r >= 2 {
            fb.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    (median(f), median(fb))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map(String::as_str).unwrap_or("cpu");
    let repeats = match args.get(2).map(|text| text.parse::<usize>()) {
        None => 10,
        Some(Ok(n)) if (1..=1000).contains(&n) => n,
        Some(_) => {
            eprintln!("error: REPEATS must be a whole number from 1 to 1000, got {:?}", args[2]);
            std::process::exit(2);
        }
    };
    if which != "cpu" && which != "paper" {
        eprintln!("error: unknown table {which:?}; usage: backend-ops cpu|paper [REPEATS]");
        std::process::exit(2);
    }
    let mut ops: Vec<(&str, [usize; 4], Builder)> = Vec::new();
    if which == "cpu" {
        let n = 32; // batch 16, two cameras
        ops.push(("stem conv 5x5/2 5->16 (cpu preset, coordinate channels)", [n, 5, 96, 96], conv(5, 16, 5, 2)));
        ops.push(("stem group norm + relu (16, 8 groups)", [n, 16, 48, 48], gn(16, 8)));
        ops.push(("max pool 3x3/2", [n, 16, 48, 48], pool()));
        ops.push(("stage 1 conv 3x3/1 16->16", [n, 16, 24, 24], conv(16, 16, 3, 1)));
        ops.push(("stage 2 conv 3x3/2 16->32", [n, 16, 24, 24], conv(16, 32, 3, 2)));
        ops.push(("stage 2 conv 3x3/1 32->32", [n, 32, 12, 12], conv(32, 32, 3, 1)));
        ops.push(("stage 3 conv 3x3/2 32->64", [n, 32, 12, 12], conv(32, 64, 3, 2)));
        ops.push(("stage 3 conv 3x3/1 64->64", [n, 64, 6, 6], conv(64, 64, 3, 1)));
        ops.push(("stage 4 conv 3x3/1 128->128", [n, 128, 3, 3], conv(128, 128, 3, 1)));
    } else {
        let n = 16; // batch 8, two cameras, 224 px
        ops.push(("stem conv 7x7/2 3->64", [n, 3, 224, 224], conv(3, 64, 7, 2)));
        ops.push(("stem batch norm + relu (64)", [n, 64, 112, 112], bn(64)));
        ops.push(("max pool 3x3/2", [n, 64, 112, 112], pool()));
        ops.push(("stage 1 conv 3x3/1 64->64", [n, 64, 56, 56], conv(64, 64, 3, 1)));
        ops.push(("stage 2 conv 3x3/2 64->128", [n, 64, 56, 56], conv(64, 128, 3, 2)));
        ops.push(("stage 2 conv 3x3/1 128->128", [n, 128, 28, 28], conv(128, 128, 3, 1)));
        ops.push(("stage 3 conv 3x3/1 256->256", [n, 256, 14, 14], conv(256, 256, 3, 1)));
        ops.push(("stage 4 conv 3x3/1 512->512", [n, 512, 7, 7], conv(512, 512, 3, 1)));
    }
    // burn 0.22 deprecates burn-ndarray in favour of Flex; it is here only to be measured.
    #[allow(deprecated)]
    let backends: Vec<(&str, Device)> =
        vec![("flex", Device::flex()), (if cfg!(feature = "openblas") { "ndarray+openblas" } else { "ndarray" }, Device::ndarray())];
    for (name, shape, b) in &ops {
        for (backend, device) in &backends {
            let (f, fb) = time(device, b, *shape, repeats);
            println!("{}", serde_json::json!({"op": name, "input": shape, "backend": backend, "forward_ms": f, "forward_backward_ms": fb}));
        }
    }
}
