//! The decoder stack: the tiny TexAvatars model (Exp2Code + D_g + D_a with its concat and the
//! fan-out of the feature map) against the float64 CPU chain, forward and backward; the
//! paper's stacks as declared; seeded initialization; bad specs; and an end-to-end check that
//! a tiny decoder overfits one target map with Adam on the GPU (loss falls ≥ 100×).

use avatar::presets::{ModelConfig, TexAvatarsStacks};
use engine::kernels::nn::init::init_layer;
use engine::kernels::nn::sq_error::SqError;
use engine::kernels::nn::stack::{Stack, StackSpec};
use engine::kernels::nn::stack_cpu::{stack_backward_cpu, stack_forward_cpu};
use engine::kernels::nn::{Activation, LayerKind, LayerShape, LEAKY_SLOPE};
use engine::kernels::optim::adam::{Adam, AdamBuffers, AdamConfig};
use engine::{Buffer, MemoryKind, SplitMix64};
use texavatars_tests::{assert_close, f32s, f64s, gpu, Rng};

#[test]
fn tiny_model_matches_the_cpu_chain() {
    let gpu = gpu();
    let cfg = ModelConfig::tiny();
    let spec = StackSpec::texavatars(&cfg);
    let stack = Stack::new(&gpu, spec.clone()).unwrap();
    let mut rng = Rng::new(3);
    let mut params = spec.initial_params(11);
    // Non-zero biases and gains ≠ ‖v‖, so both enter the check.
    for p in &mut params {
        *p += rng.noise(1, 0.05)[0];
    }
    stack.upload_params(&gpu, &params).unwrap();
    let code = rng.noise(cfg.code_len, 1.0);
    let view = rng.noise(6 * cfg.view_size() * cfg.view_size(), 1.0);
    let n_out = cfg.r * cfg.r;
    let d_geometry = rng.noise(cfg.geometry_out * n_out, 1.0);
    let d_appearance = rng.noise(cfg.appearance_out * n_out, 1.0);
    gpu.upload(stack.tensor("code"), 0, &code).unwrap();
    gpu.upload(stack.tensor("view"), 0, &view).unwrap();
    gpu.upload(stack.tensor_grad("geometry"), 0, &d_geometry).unwrap();
    gpu.upload(stack.tensor_grad("appearance"), 0, &d_appearance).unwrap();
    let mut rec = gpu.recorder().unwrap();
    stack.record_forward(&mut rec);
    stack.record_backward(&mut rec);
    let names = ["feature", "appearance.concat", "geometry", "appearance"];
    let forward: Vec<_> = names.iter().map(|n| rec.download(stack.tensor(n)).unwrap()).collect();
    let d_inputs: Vec<_> =
        ["code", "view", "feature"].iter().map(|n| rec.download(stack.tensor_grad(n)).unwrap()).collect();
    let d_params = rec.download(stack.grads()).unwrap();
    gpu.submit(rec).unwrap().wait().unwrap();

    let p64 = f64s(&params);
    let tensors = stack_forward_cpu(&spec, &p64, &[("code", f64s(&code)), ("view", f64s(&view))]);
    for (name, got) in names.iter().zip(&forward) {
        assert_close(&format!("forward {name}"), &got.read(), &f32s(&tensors[spec.find(name)]), 1e-5, 1e-4);
    }
    let (want_params, want_tensors) = stack_backward_cpu(
        &spec,
        &p64,
        &tensors,
        &[("geometry", f64s(&d_geometry)), ("appearance", f64s(&d_appearance))],
    );
    for (name, got) in ["code", "view", "feature"].iter().zip(&d_inputs) {
        assert_close(&format!("d_{name}"), &got.read(), &f32s(&want_tensors[spec.find(name)]), 1e-4, 1e-3);
    }
    assert_close("d_params", &d_params.read()[..params.len()], &f32s(&want_params), 1e-4, 1e-3);
    // The groups tile the parameters in order.
    let groups = stack.adam_groups();
    assert_eq!(groups.len(), 3);
    assert_eq!(groups[0].offset, 0);
    assert!(groups.windows(2).all(|w| w[0].offset + w[0].len == w[1].offset));
    assert_eq!(groups[2].offset + groups[2].len, params.len());
    assert_eq!((groups[0].lr, groups[1].lr), (4e-4, 6e-4));
}

#[test]
fn paper_stacks_are_declared_as_in_the_design() {
    let cfg = ModelConfig::paper(512);
    let g = StackSpec::geometry_decoder(&cfg);
    let chans: Vec<(usize, usize)> = g.layers.iter().map(|l| (l.shape.in_channels, l.shape.out_channels)).collect();
    assert_eq!(chans, [(256, 256), (256, 128), (128, 128), (128, 64), (64, 32), (32, 11)]);
    assert!(g.layers.iter().all(|l| l.shape.kind == LayerKind::ConvTranspose4x4));
    assert_eq!(g.layers.last().unwrap().activation, Activation::None);
    assert!(g.layers[..5].iter().all(|l| l.activation == Activation::LeakyRelu(LEAKY_SLOPE)));
    let out = &g.tensors[g.find("geometry")];
    assert_eq!((out.channels, out.height, out.width), (11, 512, 512));
    g.check();

    let a = StackSpec::appearance_decoder(&cfg);
    let desc: Vec<(String, usize, usize, usize)> =
        a.layers.iter().map(|l| (l.name.clone(), l.shape.in_channels, l.shape.out_channels, l.shape.height)).collect();
    let want: Vec<(&str, usize, usize, usize)> = vec![
        ("appearance.up0", 256, 256, 8),
        ("appearance.up1", 256, 128, 16),
        ("appearance.view0", 6, 16, 128),
        ("appearance.view1", 16, 32, 64),
        ("appearance.conv0", 160, 128, 32),
        ("appearance.conv1", 128, 128, 32),
        ("appearance.top0", 128, 64, 32),
        ("appearance.top1", 64, 64, 64),
        ("appearance.top2", 64, 3, 128),
        ("appearance.top3", 3, 3, 256),
    ];
    assert_eq!(desc, want.iter().map(|&(n, a, b, c)| (n.to_string(), a, b, c)).collect::<Vec<_>>());
    let concat = a.find("appearance.concat");
    assert_eq!(a.layers[1].output, (concat, 0));
    assert_eq!(a.layers[3].output, (concat, 128));
    assert_eq!(a.layers[2].shape.kind, LayerKind::Conv3x3 { stride: 2 });
    let out = &a.tensors[a.find("appearance")];
    assert_eq!((out.channels, out.height, out.width), (3, 512, 512));
    assert_eq!(a.inputs(), vec![a.find("feature"), a.find("view")]);
    a.check();

    let e = StackSpec::exp2code(&cfg);
    assert_eq!(e.layers[0].shape, LayerShape::linear(243, 256 * 8 * 8));
    let full = StackSpec::texavatars(&cfg);
    assert_eq!(full.layers.len(), 1 + 6 + 10);
    assert_eq!(full.outputs(), vec![full.find("geometry"), full.find("appearance")]);
    let (_, ranges, total) = full.param_layout();
    assert_eq!(ranges.last().unwrap().end, total);
    // Smaller R drops top layers.
    let small = StackSpec::geometry_decoder(&ModelConfig::paper(128));
    let chans: Vec<(usize, usize)> = small.layers.iter().map(|l| (l.shape.in_channels, l.shape.out_channels)).collect();
    assert_eq!(chans, [(256, 256), (256, 128), (128, 128), (128, 11)]);
    assert_eq!(StackSpec::appearance_decoder(&ModelConfig::paper(128)).layers.len(), 8);
}

#[test]
fn initialization_follows_the_design() {
    let shape = LayerShape::conv_transpose(32, 16, 4, 4);
    let p = init_layer(&shape, &mut SplitMix64::new(9));
    assert_eq!(p, init_layer(&shape, &mut SplitMix64::new(9)), "same seed, same parameters");
    assert_ne!(p, init_layer(&shape, &mut SplitMix64::new(10)));
    let v = &p[..shape.weight_len()];
    for block in v.chunks_exact(16) {
        for ky in 0..4 {
            for kx in 0..4 {
                assert_eq!(block[ky * 4 + kx], block[(ky & !1) * 4 + (kx & !1)], "stride phases equal");
            }
        }
    }
    let norm = v.iter().map(|&a| f64::from(a).powi(2)).sum::<f64>().sqrt() as f32;
    assert!(p[shape.gain_offset()..shape.bias_offset()].iter().all(|&g| g == norm), "g = ‖v‖_F");
    assert!(p[shape.bias_offset()..].iter().all(|&b| b == 0.0), "biases start at zero");
    // Glorot bound with the LeakyReLU(0.2) gain and taps = 16/4 for the transposed conv.
    let gain = (2.0f64 / 1.04).sqrt();
    let bound = gain * (2.0 / (48.0 * 4.0f64)).sqrt() * 3f64.sqrt();
    let max = v.iter().fold(0.0f32, |m, &a| m.max(a.abs()));
    assert!(f64::from(max) <= bound && f64::from(max) > 0.9 * bound, "max |v| = {max}, bound {bound}");
    let conv = LayerShape::conv3x3(7, 5, 3, 3, 1);
    let pc = init_layer(&conv, &mut SplitMix64::new(1));
    let bound = gain * (2.0 / (12.0 * 9.0f64)).sqrt() * 3f64.sqrt();
    assert!(pc[..conv.weight_len()].iter().all(|&a| f64::from(a.abs()) <= bound));
}

#[test]
#[should_panic(expected = "already written")]
fn writing_a_channel_twice_panics() {
    let mut s = StackSpec::new();
    let g = s.group("g", 1e-3);
    s.tensor("a", 2, 4, 4);
    s.tensor("b", 3, 8, 8);
    s.layer("one", LayerKind::ConvTranspose4x4, ("a", 0), 2, ("b", 0), 2, Activation::None, g);
    s.layer("two", LayerKind::ConvTranspose4x4, ("a", 0), 2, ("b", 1), 2, Activation::None, g);
    s.check();
}

#[test]
#[should_panic(expected = "outputs 8×8")]
fn a_mismatched_output_tensor_panics() {
    let mut s = StackSpec::new();
    let g = s.group("g", 1e-3);
    s.tensor("a", 2, 4, 4);
    s.tensor("b", 3, 9, 8);
    s.layer("one", LayerKind::ConvTranspose4x4, ("a", 0), 2, ("b", 0), 3, Activation::None, g);
}

/// A tiny decoder: code [8] → linear → [16][4][4] → transposed convs → [8][8][8] → [3][16][16].
fn tiny_decoder() -> StackSpec {
    let mut s = StackSpec::new();
    let g = s.group("decoder", 5e-3);
    s.tensor("code", 8, 1, 1);
    s.tensor("f0", 16, 4, 4);
    s.tensor("f1", 8, 8, 8);
    s.tensor("out", 3, 16, 16);
    let leaky = Activation::LeakyRelu(LEAKY_SLOPE);
    s.layer("linear", LayerKind::Linear, ("code", 0), 8, ("f0", 0), 256, leaky, g);
    s.layer("up0", LayerKind::ConvTranspose4x4, ("f0", 0), 16, ("f1", 0), 8, leaky, g);
    s.layer("up1", LayerKind::ConvTranspose4x4, ("f1", 0), 8, ("out", 0), 3, Activation::None, g);
    s
}

#[test]
fn a_tiny_decoder_overfits_one_target_with_adam() {
    let gpu = gpu();
    let stack = Stack::new(&gpu, tiny_decoder()).unwrap();
    stack.upload_params(&gpu, &stack.spec().initial_params(1)).unwrap();
    let mut rng = Rng::new(8);
    gpu.upload(stack.tensor("code"), 0, &rng.noise(8, 1.0)).unwrap();
    // A smooth target in [-1, 1].
    let target: Vec<f32> = (0..3 * 256)
        .map(|e| {
            let (c, y, x) = (e / 256, (e % 256) / 16, e % 16);
            ((x as f32 * 0.4 + c as f32).sin() * (y as f32 * 0.3 - c as f32).cos()) * 0.8
        })
        .collect();
    let target_buffer = Buffer::from_slice(&gpu, &target, MemoryKind::DeviceLocal, "target").unwrap();
    let n = stack.param_len();
    let zeros = vec![0.0f32; n];
    let m = Buffer::from_slice(&gpu, &zeros, MemoryKind::DeviceLocal, "adam m").unwrap();
    let v = Buffer::from_slice(&gpu, &zeros, MemoryKind::DeviceLocal, "adam v").unwrap();
    let adam = Adam::new(&gpu, AdamConfig::default()).unwrap();
    let sq = SqError::new(&gpu).unwrap();
    let groups = stack.adam_groups();
    let out = stack.tensor("out");
    let loss = |y: &[f32]| y.iter().zip(&target).map(|(a, b)| f64::from(a - b).powi(2)).sum::<f64>();
    let mut first = None;
    let steps = 400;
    for step in 1..=steps {
        let mut rec = gpu.recorder().unwrap();
        stack.record_forward(&mut rec);
        let y = (step == 1).then(|| rec.download(out).unwrap());
        sq.record(&mut rec, out, 0, &target_buffer, stack.tensor_grad("out"), target.len(), 2.0);
        stack.record_backward(&mut rec);
        adam.record_step(
            &mut rec,
            &AdamBuffers { params: &stack.params, grads: stack.grads(), m: &m, v: &v },
            &groups,
            step,
        );
        gpu.submit(rec).unwrap().wait().unwrap();
        if let Some(y) = y {
            first = Some(loss(&y.read()));
        }
    }
    let mut rec = gpu.recorder().unwrap();
    stack.record_forward(&mut rec);
    let y = rec.download(out).unwrap();
    gpu.submit(rec).unwrap().wait().unwrap();
    let (first, last) = (first.unwrap(), loss(&y.read()));
    assert!(
        last.is_finite() && last * 100.0 <= first,
        "loss {first} → {last} after {steps} Adam steps: fell only {:.1}×",
        first / last
    );
    eprintln!("tiny decoder: loss {first:.4} → {last:.6} ({:.0}× lower) after {steps} steps", first / last);
}
