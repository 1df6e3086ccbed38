//! Weight-normalized linear, 3×3 conv (stride 1 and 2) and 4×4 transposed conv, forward and
//! adjoint: the shared PyTorch reference vectors, the float64 CPU reference at odd sizes
//! (1×1 maps, odd H/W, channel counts 1, 3, 7 and past the 256-wide linear block, both
//! reduction layouts of the gain and bias gradients, tensors at odd offsets inside guard bands of
//! canary NaNs (no read or write outside a tensor, even inside its buffer), accumulation
//! into `d_x`), past one implicit-GEMM tile (several channel blocks and stages, weight gradients
//! in several chunks) and with the tiles of tighter device limits, bit-identical gradients run
//! to run, central finite differences of the CPU adjoint and of the GPU adjoint, and caller-bug
//! panics.

use engine::kernels::nn::cpu::{layer_backward_cpu, layer_forward_cpu};
use engine::kernels::nn::gemm::DeviceLimits;
use engine::kernels::nn::layer::{at, Backward, Forward, WnLayers};
use engine::kernels::nn::{Activation, LayerShape, LEAKY_SLOPE};
use engine::{Buffer, LoadPath};
use texavatars_tests::{
    alloc, assert_close, f32s, f64s, gpu, gpu_and, record_and_read, record_unsubmitted, upload, Gpu, Reference, Rng,
};

const LEAKY: Activation = Activation::LeakyRelu(LEAKY_SLOPE);

struct Outputs {
    y: Vec<f32>,
    d_x: Vec<f32>,
    d_params: Vec<f32>,
}

/// A NaN with a payload no arithmetic produces: the guard bands' canary.
const CANARY: u32 = 0x7fc0_dead;

/// Canary floats on each side of a tensor: at least its own length (and 1024; a multiple of 4, so
/// the odd offsets `run` picks stay odd and misaligned for vec4 access), so that any
/// offset, stride or bounds mistake of a kernel that lands within one tensor length of the
/// tensor reads a NaN (and poisons the compared results) or overwrites a canary (checked by
/// [`assert_guards_intact`]). Inside the buffer, so this sees what GPU-assisted validation
/// cannot: accesses past a tensor that stay inside its buffer.
fn guard_len(len: usize) -> usize {
    len.max(1024).next_multiple_of(4)
}

/// A buffer holding `data` at `offset + guard_len(len)`, canaries elsewhere; returns the
/// buffer and the tensor's element offset.
fn buffer_at(gpu: &Gpu, data: &[f32], offset: usize, name: &str) -> (Buffer<f32>, usize) {
    let guard = guard_len(data.len());
    let mut padded = vec![f32::from_bits(CANARY); offset + guard];
    padded.extend_from_slice(data);
    padded.extend(std::iter::repeat_n(f32::from_bits(CANARY), guard));
    (upload(gpu, &padded, name), offset + guard)
}

/// Panics unless everything outside `[at, at + len)` of `values` still holds the canary.
fn assert_guards_intact(what: &str, values: &[f32], at: usize, len: usize) {
    let outside = values[..at].iter().chain(&values[at + len..]).enumerate();
    if let Some((i, v)) = outside.map(|(i, v)| (i, v.to_bits())).find(|&(_, v)| v != CANARY) {
        let i = if i < at { i as isize - at as isize } else { (i - at + len) as isize };
        panic!("{what}: a kernel wrote {:?} at element {i} relative to the tensor (length {len})", f32::from_bits(v));
    }
}

/// Runs forward and backward with every tensor at an odd offset inside guard bands of canary
/// NaNs, so an offset or bounds mistake shows as NaN in the results or as an overwritten canary.
/// `d_x_prior` (if any) is accumulated into.
#[allow(clippy::too_many_arguments)]
fn run(
    gpu: &Gpu,
    layers: &WnLayers,
    shape: &LayerShape,
    act: Activation,
    x: &[f32],
    params: &[f32],
    d_y: &[f32],
    d_x_prior: Option<&[f32]>,
) -> Outputs {
    let (xb, ox) = buffer_at(gpu, x, 3, "x");
    let (pb, op) = buffer_at(gpu, params, 7, "params");
    let (gb, og) = buffer_at(gpu, &vec![f32::NAN; params.len()], 7, "grads");
    let (yb, oy) = buffer_at(gpu, &vec![f32::NAN; shape.output_len()], 5, "y");
    let (dyb, ody) = buffer_at(gpu, d_y, 5, "d_y");
    let (sb, os) = buffer_at(gpu, &vec![f32::NAN; shape.state_len()], 11, "state");
    let (dxb, od) = buffer_at(gpu, d_x_prior.unwrap_or(&vec![f32::NAN; x.len()]), 13, "d_x");
    let scratch = alloc(gpu, WnLayers::scratch_requirements(shape).max(1), "scratch");
    let [y, dx, dp, state, xs, ps, dys] = record_and_read(gpu, [&yb, &dxb, &gb, &sb, &xb, &pb, &dyb], |rec| {
        let forward = Forward { x: at(&xb, ox), y: at(&yb, oy), params: at(&pb, op), state: at(&sb, os) };
        layers.record_forward(rec, shape, act, &forward);
        let backward = Backward {
            x: at(&xb, ox),
            y: at(&yb, oy),
            d_y: at(&dyb, ody),
            d_x: Some(at(&dxb, od)),
            accumulate_d_x: d_x_prior.is_some(),
            params: at(&pb, op),
            grads: at(&gb, og),
            state: at(&sb, os),
            scratch: &scratch,
        };
        layers.record_backward(rec, shape, act, &backward);
    });
    let tensors = [
        ("y", &y, oy, shape.output_len()),
        ("d_x", &dx, od, x.len()),
        ("grads", &dp, og, params.len()),
        ("weight-norm state", &state, os, shape.state_len()),
        ("x", &xs, ox, x.len()),
        ("params", &ps, op, params.len()),
        ("d_y", &dys, ody, d_y.len()),
    ];
    for (what, values, at, len) in tensors {
        assert_guards_intact(&format!("{shape:?} {what}"), values, at, len);
    }
    let cut = |v: &[f32], off: usize, n: usize| v[off..off + n].to_vec();
    Outputs { y: cut(&y, oy, shape.output_len()), d_x: cut(&dx, od, x.len()), d_params: cut(&dp, og, params.len()) }
}

fn cat(parts: &[&[f32]]) -> Vec<f32> {
    parts.iter().flat_map(|p| p.iter().copied()).collect()
}

/// `[d_v | d_g | d_b]` of the layer from the reference file.
fn check_reference(file: &str, shape: LayerShape, suffix: &str, y_name: &str) {
    let reference = Reference::open(file);
    let t = |name: &str| reference.f32(name);
    let params = cat(&[&t("v"), &t("g"), &t("bias")]);
    let (gpu, layers) = gpu_and(WnLayers::new);
    let out = run(&gpu, &layers, &shape, LEAKY, &t("x"), &params, &t(&format!("d_y{suffix}")), None);
    assert_close(&format!("{file}{suffix} y"), &out.y, &t(y_name), 1e-5, 1e-4);
    assert_close(&format!("{file}{suffix} d_x"), &out.d_x, &t(&format!("d_x{suffix}")), 1e-4, 1e-3);
    let want = cat(&[&t(&format!("d_v{suffix}")), &t(&format!("d_g{suffix}")), &t(&format!("d_bias{suffix}"))]);
    assert_close(&format!("{file}{suffix} d_v|d_g|d_bias"), &out.d_params, &want, 1e-4, 1e-3);
    // The CPU reference must agree with PyTorch too.
    let cpu_y = layer_forward_cpu(&shape, LEAKY, &f64s(&t("x")), &f64s(&params));
    assert_close(&format!("{file}{suffix} CPU y"), &f32s(&cpu_y), &t(y_name), 1e-5, 1e-4);
    let cpu = layer_backward_cpu(&shape, LEAKY, &f64s(&t("x")), &f64s(&params), &f64s(&t(&format!("d_y{suffix}"))));
    assert_close(&format!("{file}{suffix} CPU d_x"), &f32s(&cpu.d_x), &t(&format!("d_x{suffix}")), 1e-4, 1e-3);
    assert_close(&format!("{file}{suffix} CPU d_params"), &f32s(&cpu.d_params), &want, 1e-4, 1e-3);
}

#[test]
fn linear_matches_the_reference_vectors() {
    check_reference("linear_wn", LayerShape::linear(243, 64), "", "y");
}

#[test]
fn conv3x3_matches_the_reference_vectors_at_both_strides() {
    check_reference("conv2d_wn", LayerShape::conv3x3(7, 4, 9, 8, 1), "_s1", "y_s1");
    check_reference("conv2d_wn", LayerShape::conv3x3(7, 4, 9, 8, 2), "_s2", "y_s2");
}

#[test]
fn conv_transpose_matches_the_reference_vectors() {
    check_reference("conv_transpose_wnub", LayerShape::conv_transpose(6, 5, 4, 5), "", "y");
}

fn random(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.unit() * 2.0 - 1.0).collect()
}

fn check_cpu(gpu: &Gpu, layers: &WnLayers, shape: LayerShape, act: Activation, rng: &mut Rng, accumulate: bool) {
    let x = random(rng, shape.input_len());
    let mut params = random(rng, shape.param_len());
    // Gains of either sign and away from zero, like trained ones.
    for g in &mut params[shape.gain_offset()..shape.bias_offset()] {
        *g *= 2.0;
    }
    let d_y = random(rng, shape.output_len());
    let prior = accumulate.then(|| random(rng, x.len()));
    let out = run(gpu, layers, &shape, act, &x, &params, &d_y, prior.as_deref());
    let want_y = layer_forward_cpu(&shape, act, &f64s(&x), &f64s(&params));
    let want = layer_backward_cpu(&shape, act, &f64s(&x), &f64s(&params), &f64s(&d_y));
    let mut want_dx = want.d_x.clone();
    if let Some(p) = &prior {
        want_dx.iter_mut().zip(p).for_each(|(a, &b)| *a += f64::from(b));
    }
    let what = format!("{shape:?} {act:?}");
    assert_close(&format!("{what}: y"), &out.y, &f32s(&want_y), 1e-5, 1e-4);
    assert_close(&format!("{what}: d_x"), &out.d_x, &f32s(&want_dx), 1e-4, 1e-3);
    assert_close(&format!("{what}: d_params"), &out.d_params, &f32s(&want.d_params), 1e-4, 1e-3);
}

#[test]
fn layers_match_the_cpu_reference_at_odd_sizes() {
    let (gpu, layers) = gpu_and(WnLayers::new);
    let mut rng = Rng::new(6);
    for (cin, cout) in [(1, 1), (3, 7), (7, 3), (9, 17)] {
        for (h, w) in [(1, 1), (1, 5), (7, 3), (9, 10), (17, 9)] {
            for stride in [1, 2] {
                check_cpu(&gpu, &layers, LayerShape::conv3x3(cin, cout, h, w, stride), LEAKY, &mut rng, false);
            }
            check_cpu(&gpu, &layers, LayerShape::conv_transpose(cin, cout, h, w), LEAKY, &mut rng, false);
        }
    }
    // No activation, accumulation into d_x, and a weight gradient split into several chunks.
    check_cpu(&gpu, &layers, LayerShape::conv3x3(5, 4, 37, 35, 1), Activation::None, &mut rng, true);
    check_cpu(&gpu, &layers, LayerShape::conv_transpose(4, 3, 19, 21), Activation::None, &mut rng, true);
    // Per-channel reductions long enough for one workgroup per channel (≥ 512 weights per
    // output channel; ≥ 512 pixels per tied bias).
    check_cpu(&gpu, &layers, LayerShape::conv_transpose(40, 3, 3, 3), LEAKY, &mut rng, false);
    check_cpu(&gpu, &layers, LayerShape::conv3x3(60, 9, 24, 23, 1), LEAKY, &mut rng, false);
    for (i, o) in [(1, 1), (3, 7), (243, 64), (300, 257), (7, 600), (70, 1100), (600, 5)] {
        check_cpu(&gpu, &layers, LayerShape::linear(i, o), LEAKY, &mut rng, false);
    }
    check_cpu(&gpu, &layers, LayerShape::linear(5, 9), Activation::None, &mut rng, true);
}

#[test]
fn layers_match_the_cpu_reference_past_one_gemm_tile() {
    // Several channel blocks (with and without two per workgroup), input-channel stages with a
    // remainder, outputs narrower than a block, images over several tiles in both axes and not
    // multiples of them, and weight gradients split into several chunks of rows.
    let (gpu, layers) = gpu_and(WnLayers::new);
    let mut rng = Rng::new(17);
    for shape in [
        LayerShape::conv3x3(40, 70, 19, 37, 1),
        LayerShape::conv3x3(33, 64, 23, 21, 2),
        LayerShape::conv_transpose(36, 66, 9, 11),
        LayerShape::conv_transpose(64, 3, 17, 33),
        LayerShape::conv3x3(5, 11, 70, 3, 1),
        LayerShape::conv3x3(3, 5, 100, 90, 1),
        LayerShape::conv_transpose(3, 2, 70, 65),
    ] {
        check_cpu(&gpu, &layers, shape, LEAKY, &mut rng, true);
    }
}

#[test]
fn other_devices_tiles_match_the_cpu_reference() {
    // Tiles chosen for tighter limits than this device's: a small shared-memory budget (stages
    // of fewer channels, shorter tiles), workgroups of two subgroups, and the register blocks
    // of the other kind of device. 16 KiB is the least
    // shared memory Vulkan allows; 4 KiB goes further, but a 32- or 64-lane subgroup's
    // one-input-channel-per-lane weight-gradient stage needs more than that, so wide subgroups
    // are held to Vulkan's minimum.
    let gpu = gpu();
    let device = DeviceLimits::of(&gpu);
    let mut rng = Rng::new(23);
    let smallest = if device.subgroup_size >= 32 { 16384 } else { 4096 };
    for limits in [
        DeviceLimits { max_shared_bytes: 16384, ..device },
        DeviceLimits { max_invocations: 2 * device.subgroup_size, ..device },
        DeviceLimits { max_shared_bytes: smallest, max_invocations: 2 * device.subgroup_size, ..device },
        // The other kind of device's register blocks and kernels (4 × 32, staged in shared memory,
        // here on a CPU driver; 16 × 8 fetched through texel buffers on a GPU).
        DeviceLimits { loads_per_lane: !device.loads_per_lane, load_path: device.load_path.other(), ..device },
        // This device's register blocks with the other kernels.
        DeviceLimits { load_path: device.load_path.other(), ..device },
        // Texel views of at most 4096 texels: passes with a buffer past that (buffers are bound
        // whole) take the staged kernels, the others the fetch ones.
        DeviceLimits { max_texel_elements: 4096, ..device },
    ] {
        let layers = WnLayers::with_limits(&gpu, limits).unwrap();
        for shape in [
            LayerShape::conv3x3(20, 34, 13, 18, 1),
            LayerShape::conv3x3(9, 12, 15, 14, 2),
            LayerShape::conv_transpose(18, 40, 7, 9),
        ] {
            check_cpu(&gpu, &layers, shape, LEAKY, &mut rng, false);
        }
    }
}

/// Random x, parameters and d_y of `shape`.
fn random_case(rng: &mut Rng, shape: &LayerShape) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let x = random(rng, shape.input_len());
    let params = random(rng, shape.param_len());
    let d_y = random(rng, shape.output_len());
    (x, params, d_y)
}

/// Runs one random case of `shape` with both `layers` and asserts the same bits of y and every
/// gradient.
fn assert_same_bits(gpu: &Gpu, layers: [&WnLayers; 2], shape: &LayerShape, rng: &mut Rng, case: &str) {
    let (x, params, d_y) = random_case(rng, shape);
    let [a, b] = layers.map(|l| run(gpu, l, shape, LEAKY, &x, &params, &d_y, None));
    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.y), bits(&b.y), "{case}: y differs");
    assert_eq!(bits(&a.d_x), bits(&b.d_x), "{case}: d_x differs");
    assert_eq!(bits(&a.d_params), bits(&b.d_params), "{case}: d_params differ");
}

#[test]
fn gradients_are_bit_identical_run_to_run() {
    let (gpu, layers) = gpu_and(WnLayers::new);
    let mut rng = Rng::new(29);
    for shape in
        [LayerShape::conv3x3(6, 7, 100, 90, 1), LayerShape::conv_transpose(5, 4, 70, 65), LayerShape::linear(30, 40)]
    {
        assert_same_bits(&gpu, [&layers, &layers], &shape, &mut rng, &format!("{shape:?}, between runs"));
    }
}

#[test]
fn fetch_and_staged_kernels_agree_bit_for_bit() {
    // The fetch kernels sum in the staged kernels' order, so with the same tiles the outputs and
    // every gradient are the same bits; odd sizes and channel counts, both strides, the
    // transposed conv, both register-block shapes, and more than one tile and weight chunk.
    let gpu = gpu();
    let device = DeviceLimits::of(&gpu);
    let mut rng = Rng::new(31);
    for loads_per_lane in [true, false] {
        let limits = |load_path| DeviceLimits { loads_per_lane, load_path, ..device };
        let fetch = WnLayers::with_limits(&gpu, limits(LoadPath::Fetch)).unwrap();
        let staged = WnLayers::with_limits(&gpu, limits(LoadPath::Staged)).unwrap();
        for shape in [
            LayerShape::conv3x3(13, 11, 37, 41, 1),
            LayerShape::conv3x3(9, 7, 30, 27, 2),
            LayerShape::conv_transpose(11, 6, 19, 23),
            LayerShape::conv3x3(5, 3, 70, 90, 1),
        ] {
            let case = format!("{shape:?}, loads per lane {loads_per_lane}");
            assert_same_bits(&gpu, [&fetch, &staged], &shape, &mut rng, &case);
        }
    }
}

/// Loss `Σ d_y·y` of the CPU forward.
fn loss(shape: &LayerShape, act: Activation, x: &[f64], params: &[f64], d_y: &[f64]) -> f64 {
    layer_forward_cpu(shape, act, x, params).iter().zip(d_y).map(|(a, b)| a * b).sum()
}

#[test]
fn adjoints_match_central_finite_differences() {
    let (gpu, layers) = gpu_and(WnLayers::new);
    let mut rng = Rng::new(61);
    let shapes = [
        LayerShape::linear(6, 5),
        LayerShape::conv3x3(3, 4, 5, 6, 1),
        LayerShape::conv3x3(3, 2, 6, 5, 2),
        LayerShape::conv_transpose(3, 2, 3, 4),
    ];
    for shape in shapes {
        let (x, params, d_y) = random_case(&mut rng, &shape);
        let (x64, p64, d64) = (f64s(&x), f64s(&params), f64s(&d_y));
        let cpu = layer_backward_cpu(&shape, LEAKY, &x64, &p64, &d64);
        let gpu_out = run(&gpu, &layers, &shape, LEAKY, &x, &params, &d_y, None);
        let h = 1e-6;
        // A pre-activation within h·(Lipschitz bound) of 0 makes the difference straddle the
        // LeakyReLU kink; such entries are skipped and counted.
        let mut straddles = 0;
        let mut check = |what: &str, index: usize, fd: f64, cpu: f64, gpu: f32, kink: bool| {
            if kink {
                straddles += 1;
                return;
            }
            assert!(
                (cpu - fd).abs() <= 1e-6 + 1e-5 * fd.abs(),
                "{shape:?} {what}[{index}]: CPU adjoint {cpu}, finite difference {fd}"
            );
            assert!(
                (f64::from(gpu) - fd).abs() <= 1e-4 + 1e-3 * fd.abs(),
                "{shape:?} {what}[{index}]: GPU adjoint {gpu}, finite difference {fd}"
            );
        };
        let near_kink = |xs: &[f64], ps: &[f64]| {
            let pre = engine::kernels::nn::cpu::preactivation_cpu(&shape, xs, ps);
            pre.iter().any(|p| p.abs() < 1e-4)
        };
        for i in 0..x.len() {
            let mut plus = x64.clone();
            plus[i] += h;
            let mut minus = x64.clone();
            minus[i] -= h;
            let fd = (loss(&shape, LEAKY, &plus, &p64, &d64) - loss(&shape, LEAKY, &minus, &p64, &d64)) / (2.0 * h);
            check("d_x", i, fd, cpu.d_x[i], gpu_out.d_x[i], near_kink(&plus, &p64) || near_kink(&minus, &p64));
        }
        for i in 0..params.len() {
            let mut plus = p64.clone();
            plus[i] += h;
            let mut minus = p64.clone();
            minus[i] -= h;
            let fd = (loss(&shape, LEAKY, &x64, &plus, &d64) - loss(&shape, LEAKY, &x64, &minus, &d64)) / (2.0 * h);
            check(
                "d_params",
                i,
                fd,
                cpu.d_params[i],
                gpu_out.d_params[i],
                near_kink(&x64, &plus) || near_kink(&x64, &minus),
            );
        }
        assert!(straddles <= (x.len() + params.len()) / 10, "{shape:?}: {straddles} entries straddle the kink");
    }
}

#[test]
#[should_panic(expected = "wrote")]
fn an_overwritten_canary_is_caught() {
    let mut values = vec![f32::from_bits(CANARY); 10];
    values[3..5].copy_from_slice(&[1.0, 2.0]);
    values[7] = 0.0;
    assert_guards_intact("canary check", &values, 3, 2);
}

#[test]
#[should_panic(expected = "every size must be positive")]
fn zero_channels_panic() {
    let _ = LayerShape::conv3x3(0, 4, 5, 5, 1);
}

#[test]
#[should_panic(expected = "stride must be 1 or 2")]
fn bad_stride_panics() {
    let _ = LayerShape::conv3x3(2, 4, 5, 5, 3);
}

#[test]
#[should_panic(expected = "overflow")]
fn short_output_buffer_panics() {
    record_unsubmitted(|gpu, rec| {
        let layers = WnLayers::new(gpu).unwrap();
        let shape = LayerShape::conv_transpose(2, 3, 4, 4);
        let big = alloc(gpu, shape.param_len() + shape.state_len() + shape.input_len(), "big");
        let small = alloc(gpu, shape.output_len() - 1, "short y");
        let forward = Forward { x: at(&big, 0), y: at(&small, 0), params: at(&big, 0), state: at(&big, 0) };
        layers.record_forward(rec, &shape, LEAKY, &forward);
    });
}
