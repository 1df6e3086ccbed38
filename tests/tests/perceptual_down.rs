//! The perceptual loss' anti-aliased downsampling (strides 2, 4, 8) and its adjoint: the GPU
//! against the float64 CPU reference at edge sizes (1×1, sizes below the filter radius, sizes
//! not divisible by the stride, 802×550), the GPU adjoint against the GPU forward by the
//! dot-product identity `⟨down x, y⟩ = ⟨x, downᵀ y⟩` in float64, and accumulation.

use engine::kernels::nn::layer::at;
use engine::kernels::perceptual::{down_cpu, PercKernels};
use engine::{Buffer, MemoryKind};
use texavatars_tests::{assert_close, gpu, Rng};

fn uniform(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32).collect()
}

#[test]
fn down_and_adjoint_at_edge_sizes() {
    let gpu = gpu();
    let k = PercKernels::new(&gpu).unwrap();
    let mut rng = Rng::new(3);
    for (c, h, w) in [(1usize, 1usize, 1usize), (3, 5, 3), (2, 13, 7), (3, 17, 31), (3, 802, 550)] {
        for s in [2, 4, 8] {
            let (oh, ow) = (h.div_ceil(s), w.div_ceil(s));
            let x = uniform(&mut rng, c * h * w);
            let d_y = uniform(&mut rng, c * oh * ow);
            let prior = uniform(&mut rng, c * h * w);
            let xb = Buffer::from_slice(&gpu, &x, MemoryKind::DeviceLocal, "x").unwrap();
            let yb = Buffer::<f32>::new(&gpu, c * oh * ow, MemoryKind::DeviceLocal, "y").unwrap();
            let dyb = Buffer::from_slice(&gpu, &d_y, MemoryKind::DeviceLocal, "d_y").unwrap();
            let dxb = Buffer::<f32>::new(&gpu, c * h * w, MemoryKind::DeviceLocal, "d_x").unwrap();
            let accb = Buffer::from_slice(&gpu, &prior, MemoryKind::DeviceLocal, "d_x accumulated").unwrap();
            let mut rec = gpu.recorder().unwrap();
            k.down(&mut rec, c, (h, w), s, at(&xb, 0), at(&yb, 0));
            k.down_backward(&mut rec, c, (h, w), s, at(&dyb, 0), at(&dxb, 0), false);
            k.down_backward(&mut rec, c, (h, w), s, at(&dyb, 0), at(&accb, 0), true);
            let (y, dx, acc) = (rec.download(&yb).unwrap(), rec.download(&dxb).unwrap(), rec.download(&accb).unwrap());
            gpu.submit(rec).unwrap().wait().unwrap();
            let (y, dx, acc) = (y.read(), dx.read(), acc.read());
            let want: Vec<f32> = down_cpu(c, (h, w), s, &x.iter().map(|&v| f64::from(v)).collect::<Vec<_>>())
                .into_iter()
                .map(|v| v as f32)
                .collect();
            assert_close(&format!("down {c}×{h}×{w} / {s}"), &y, &want, 1e-6, 1e-5);
            let lhs: f64 = y.iter().zip(&d_y).map(|(a, b)| f64::from(*a) * f64::from(*b)).sum();
            let rhs: f64 = x.iter().zip(&dx).map(|(a, b)| f64::from(*a) * f64::from(*b)).sum();
            assert!(
                (lhs - rhs).abs() <= 1e-5 * lhs.abs().max(1e-3),
                "{c}×{h}×{w} / {s}: ⟨down x, y⟩ = {lhs} but ⟨x, downᵀ y⟩ = {rhs}"
            );
            let want_acc: Vec<f32> = prior.iter().zip(&dx).map(|(p, d)| p + d).collect();
            assert_close(&format!("accumulated adjoint {c}×{h}×{w} / {s}"), &acc, &want_acc, 1e-6, 1e-6);
        }
    }
}
