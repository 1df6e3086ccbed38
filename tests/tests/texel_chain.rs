//! The texel pipeline end to end on a small curved mesh, R ≠ G and neither a power of two:
//! UV raster → sample grid → face Jacobians → texel frames → lift → grid sample of the lifted
//! maps at the kept samples, against the same chain of float64 CPU references; and the chained
//! adjoint (grid sample backward → lift backward) against central finite differences of the
//! whole CPU chain.

use engine::kernels::texel::face_jacobian::{face_jacobians_cpu, FaceJacobians};
use engine::kernels::texel::grid_sample::{grid_sample_cpu, GridSample, GridSampleInverse, MapShape};
use engine::kernels::texel::lift::{lift_cpu, Lift, LocalGaussian, LIFTED_CHANNELS, LOCAL_CHANNELS};
use engine::kernels::texel::texel_frames::{texel_frames_cpu, TexelCoverage, TexelFrames};
use engine::kernels::texel::uv_raster::{rasterize_uv, sample_grid};
use engine::{Buffer, MemoryKind};
use texavatars_tests::{gpu, Rng};

const R: usize = 37;
const G: usize = 23;

struct Mesh {
    vertices: Vec<f32>,
    faces: Vec<u32>,
    corner_uvs: Vec<[f32; 2]>,
}

/// A 6×5 grid of quads over UV [0.05, 0.95]², lifted onto a curved sheet in 3D.
fn curved_sheet() -> Mesh {
    let (nx, ny) = (7usize, 6usize);
    let uv = |i: usize, j: usize| [0.05 + 0.9 * i as f32 / (nx - 1) as f32, 0.05 + 0.9 * j as f32 / (ny - 1) as f32];
    let mut vertices = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let [u, v] = uv(i, j);
            vertices.extend([0.2 * u, 0.2 * v, 0.03 * (3.0 * u).sin() * (2.0 * v).cos()]);
        }
    }
    let (mut faces, mut corner_uvs) = (Vec::new(), Vec::new());
    for j in 0..ny - 1 {
        for i in 0..nx - 1 {
            let id = |i: usize, j: usize| (j * nx + i) as u32;
            for tri in [[(i, j), (i + 1, j), (i + 1, j + 1)], [(i, j), (i + 1, j + 1), (i, j + 1)]] {
                for (a, b) in tri {
                    faces.push(id(a, b));
                    corner_uvs.push(uv(a, b));
                }
            }
        }
    }
    Mesh { vertices, faces, corner_uvs }
}

fn cpu_chain(mesh: &Mesh, texel_faces: &[u32], bary: &[[f64; 3]], local: &[f64], points: &[[f64; 2]]) -> Vec<f64> {
    let v64: Vec<[f64; 3]> = mesh.vertices.chunks(3).map(|c| [c[0].into(), c[1].into(), c[2].into()]).collect();
    let f3: Vec<[u32; 3]> = mesh.faces.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    let frames = texel_frames_cpu(&face_jacobians_cpu(&v64, &f3), &v64, &f3, texel_faces, bary);
    let n = R * R;
    let mut lifted = vec![0.0; LIFTED_CHANNELS * n];
    for i in 0..n {
        let ch = |c: usize| local[c * n + i];
        let g = LocalGaussian {
            mu: [ch(0), ch(1), ch(2)],
            quat: [ch(3), ch(4), ch(5), ch(6)],
            log_scale: [ch(7), ch(8), ch(9)],
        };
        let fr = |k: usize| frames[k * n + i];
        let j = [[fr(0), fr(1), fr(2)], [fr(3), fr(4), fr(5)], [fr(6), fr(7), fr(8)]];
        let (cov, mu) = lift_cpu(&g, &j, [fr(9), fr(10), fr(11)]);
        for (c, value) in cov.into_iter().chain(mu).enumerate() {
            lifted[c * n + i] = value;
        }
    }
    grid_sample_cpu(&lifted, MapShape { channels: LIFTED_CHANNELS, height: R, width: R }, points)
}

#[test]
fn the_texel_chain_matches_the_cpu_chain_forward_and_backward() {
    let mesh = curved_sheet();
    let raster = rasterize_uv(&mesh.corner_uvs, R);
    let grid = sample_grid(&raster, G, 0.99);
    assert!(
        raster.covered() > R * R / 2 && !grid.points.is_empty() && grid.points.len() < G * G,
        "the sheet should cover most texels and drop the border samples"
    );
    let n = R * R;
    let mut rng = Rng::new(2024);
    let mut uniform = |a: f32, b: f32| a + (b - a) * ((rng.next_u32() >> 8) as f32 / (1 << 24) as f32);
    let local: Vec<f32> = (0..LOCAL_CHANNELS)
        .flat_map(|c| (0..n).map(move |_| c))
        .map(|c| if c < 7 { uniform(-1.0, 1.0) } else { uniform(-4.0, -1.0) })
        .collect();
    let k = grid.points.len();
    let d_samples: Vec<f32> = (0..LIFTED_CHANNELS * k).map(|_| uniform(-1.0, 1.0)).collect();
    let bary_flat: Vec<f32> = raster.barycentric.iter().flatten().copied().collect();
    let points_flat: Vec<f32> = grid.points.iter().flatten().copied().collect();

    let gpu = gpu();
    let buffer = |data: &[f32], name: &str| Buffer::from_slice(&gpu, data, MemoryKind::DeviceLocal, name).unwrap();
    let vertices = buffer(&mesh.vertices, "vertices");
    let faces = Buffer::from_slice(&gpu, &mesh.faces, MemoryKind::DeviceLocal, "faces").unwrap();
    let texel_faces = Buffer::from_slice(&gpu, &raster.face, MemoryKind::DeviceLocal, "texel faces").unwrap();
    let barycentrics = buffer(&bary_flat, "barycentrics");
    let local_buffer = buffer(&local, "local");
    let points = buffer(&points_flat, "kept samples");
    let d_samples_buffer = buffer(&d_samples, "d_samples");
    let new = |len: usize, name: &str| Buffer::<f32>::new(&gpu, len, MemoryKind::DeviceLocal, name).unwrap();
    let (jacobians, frames, lifted, samples) = (
        new(9 * mesh.faces.len() / 3, "jacobians"),
        new(12 * n, "frames"),
        new(LIFTED_CHANNELS * n, "lifted"),
        new(LIFTED_CHANNELS * k, "samples"),
    );
    let (d_lifted, d_points, d_local) =
        (new(LIFTED_CHANNELS * n, "d_lifted"), new(2 * k, "d_points"), new(LOCAL_CHANNELS * n, "d_local"));
    let shape = MapShape { channels: LIFTED_CHANNELS, height: R, width: R };
    let (fj, tf, lift, gs) = (
        FaceJacobians::new(&gpu).unwrap(),
        TexelFrames::new(&gpu).unwrap(),
        Lift::new(&gpu).unwrap(),
        GridSample::new(&gpu).unwrap(),
    );
    let mut rec = gpu.recorder().unwrap();
    fj.record(&mut rec, &vertices, &faces, &jacobians);
    tf.record(
        &mut rec,
        &jacobians,
        &vertices,
        &faces,
        &TexelCoverage { faces: &texel_faces, barycentrics: &barycentrics },
        &frames,
    );
    lift.record(&mut rec, &local_buffer, &frames, &lifted, n);
    gs.record(&mut rec, &lifted, shape, &points, &samples, k);
    let inverse = GridSampleInverse::new(&gpu, &gs, R, R, k).unwrap();
    gs.record_inverse(&mut rec, &points, &inverse);
    gs.record_backward(&mut rec, &lifted, shape, &points, &inverse, &d_samples_buffer, &d_lifted, &d_points, k);
    lift.record_backward(&mut rec, &local_buffer, &frames, &d_lifted, &d_local, n);
    let (samples_back, d_local_back) = (rec.download(&samples).unwrap(), rec.download(&d_local).unwrap());
    gpu.submit(rec).unwrap().wait().unwrap();

    let bary64: Vec<[f64; 3]> = raster.barycentric.iter().map(|b| b.map(f64::from)).collect();
    let local64: Vec<f64> = local.iter().map(|&v| f64::from(v)).collect();
    let points64: Vec<[f64; 2]> = grid.points.iter().map(|p| p.map(f64::from)).collect();
    let want = cpu_chain(&mesh, &raster.face, &bary64, &local64, &points64);
    for (i, (&got, &w)) in samples_back.read().iter().zip(&want).enumerate() {
        assert!((f64::from(got) - w).abs() <= 1e-6 + 1e-4 * w.abs(), "sample value {i}: {got} vs {w}");
    }

    let loss = |local: &[f64]| -> f64 {
        cpu_chain(&mesh, &raster.face, &bary64, local, &points64)
            .iter()
            .zip(&d_samples)
            .map(|(a, &b)| a * f64::from(b))
            .sum()
    };
    let d_local_gpu = d_local_back.read();
    let covered: Vec<usize> = (0..n).filter(|&i| raster.face[i] != u32::MAX).collect();
    let mut informative = 0;
    for probe in 0..30 {
        let texel = covered[(probe * 7919) % covered.len()];
        let channel = probe % LOCAL_CHANNELS;
        let index = channel * n + texel;
        let h = 1e-6;
        let mut plus = local64.clone();
        plus[index] += h;
        let mut minus = local64.clone();
        minus[index] -= h;
        let fd = (loss(&plus) - loss(&minus)) / (2.0 * h);
        let got = f64::from(d_local_gpu[index]);
        assert!(
            (got - fd).abs() <= 1e-6 + 1e-3 * fd.abs(),
            "texel {texel} channel {channel}: chained adjoint {got}, finite difference {fd}"
        );
        informative += usize::from(fd.abs() > 1e-5);
    }
    assert!(informative >= 15, "only {informative} of 30 probes reach a kept sample; the check would be vacuous");
}
