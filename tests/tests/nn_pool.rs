//! 2×2 max pool and its adjoint: the GPU against the float64 CPU reference at edge sizes (1×1,
//! 1×n, odd H and W, channel counts past a workgroup, tensors at offsets in NaN-padded buffers,
//! accumulation), ties (first maximum wins) and NaN propagation, and the CPU adjoint against
//! central finite differences of the CPU forward.

use engine::kernels::nn::layer::at;
use engine::kernels::nn::pool::{max_pool_adjoint_cpu, max_pool_cpu, MaxPool, PoolShape};
use engine::{Buffer, MemoryKind};
use texavatars_tests::{f64s, gpu, Gpu, Rng};

fn uniform(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0).collect()
}

fn padded(gpu: &Gpu, data: &[f32], offset: usize, name: &str) -> Buffer<f32> {
    let mut v = vec![f32::NAN; offset];
    v.extend_from_slice(data);
    v.extend_from_slice(&[f32::NAN; 5]);
    Buffer::from_slice(gpu, &v, MemoryKind::DeviceLocal, name).unwrap()
}

/// GPU forward and adjoint (accumulated into `prior` when given), tensors at odd offsets.
fn run(
    gpu: &Gpu,
    pool: &MaxPool,
    shape: PoolShape,
    x: &[f32],
    d_y: &[f32],
    prior: Option<&[f32]>,
) -> (Vec<f32>, Vec<f32>) {
    let (ox, oy, od) = (3, 7, 5);
    let xb = padded(gpu, x, ox, "x");
    let yb = padded(gpu, &vec![f32::NAN; shape.output_len()], oy, "y");
    let dyb = padded(gpu, d_y, oy, "d_y");
    let dxb = padded(gpu, prior.unwrap_or(&vec![f32::NAN; x.len()]), od, "d_x");
    let mut rec = gpu.recorder().unwrap();
    pool.record_forward(&mut rec, shape, at(&xb, ox), at(&yb, oy));
    pool.record_backward(&mut rec, shape, at(&xb, ox), at(&dyb, oy), at(&dxb, od), prior.is_some());
    let (y, dx) = (rec.download(&yb).unwrap(), rec.download(&dxb).unwrap());
    gpu.submit(rec).unwrap().wait().unwrap();
    (y.read()[oy..oy + shape.output_len()].to_vec(), dx.read()[od..od + x.len()].to_vec())
}

#[test]
fn matches_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let pool = MaxPool::new(&gpu).unwrap();
    let mut rng = Rng::new(7);
    for (c, h, w) in [(1, 1, 1), (2, 1, 6), (3, 5, 1), (1, 2, 2), (3, 7, 5), (5, 9, 12), (300, 3, 3), (4, 33, 17)] {
        let shape = PoolShape { channels: c, height: h, width: w };
        let x = uniform(&mut rng, shape.input_len());
        let d_y = uniform(&mut rng, shape.output_len());
        let (y, dx) = run(&gpu, &pool, shape, &x, &d_y, None);
        let want_y = max_pool_cpu(shape, &f64s(&x));
        let want_dx = max_pool_adjoint_cpu(shape, &f64s(&x), &f64s(&d_y));
        // Max pool selects and routes values: exact.
        assert_eq!(f64s(&y), want_y, "{shape:?} forward");
        assert_eq!(f64s(&dx), want_dx, "{shape:?} adjoint");
        // Accumulation adds to what is there.
        let prior = uniform(&mut rng, shape.input_len());
        let (_, dx_acc) = run(&gpu, &pool, shape, &x, &d_y, Some(&prior));
        for i in 0..dx.len() {
            assert_eq!(dx_acc[i], prior[i] + dx[i], "{shape:?} accumulated d_x[{i}]");
        }
    }
}

#[test]
fn ties_go_to_the_first_maximum_and_nan_propagates() {
    let gpu = gpu();
    let pool = MaxPool::new(&gpu).unwrap();
    let shape = PoolShape { channels: 3, height: 2, width: 2 };
    // Channel 0: all equal (tie → element 0); channel 1: tie between elements 1 and 3; channel 2: a NaN.
    let x = [0.0, 0.0, 0.0, 0.0, 1.0, 5.0, 2.0, 5.0, 1.0, f32::NAN, 3.0, 2.0];
    let (y, dx) = run(&gpu, &pool, shape, &x, &[10.0, 20.0, 30.0], None);
    assert_eq!(&y[..2], &[0.0, 5.0]);
    assert!(y[2].is_nan(), "NaN must propagate through the max");
    assert_eq!(dx, vec![10.0, 0.0, 0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0, 30.0, 0.0, 0.0]);
    let want = max_pool_adjoint_cpu(shape, &f64s(&x), &[10.0, 20.0, 30.0]);
    assert_eq!(f64s(&dx), want, "the CPU reference breaks ties the same way");
}

#[test]
fn cpu_adjoint_matches_finite_differences() {
    let mut rng = Rng::new(11);
    for (c, h, w) in [(1, 1, 1), (2, 3, 5), (1, 4, 4), (3, 7, 6)] {
        let shape = PoolShape { channels: c, height: h, width: w };
        // Distinct values (no ties), so the max is differentiable everywhere sampled.
        let x: Vec<f64> = uniform(&mut rng, shape.input_len()).into_iter().map(f64::from).collect();
        let d_y: Vec<f64> = uniform(&mut rng, shape.output_len()).into_iter().map(f64::from).collect();
        let loss = |x: &[f64]| max_pool_cpu(shape, x).iter().zip(&d_y).map(|(a, b)| a * b).sum::<f64>();
        let grad = max_pool_adjoint_cpu(shape, &x, &d_y);
        let eps = 1e-7;
        for i in 0..x.len() {
            let (mut p, mut m) = (x.clone(), x.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = (loss(&p) - loss(&m)) / (2.0 * eps);
            assert!((fd - grad[i]).abs() < 1e-6, "{shape:?} d_x[{i}]: adjoint {} vs finite difference {fd}", grad[i]);
        }
    }
}
