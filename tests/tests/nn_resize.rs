//! Bilinear resize (`align_corners = False`) forward and adjoint: the shared reference vectors
//! (down-sampling), the float64 CPU reference up and down, to and from 1×1, at odd sizes, and
//! the adjoint identity `⟨resize(x), d_y⟩ = ⟨x, resizeᵀ(d_y)⟩` of the CPU pair.

use engine::kernels::nn::resize::{resize_backward_cpu, resize_cpu, Resize, ResizeShape};
use engine::{Buffer, MemoryKind};
use safetensors::SafeTensors;
use texavatars_tests::{assert_close, f32s, f64s, gpu, reference_bytes, reference_f32, Gpu, Rng};

fn run(gpu: &Gpu, r: &Resize, shape: ResizeShape, x: &[f32], d_y: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let xb = Buffer::from_slice(gpu, x, MemoryKind::DeviceLocal, "x").unwrap();
    let dyb = Buffer::from_slice(gpu, d_y, MemoryKind::DeviceLocal, "d_y").unwrap();
    let yb = Buffer::<f32>::new(gpu, shape.dst_len(), MemoryKind::DeviceLocal, "y").unwrap();
    let dxb = Buffer::<f32>::new(gpu, shape.src_len(), MemoryKind::DeviceLocal, "d_x").unwrap();
    let mut rec = gpu.recorder().unwrap();
    r.record(&mut rec, shape, &xb, &yb);
    r.record_backward(&mut rec, shape, &dyb, &dxb);
    let (y, dx) = (rec.download(&yb).unwrap(), rec.download(&dxb).unwrap());
    gpu.submit(rec).unwrap().wait().unwrap();
    (y.read(), dx.read())
}

#[test]
fn resize_matches_the_reference_vectors() {
    let bytes = reference_bytes("resize_bilinear");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (x, xs) = reference_f32(&st, "x");
    let (y, ys) = reference_f32(&st, "y");
    let shape = ResizeShape { channels: xs[0], src: (xs[1], xs[2]), dst: (ys[1], ys[2]) };
    let gpu = gpu();
    let r = Resize::new(&gpu).unwrap();
    let d_y = reference_f32(&st, "d_y").0;
    let (gy, gdx) = run(&gpu, &r, shape, &x, &d_y);
    assert_close("y", &gy, &y, 1e-5, 1e-4);
    assert_close("d_x", &gdx, &reference_f32(&st, "d_x").0, 1e-4, 1e-3);
    assert_close("CPU y", &f32s(&resize_cpu(shape, &f64s(&x))), &y, 1e-5, 1e-4);
    assert_close("CPU d_x", &f32s(&resize_backward_cpu(shape, &f64s(&d_y))), &reference_f32(&st, "d_x").0, 1e-4, 1e-3);
}

#[test]
fn resize_matches_the_cpu_reference_at_odd_sizes() {
    let gpu = gpu();
    let r = Resize::new(&gpu).unwrap();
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
        let mut noise =
            |n: usize| (0..n).map(|_| (rng.next_u32() >> 8) as f32 / (1 << 24) as f32 - 0.5).collect::<Vec<f32>>();
        let (x, d_y) = (noise(shape.src_len().max(1)), noise(shape.dst_len().max(1)));
        let (x, d_y) = (&x[..shape.src_len()], &d_y[..shape.dst_len()]);
        if c == 0 {
            // Nothing to do; recording must still be accepted.
            let mut rec = gpu.recorder().unwrap();
            let one = Buffer::<f32>::new(&gpu, 1, MemoryKind::DeviceLocal, "one").unwrap();
            r.record(&mut rec, shape, &one, &one);
            r.record_backward(&mut rec, shape, &one, &one);
            gpu.submit(rec).unwrap().wait().unwrap();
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
    let gpu = gpu();
    let r = Resize::new(&gpu).unwrap();
    let x = Buffer::<f32>::new(&gpu, 16, MemoryKind::DeviceLocal, "x").unwrap();
    let mut rec = gpu.recorder().unwrap();
    r.record(&mut rec, ResizeShape { channels: 1, src: (4, 4), dst: (5, 5) }, &x, &x);
}
