//! Bilinear resize (`align_corners = False`) forward and adjoint: the shared reference vectors
//! (down-sampling), the float64 CPU reference up and down, to and from 1×1, at odd sizes, and
//! the adjoint identity `⟨resize(x), d_y⟩ = ⟨x, resizeᵀ(d_y)⟩` of the CPU pair.

use engine::kernels::nn::resize::{resize_backward_cpu, resize_cpu, Resize, ResizeShape};
use texavatars_tests::{
    alloc, assert_close, f32s, f64s, gpu, gpu_and, record_and_read, record_unsubmitted, upload, Gpu, Reference, Rng,
};

fn run(gpu: &Gpu, r: &Resize, shape: ResizeShape, x: &[f32], d_y: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (xb, dyb) = (upload(gpu, x, "x"), upload(gpu, d_y, "d_y"));
    let (yb, dxb) = (alloc(gpu, shape.dst_len(), "y"), alloc(gpu, shape.src_len(), "d_x"));
    let [y, dx] = record_and_read(gpu, [&yb, &dxb], |rec| {
        r.record(rec, shape, &xb, &yb);
        r.record_backward(rec, shape, &dyb, &dxb);
    });
    (y, dx)
}

#[test]
fn resize_matches_the_reference_vectors() {
    let reference = Reference::open("resize_bilinear");
    let ((x, xs), (y, ys)) = (reference.f32_shaped("x"), reference.f32_shaped("y"));
    let (d_y, d_x) = (reference.f32("d_y"), reference.f32("d_x"));
    let shape = ResizeShape { channels: xs[0], src: (xs[1], xs[2]), dst: (ys[1], ys[2]) };
    let gpu = gpu();
    let (gy, gdx) = run(&gpu, &Resize::new(&gpu).unwrap(), shape, &x, &d_y);
    assert_close("y", &gy, &y, 1e-5, 1e-4);
    assert_close("d_x", &gdx, &d_x, 1e-4, 1e-3);
    assert_close("CPU y", &f32s(&resize_cpu(shape, &f64s(&x))), &y, 1e-5, 1e-4);
    assert_close("CPU d_x", &f32s(&resize_backward_cpu(shape, &f64s(&d_y))), &d_x, 1e-4, 1e-3);
}

#[test]
fn resize_matches_the_cpu_reference_at_odd_sizes() {
    let (gpu, r) = gpu_and(Resize::new);
    let mut rng = Rng::new(17);
    let cases = [
        (3, (1, 1), (5, 7)),
        (2, (5, 7), (1, 1)),
        (1, (7, 9), (128, 128)),
        (6, (550, 802), (128, 128)),
        (3, (33, 17), (8, 40)),
        (0, (4, 4), (2, 2)),
    ];
    for (c, src, dst) in cases {
        let shape = ResizeShape { channels: c, src, dst };
        let mut noise = |n: usize| (0..n).map(|_| rng.unit() - 0.5).collect::<Vec<f32>>();
        let (x, d_y) = (noise(shape.src_len().max(1)), noise(shape.dst_len().max(1)));
        let (x, d_y) = (&x[..shape.src_len()], &d_y[..shape.dst_len()]);
        if c == 0 {
            // Nothing to do; recording must still be accepted.
            let one = alloc::<f32>(&gpu, 1, "one");
            gpu.run(|rec| {
                r.record(rec, shape, &one, &one);
                r.record_backward(rec, shape, &one, &one);
            })
            .unwrap();
            continue;
        }
        let (gy, gdx) = run(&gpu, &r, shape, x, d_y);
        let want_y = resize_cpu(shape, &f64s(x));
        let want_dx = resize_backward_cpu(shape, &f64s(d_y));
        assert_close(&format!("{shape:?} y"), &gy, &f32s(&want_y), 1e-5, 1e-4);
        assert_close(&format!("{shape:?} d_x"), &gdx, &f32s(&want_dx), 1e-4, 1e-3);
        let lhs: f64 = want_y.iter().zip(d_y).map(|(a, &b)| a * f64::from(b)).sum();
        let rhs: f64 = want_dx.iter().zip(x).map(|(a, &b)| a * f64::from(b)).sum();
        assert!((lhs - rhs).abs() <= 1e-9 * (1.0 + lhs.abs()), "{shape:?}: ⟨Ax, y⟩ = {lhs} but ⟨x, Aᵀy⟩ = {rhs}");
    }
}

#[test]
#[should_panic(expected = "too small")]
fn a_short_destination_panics() {
    record_unsubmitted(|gpu, rec| {
        let x = alloc(gpu, 16, "x");
        Resize::new(gpu).unwrap().record(rec, ResizeShape { channels: 1, src: (4, 4), dst: (5, 5) }, &x, &x);
    });
}
