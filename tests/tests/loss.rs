//! Photometric loss (L1 + SSIM) forward and adjoint: the shared SSIM reference vectors, central
//! finite differences of the float64 CPU adjoint, GPU against the CPU reference at edge sizes
//! (1×1, single rows and columns, odd sizes, past one tile, C = 1 and 3, the paper's 550×802,
//! past 65,535 tiles, flat white and black regions), identical images, bit-reproducibility,
//! accumulation into the gradient and its scale, and caller bugs. Gradients are compared
//! scaled by `n` (via the gradient scale), so the README's absolute tolerance bites.

use engine::kernels::loss::l1::l1_backward_cpu;
use engine::kernels::loss::photometric::{
    photometric_backward_cpu, photometric_cpu, GradMode, GradOutput, LossImages, PhotometricLoss,
};
use engine::kernels::loss::ssim::{ssim_backward_cpu, ssim_cpu};
use engine::kernels::loss::{ImageShape, LossValues, LossWeights, LOSS_VALUES};
use engine::{Buffer, Recorder};
use texavatars_tests::{
    alloc, assert_close, f32s as to32, f64s as to64, gpu_and, record_and_read, record_unsubmitted, upload, Gpu,
    Reference, Rng,
};

/// A target in [0, 1) and a correlated rendering of it (as during training), with every 97th
/// pixel exactly equal to the target so the `sign(0) = 0` case is exercised.
fn image_pair(shape: ImageShape, rng: &mut Rng) -> (Vec<f32>, Vec<f32>) {
    let target: Vec<f32> = (0..shape.len()).map(|_| rng.unit()).collect();
    let image = target
        .iter()
        .enumerate()
        .map(|(i, &t)| if i % 97 == 3 { t } else { (t + 0.3 * (rng.unit() - 0.5)).clamp(0.0, 1.0) })
        .collect();
    (image, target)
}

/// One evaluation on the GPU.
struct Case<'a> {
    image: &'a [f32],
    target: &'a [f32],
    shape: ImageShape,
    weights: LossWeights,
    scale: f32,
    /// `Some(initial)`: accumulate into a gradient buffer holding `initial`.
    accumulate_onto: Option<&'a [f32]>,
}

impl<'a> Case<'a> {
    fn new(image: &'a [f32], target: &'a [f32], shape: ImageShape) -> Self {
        Self { image, target, shape, weights: LossWeights::default(), scale: 1.0, accumulate_onto: None }
    }
}

struct Outcome {
    values: LossValues<f32>,
    grad: Vec<f32>,
}

/// The loss's buffers on the GPU: the images, its scratch and values, and the gradient.
struct LossBuffers {
    image: Buffer<f32>,
    target: Buffer<f32>,
    shape: ImageShape,
    scratch: Buffer<f32>,
    values: Buffer<f32>,
    grad: Buffer<f32>,
}

impl LossBuffers {
    /// The gradient starts as `initial` where given (else noise).
    fn new(
        gpu: &Gpu,
        loss: &PhotometricLoss,
        image: &[f32],
        target: &[f32],
        shape: ImageShape,
        initial: Option<&[f32]>,
    ) -> Self {
        Self {
            image: upload(gpu, image, "image"),
            target: upload(gpu, target, "target"),
            shape,
            scratch: alloc(gpu, loss.scratch_requirements(shape), "loss scratch"),
            values: alloc(gpu, LOSS_VALUES, "loss values"),
            grad: initial.map_or_else(|| alloc(gpu, shape.len(), "grad"), |initial| upload(gpu, initial, "grad")),
        }
    }

    fn images(&self) -> LossImages<'_> {
        LossImages { image: &self.image, target: &self.target, shape: self.shape }
    }
}

fn run(gpu: &Gpu, loss: &PhotometricLoss, case: &Case<'_>) -> Outcome {
    let b = LossBuffers::new(gpu, loss, case.image, case.target, case.shape, case.accumulate_onto);
    let mode = if case.accumulate_onto.is_some() { GradMode::Accumulate } else { GradMode::Overwrite };
    let [v, g] = record_and_read(gpu, [&b.values, &b.grad], |rec| {
        loss.record_loss_and_grad(
            rec,
            b.images().pass(case.weights, &b.scratch),
            &b.values,
            GradOutput { grad: &b.grad, scale: case.scale, mode },
        )
    });
    Outcome { values: LossValues::from_slice(&v), grad: g }
}

/// GPU against the float64 CPU reference; the gradient is scaled by `n` so its elements are
/// O(1) and the README's absolute tolerance does not swamp them.
fn check_against_cpu(gpu: &Gpu, loss: &PhotometricLoss, shape: ImageShape, weights: LossWeights, seed: u64) -> Outcome {
    let mut rng = Rng::new(seed);
    let (image, target) = image_pair(shape, &mut rng);
    let n = shape.len() as f32;
    let out = run(gpu, loss, &Case { weights, scale: n, ..Case::new(&image, &target, shape) });
    let (x, t) = (to64(&image), to64(&target));
    let want = photometric_cpu(&x, &t, shape, weights);
    let what = format!("{shape:?}, {weights:?}");
    let got = out.values;
    assert_close(
        &format!("[loss, l1, ssim, mse] at {what}"),
        &[got.loss, got.l1, got.ssim, got.mse],
        &to32(&[want.loss, want.l1, want.ssim, want.mse]),
        1e-5,
        1e-4,
    );
    let want_grad: Vec<f64> =
        photometric_backward_cpu(&x, &t, shape, weights).iter().map(|g| g * f64::from(n)).collect();
    assert_close(&format!("n · dL/dx at {what}"), &out.grad, &to32(&want_grad), 1e-4, 1e-3);
    out
}

#[test]
fn ssim_matches_the_reference_vectors() {
    let reference = Reference::open("ssim");
    let (image, dims) = reference.f32_shaped("image");
    let (target, want_ssim, want_d) = (reference.f32("target"), reference.f32("ssim"), reference.f32("d_image"));
    let shape = ImageShape { channels: dims[0], height: dims[1], width: dims[2] };
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    // L = 1 − SSIM with scale −1 makes the gradient d ssim / d image.
    let weights = LossWeights { l1: 0.0, ssim: 1.0 };
    let out = run(&gpu, &loss, &Case { weights, scale: -1.0, ..Case::new(&image, &target, shape) });
    assert_close("ssim", &[out.values.ssim], &want_ssim, 1e-5, 1e-4);
    assert_close("loss = 1 − ssim", &[out.values.loss], &[1.0 - want_ssim[0]], 1e-5, 1e-4);
    assert_close("d_image", &out.grad, &want_d, 1e-4, 1e-3);
    // The elements of d_image are ~1/n, below the absolute tolerance: compare n · d_image too.
    let n = shape.len() as f32;
    let scaled = run(&gpu, &loss, &Case { weights, scale: -n, ..Case::new(&image, &target, shape) });
    assert_close("n · d_image", &scaled.grad, &want_d.iter().map(|d| d * n).collect::<Vec<_>>(), 1e-4, 1e-3);
    // The float64 CPU reference agrees far more tightly.
    let (x, t) = (to64(&image), to64(&target));
    assert!(
        (ssim_cpu(&x, &t, shape) - f64::from(want_ssim[0])).abs() < 1e-6,
        "CPU ssim {} vs reference {}",
        ssim_cpu(&x, &t, shape),
        want_ssim[0]
    );
    let cpu_d = ssim_backward_cpu(&x, &t, shape);
    assert_close(
        "CPU n · d_image",
        &to32(&cpu_d.iter().map(|d| d * f64::from(n)).collect::<Vec<_>>()),
        &want_d.iter().map(|d| d * n).collect::<Vec<_>>(),
        1e-6,
        1e-5,
    );
}

#[test]
fn cpu_adjoint_matches_central_finite_differences() {
    let mut rng = Rng::new(5);
    // Smaller than the window in both directions, and one case larger than it.
    for shape in [
        ImageShape { channels: 1, height: 1, width: 1 },
        ImageShape::rgb(9, 13),
        ImageShape { channels: 2, height: 17, width: 6 },
    ] {
        let target: Vec<f64> = (0..shape.len()).map(|_| f64::from(rng.unit())).collect();
        // |x − t| ≥ 0.01 keeps every L1 term away from its kink at 0.
        let image: Vec<f64> = target
            .iter()
            .map(|&t| {
                let d = 0.01 + 0.2 * f64::from(rng.unit());
                if rng.unit() < 0.5 {
                    t + d
                } else {
                    t - d
                }
            })
            .collect();
        let weights = LossWeights { l1: 0.8, ssim: 0.2 };
        let adjoint = photometric_backward_cpu(&image, &target, shape, weights);
        let h = 1e-6;
        for i in 0..shape.len() {
            let at = |delta: f64| {
                let mut x = image.clone();
                x[i] += delta;
                photometric_cpu(&x, &target, shape, weights).loss
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!(
                (fd - adjoint[i]).abs() <= 1e-9 + 1e-6 * fd.abs(),
                "{shape:?} element {i}: adjoint {}, finite difference {fd}",
                adjoint[i]
            );
        }
    }
}

#[test]
fn l1_gradient_of_equal_pixels_is_zero() {
    let g = l1_backward_cpu(&[0.5, 0.25, 0.75], &[0.5, 0.5, 0.5]);
    assert_eq!(g, vec![0.0, -1.0 / 3.0, 1.0 / 3.0]);
}

#[test]
fn gpu_matches_cpu_at_edge_sizes() {
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    let shapes = [
        (1, 1, 1),
        (3, 1, 1),
        (1, 1, 17),
        (3, 13, 1),
        (1, 16, 16),
        (3, 17, 33),
        (1, 40, 41),
        (3, 31, 47),
        (3, 64, 80),
        (2, 100, 7),
    ];
    let weights = [
        LossWeights::default(),
        LossWeights { l1: 0.5, ssim: 1.5 },
        LossWeights { l1: 0.0, ssim: 1.0 },
        LossWeights { l1: 1.0, ssim: 0.0 },
    ];
    for (i, &(channels, height, width)) in shapes.iter().enumerate() {
        check_against_cpu(
            &gpu,
            &loss,
            ImageShape { channels, height, width },
            weights[i % weights.len()],
            100 + i as u64,
        );
    }
}

/// A white background (as the training renders use) and a black band around a textured
/// square: in the flat regions `σ² = G∗x² − μ²` cancels almost completely, `C2` (and in the
/// black band `C1`) dominates the denominators, and the SSIM adjoint is a difference of terms
/// ~1/C2 unless the kernel is written to avoid it.
#[test]
fn flat_white_and_black_regions_match_cpu() {
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    let shape = ImageShape::rgb(70, 90);
    let mut rng = Rng::new(29);
    let mut target = vec![1.0f32; shape.len()];
    let mut image = vec![1.0f32; shape.len()];
    for c in 0..3 {
        for y in 0..shape.height {
            for x in 0..shape.width {
                let i = (c * shape.height + y) * shape.width + x;
                if x >= 75 {
                    target[i] = 0.0;
                    image[i] = if y % 5 == 0 { 2e-3 * rng.unit() } else { 0.0 };
                } else if (20..50).contains(&y) && (30..60).contains(&x) {
                    target[i] = rng.unit();
                    image[i] = (target[i] + 0.2 * (rng.unit() - 0.5)).clamp(0.0, 1.0);
                } else if x % 7 == 0 {
                    // A faint rendering error on the background.
                    image[i] = 1.0 - 1e-3 * rng.unit();
                }
            }
        }
    }
    let n = shape.len() as f32;
    let out = run(&gpu, &loss, &Case { scale: n, ..Case::new(&image, &target, shape) });
    let (x, t) = (to64(&image), to64(&target));
    let want = photometric_cpu(&x, &t, shape, LossWeights::default());
    let got = out.values;
    assert_close(
        "[loss, l1, ssim, mse]",
        &[got.loss, got.l1, got.ssim, got.mse],
        &to32(&[want.loss, want.l1, want.ssim, want.mse]),
        1e-5,
        1e-4,
    );
    let want_grad: Vec<f64> =
        photometric_backward_cpu(&x, &t, shape, LossWeights::default()).iter().map(|g| g * f64::from(n)).collect();
    assert_close("n · dL/dx", &out.grad, &to32(&want_grad), 1e-4, 1e-3);
}

#[test]
fn paper_sized_image_matches_cpu_and_is_bit_reproducible() {
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    let shape = ImageShape::rgb(802, 550);
    let first = check_against_cpu(&gpu, &loss, shape, LossWeights::default(), 7);
    let mut rng = Rng::new(7);
    let (image, target) = image_pair(shape, &mut rng);
    let second = run(&gpu, &loss, &Case { scale: shape.len() as f32, ..Case::new(&image, &target, shape) });
    let bits = |v: &LossValues<f32>| [v.loss, v.l1, v.ssim, v.mse].map(f32::to_bits);
    assert_eq!(bits(&first.values), bits(&second.values), "loss values differ between two runs");
    assert!(
        first.grad.iter().zip(&second.grad).all(|(a, b)| a.to_bits() == b.to_bits()),
        "gradients differ between two runs"
    );
}

#[test]
fn more_than_65535_tiles() {
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    // 16 rows of 65,537 tiles: the tile passes are tiled into a 2-D grid and the reduction
    // sums more partials than one grid row holds.
    let shape = ImageShape { channels: 1, height: 16, width: 16 * 65_536 + 1 };
    assert!(PhotometricLoss::tile_count(shape) > 65_535);
    check_against_cpu(&gpu, &loss, shape, LossWeights::default(), 11);
}

#[test]
fn identical_images_have_zero_loss() {
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    let mut rng = Rng::new(3);
    for shape in [ImageShape::rgb(37, 53), ImageShape { channels: 1, height: 1, width: 1 }] {
        let (image, _) = image_pair(shape, &mut rng);
        let out = run(&gpu, &loss, &Case { scale: shape.len() as f32, ..Case::new(&image, &image, shape) });
        let v = out.values;
        assert_eq!((v.loss, v.l1, v.ssim, v.mse), (0.0, 0.0, 1.0, 0.0), "{shape:?}");
        // d = x − t is 0 everywhere, so every term of the adjoint is exactly 0.
        assert!(out.grad.iter().all(|&g| g == 0.0), "{shape:?}: nonzero gradient at identical images");
    }
}

#[test]
fn accumulate_adds_to_the_gradient_and_scale_multiplies_it() {
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    let shape = ImageShape::rgb(29, 35);
    let mut rng = Rng::new(17);
    let (image, target) = image_pair(shape, &mut rng);
    let initial: Vec<f32> = (0..shape.len()).map(|_| rng.unit() - 0.5).collect();
    let scale = 3.5;
    let plain = run(&gpu, &loss, &Case { scale, ..Case::new(&image, &target, shape) });
    let summed =
        run(&gpu, &loss, &Case { scale, accumulate_onto: Some(&initial), ..Case::new(&image, &target, shape) });
    for (i, ((&s, &p), &a)) in summed.grad.iter().zip(&plain.grad).zip(&initial).enumerate() {
        assert_eq!(s.to_bits(), (a + p).to_bits(), "element {i}: accumulated {s}, initial {a} + gradient {p}");
    }
    let want: Vec<f64> = photometric_backward_cpu(&to64(&image), &to64(&target), shape, LossWeights::default())
        .iter()
        .map(|g| g * f64::from(scale) * shape.len() as f64)
        .collect();
    let n = shape.len() as f32;
    assert_close(
        "n · scaled gradient",
        &plain.grad.iter().map(|g| g * n).collect::<Vec<_>>(),
        &to32(&want),
        1e-4,
        1e-3,
    );
}

#[test]
fn forward_and_adjoint_recorded_separately_equal_the_combined_call() {
    let (gpu, loss) = gpu_and(PhotometricLoss::new);
    let shape = ImageShape { channels: 3, height: 45, width: 18 };
    let mut rng = Rng::new(23);
    let (image_data, target_data) = image_pair(shape, &mut rng);
    let combined = run(&gpu, &loss, &Case::new(&image_data, &target_data, shape));
    let b = LossBuffers::new(&gpu, &loss, &image_data, &target_data, shape, None);
    let (scratch, values, grad) = (&b.scratch, &b.values, &b.grad);
    gpu.run(|rec| loss.record(rec, b.images().pass(LossWeights::default(), scratch), values)).unwrap();
    gpu.run(|rec| {
        loss.record_backward(rec, b.images().pass(LossWeights::default(), scratch), GradOutput::overwrite(grad))
    })
    .unwrap();
    let v = LossValues::from_slice(&gpu.download(values).unwrap());
    assert_eq!(v, combined.values);
    assert_eq!(gpu.download(grad).unwrap(), combined.grad);
}

fn caller_bug(
    what: &str,
    shape: ImageShape,
    image_len: usize,
    target_len: usize,
    scratch_less: usize,
    values_len: usize,
) {
    record_unsubmitted(|gpu, rec| {
        let loss = PhotometricLoss::new(gpu).unwrap();
        let buffer = |len: usize, name: &str| alloc::<f32>(gpu, len, name);
        let (image, target) = (buffer(image_len, "image"), buffer(target_len, "target"));
        let scratch_len = if shape.is_empty() { 64 } else { loss.scratch_requirements(shape) - scratch_less };
        let (scratch, values, grad) =
            (buffer(scratch_len, "scratch"), buffer(values_len, "values"), buffer(shape.len(), "grad"));
        eprintln!("expecting a panic: {what}");
        loss.record_loss_and_grad(
            rec,
            LossImages { image: &image, target: &target, shape }.pass(LossWeights::default(), &scratch),
            &values,
            GradOutput::overwrite(&grad),
        );
    });
}

/// Records `body` with a 4×4 RGB image as both image and target and the loss scratch for it,
/// unsubmitted: the aliasing caller bugs.
fn record_aliased(body: impl FnOnce(&mut Recorder, &PhotometricLoss, LossImages<'_>, &Buffer<f32>)) {
    record_unsubmitted(|gpu, rec| {
        let loss = PhotometricLoss::new(gpu).unwrap();
        let shape = ImageShape::rgb(4, 4);
        let image = alloc(gpu, shape.len(), "image");
        let scratch = alloc(gpu, loss.scratch_requirements(shape), "scratch");
        body(rec, &loss, LossImages { image: &image, target: &image, shape }, &scratch);
    });
}

#[test]
#[should_panic(expected = "target \"target\" holds 100 floats")]
fn target_smaller_than_the_shape_panics() {
    caller_bug("short target", ImageShape::rgb(10, 10), 300, 100, 0, LOSS_VALUES);
}

#[test]
#[should_panic(expected = "(scratch_requirements)")]
fn scratch_too_small_panics() {
    caller_bug("short scratch", ImageShape::rgb(10, 10), 300, 300, 1, LOSS_VALUES);
}

#[test]
#[should_panic(expected = "it needs 4")]
fn values_buffer_too_small_panics() {
    caller_bug("short values", ImageShape::rgb(10, 10), 300, 300, 0, 3);
}

#[test]
#[should_panic(expected = "the mean is undefined")]
fn empty_image_panics() {
    caller_bug("empty image", ImageShape { channels: 3, height: 0, width: 5 }, 16, 16, 0, LOSS_VALUES);
}

#[test]
#[should_panic(expected = "must not alias")]
fn gradient_aliasing_the_image_panics() {
    record_aliased(|rec, loss, images, scratch| {
        loss.record_backward(rec, images.pass(LossWeights::default(), scratch), GradOutput::overwrite(images.image))
    });
}

#[test]
#[should_panic(expected = "the loss values \"scratch\" must not alias the loss scratch")]
fn values_aliasing_the_scratch_panics() {
    record_aliased(|rec, loss, images, scratch| {
        loss.record(rec, images.pass(LossWeights::default(), scratch), scratch)
    });
}
