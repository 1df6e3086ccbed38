//! The texel pipeline end to end on a small curved mesh, R ≠ G and neither a power of two:
//! UV raster → sample grid → face frames → texel frames → lift → grid sample of the lifted
//! maps at the kept samples, against the same chain of float64 CPU references; and the chained
//! adjoint (grid sample backward → lift backward) against central finite differences of the
//! whole CPU chain — for each face frame (the paper's Jacobian, GaussianAvatars' scaled
//! rotation) and each sampling (global UV; local UV: grid sample of the local maps, then the lift
//! of each sample with the frame of the face it lies in, and the adjoint in that order). Where
//! the variants must agree they do: on a right isosceles face the two frames are the same, and
//! inside one face with one rotation and scale the two samplings are.

use avatar::model::Sampling;
use engine::kernels::texel::face_jacobian::{face_frames_cpu, face_scaled_rotations_cpu, FaceFrame, FaceJacobians};
use engine::kernels::texel::grid_sample::{grid_sample_cpu, GridSample, GridSampleInverse, MapShape, SampleInputs};
use engine::kernels::texel::lift::{lift_cpu, Lift, LiftInputs, LocalGaussian, LIFTED_CHANNELS, LOCAL_CHANNELS};
use engine::kernels::texel::texel_frames::{texel_frames_cpu, FrameMesh, TexelCoverage, TexelFrames};
use engine::kernels::texel::uv_raster::{locate_points, rasterize_uv, sample_grid, NO_FACE};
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

/// The planar frames `[12][m]` of `coverage` (faces, barycentrics) on the CPU.
fn cpu_frames(mesh: &Mesh, frame: FaceFrame, faces_of: &[u32], bary: &[[f64; 3]]) -> Vec<f64> {
    let v64: Vec<[f64; 3]> = mesh.vertices.chunks(3).map(|c| [c[0].into(), c[1].into(), c[2].into()]).collect();
    let f3: Vec<[u32; 3]> = mesh.faces.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    texel_frames_cpu(&face_frames_cpu(frame, &v64, &f3), &v64, &f3, faces_of, bary)
}

/// Lifts `[10][m]` local Gaussians with `[12][m]` frames into `[9][m]`.
fn cpu_lift(local: &[f64], frames: &[f64], m: usize) -> Vec<f64> {
    let mut lifted = vec![0.0; LIFTED_CHANNELS * m];
    for i in 0..m {
        let ch = |c: usize| local[c * m + i];
        let g = LocalGaussian {
            mu: [ch(0), ch(1), ch(2)],
            quat: [ch(3), ch(4), ch(5), ch(6)],
            log_scale: [ch(7), ch(8), ch(9)],
        };
        let fr = |k: usize| frames[k * m + i];
        let j = [[fr(0), fr(1), fr(2)], [fr(3), fr(4), fr(5)], [fr(6), fr(7), fr(8)]];
        let (cov, mu) = lift_cpu(&g, &j, [fr(9), fr(10), fr(11)]);
        for (c, value) in cov.into_iter().chain(mu).enumerate() {
            lifted[c * m + i] = value;
        }
    }
    lifted
}

/// Everything fixed per mesh and grid, on the CPU.
struct Tables {
    raster: engine::kernels::texel::uv_raster::UvRaster,
    points: Vec<[f64; 2]>,
    points32: Vec<[f32; 2]>,
    sample_faces: Vec<u32>,
    sample_bary: Vec<[f32; 3]>,
}

fn tables(mesh: &Mesh) -> Tables {
    let raster = rasterize_uv(&mesh.corner_uvs, R);
    let grid = sample_grid(&raster, G, 0.99);
    let (sample_faces, sample_bary) = locate_points(&mesh.corner_uvs, &raster, &grid.points);
    Tables {
        points: grid.points.iter().map(|p| p.map(f64::from)).collect(),
        points32: grid.points,
        raster,
        sample_faces,
        sample_bary,
    }
}

/// The float64 chain of either sampling: lift the texels then sample, or sample then lift each
/// sample with its own face's frame.
fn cpu_chain(mesh: &Mesh, t: &Tables, frame: FaceFrame, sampling: Sampling, local: &[f64]) -> Vec<f64> {
    let (n, k) = (R * R, t.points.len());
    match sampling {
        Sampling::GlobalUv => {
            let bary: Vec<[f64; 3]> = t.raster.barycentric.iter().map(|b| b.map(f64::from)).collect();
            let lifted = cpu_lift(local, &cpu_frames(mesh, frame, &t.raster.face, &bary), n);
            grid_sample_cpu(&lifted, MapShape { channels: LIFTED_CHANNELS, height: R, width: R }, &t.points)
        }
        Sampling::LocalUv => {
            let sampled = grid_sample_cpu(local, MapShape { channels: LOCAL_CHANNELS, height: R, width: R }, &t.points);
            let bary: Vec<[f64; 3]> = t.sample_bary.iter().map(|b| b.map(f64::from)).collect();
            cpu_lift(&sampled, &cpu_frames(mesh, frame, &t.sample_faces, &bary), k)
        }
    }
}

/// The GPU chain and its adjoint for `d_samples`: `(samples [9][k], d_local [10][R²], frames)`,
/// the frames being the texels' or the samples'.
fn gpu_chain(
    mesh: &Mesh,
    t: &Tables,
    frame: FaceFrame,
    sampling: Sampling,
    local: &[f32],
    d_samples: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (n, k) = (R * R, t.points.len());
    let gpu = gpu();
    let buffer = |data: &[f32], name: &str| Buffer::from_slice(&gpu, data, MemoryKind::DeviceLocal, name).unwrap();
    let words = |data: &[u32], name: &str| Buffer::from_slice(&gpu, data, MemoryKind::DeviceLocal, name).unwrap();
    let new = |len: usize, name: &str| Buffer::<f32>::new(&gpu, len, MemoryKind::DeviceLocal, name).unwrap();
    let vertices = buffer(&mesh.vertices, "vertices");
    let faces = words(&mesh.faces, "faces");
    let (coverage_faces, coverage_bary) = match sampling {
        Sampling::GlobalUv => (words(&t.raster.face, "texel faces"), t.raster.barycentric.concat()),
        Sampling::LocalUv => (words(&t.sample_faces, "sample faces"), t.sample_bary.concat()),
    };
    let coverage_bary = buffer(&coverage_bary, "barycentrics");
    let m = coverage_faces.len();
    let local_buffer = buffer(local, "local");
    let points = buffer(&t.points32.concat(), "kept samples");
    let d_samples_buffer = buffer(d_samples, "d_samples");
    let (jacobians, frames, samples) =
        (new(9 * mesh.faces.len() / 3, "jacobians"), new(12 * m, "frames"), new(LIFTED_CHANNELS * k, "samples"));
    let (d_points, d_local) = (new(2 * k, "d_points"), new(LOCAL_CHANNELS * n, "d_local"));
    let (fj, tf, lift, gs) = (
        FaceJacobians::with_frame(&gpu, frame).unwrap(),
        TexelFrames::new(&gpu).unwrap(),
        Lift::new(&gpu).unwrap(),
        GridSample::new(&gpu).unwrap(),
    );
    let mut rec = gpu.recorder().unwrap();
    fj.record(&mut rec, &vertices, &faces, &jacobians);
    let coverage = TexelCoverage { faces: &coverage_faces, barycentrics: &coverage_bary };
    tf.record(&mut rec, FrameMesh { jacobians: &jacobians, vertices: &vertices, faces: &faces }, &coverage, &frames);
    let inverse = GridSampleInverse::new(&gpu, &gs, R, R, k).unwrap();
    gs.record_inverse(&mut rec, &points, &inverse);
    match sampling {
        Sampling::GlobalUv => {
            let shape = MapShape { channels: LIFTED_CHANNELS, height: R, width: R };
            let (lifted, d_lifted) = (new(LIFTED_CHANNELS * n, "lifted"), new(LIFTED_CHANNELS * n, "d_lifted"));
            lift.record(&mut rec, LiftInputs { local: &local_buffer, frames: &frames, n }, &lifted);
            gs.record(&mut rec, SampleInputs { map: &lifted, shape, points: &points, n: k }, &samples);
            gs.record_backward(
                &mut rec,
                SampleInputs { map: &lifted, shape, points: &points, n: k },
                &inverse,
                &d_samples_buffer,
                &d_lifted,
                &d_points,
            );
            lift.record_backward(
                &mut rec,
                LiftInputs { local: &local_buffer, frames: &frames, n },
                &d_lifted,
                &d_local,
            );
        }
        Sampling::LocalUv => {
            let shape = MapShape { channels: LOCAL_CHANNELS, height: R, width: R };
            let (sampled, d_sampled) = (new(LOCAL_CHANNELS * k, "sampled"), new(LOCAL_CHANNELS * k, "d_sampled"));
            gs.record(&mut rec, SampleInputs { map: &local_buffer, shape, points: &points, n: k }, &sampled);
            lift.record(&mut rec, LiftInputs { local: &sampled, frames: &frames, n: k }, &samples);
            lift.record_backward(
                &mut rec,
                LiftInputs { local: &sampled, frames: &frames, n: k },
                &d_samples_buffer,
                &d_sampled,
            );
            gs.record_backward(
                &mut rec,
                SampleInputs { map: &local_buffer, shape, points: &points, n: k },
                &inverse,
                &d_sampled,
                &d_local,
                &d_points,
            );
        }
    }
    let (samples_back, d_local_back, frames_back) =
        (rec.download(&samples).unwrap(), rec.download(&d_local).unwrap(), rec.download(&frames).unwrap());
    gpu.submit(rec).unwrap().wait().unwrap();
    (samples_back.read().to_vec(), d_local_back.read().to_vec(), frames_back.read().to_vec())
}

/// Random local maps (offsets and quaternions in [−1, 1], log-scales in [−4, −1]) and `[9][k]`
/// upstream gradients, from one stream.
fn random_maps(seed: u64, k: usize) -> (Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let mut uniform = |a: f32, b: f32| a + (b - a) * ((rng.next_u32() >> 8) as f32 / (1 << 24) as f32);
    let local = (0..LOCAL_CHANNELS)
        .flat_map(|c| (0..R * R).map(move |_| c))
        .map(|c| if c < 7 { uniform(-1.0, 1.0) } else { uniform(-4.0, -1.0) })
        .collect();
    // Covariances are the frame's scale squared (~1e-3) times small Gaussians: weigh their
    // gradients up so the rotation and scale probes move the loss as much as the offsets.
    let d_samples =
        (0..LIFTED_CHANNELS * k).map(|i| uniform(-1.0, 1.0) * if i < 6 * k { 300.0 } else { 1.0 }).collect();
    (local, d_samples)
}

const VARIANTS: [(FaceFrame, Sampling); 4] = [
    (FaceFrame::Jacobian, Sampling::GlobalUv),
    (FaceFrame::ScaledRotation, Sampling::GlobalUv),
    (FaceFrame::Jacobian, Sampling::LocalUv),
    (FaceFrame::ScaledRotation, Sampling::LocalUv),
];

#[test]
fn the_texel_chain_matches_the_cpu_chain_forward_and_backward() {
    let mesh = curved_sheet();
    let t = tables(&mesh);
    let n = R * R;
    let k = t.points.len();
    assert!(
        t.raster.covered() > R * R / 2 && k > 0 && k < G * G,
        "the sheet should cover most texels and drop the border samples"
    );
    assert!(t.sample_faces.iter().all(|&f| f != NO_FACE), "every kept sample lies in a face");
    let (local, d_samples) = random_maps(2024, k);
    let local64: Vec<f64> = local.iter().map(|&v| f64::from(v)).collect();
    // Probe the texels some kept sample reads (its bilinear footprint's corners, covered).
    let mut read: Vec<usize> = t
        .points
        .iter()
        .flat_map(|p| {
            let (x, y) = (((p[0] + 1.0) * R as f64 - 1.0) / 2.0, ((p[1] + 1.0) * R as f64 - 1.0) / 2.0);
            let (j, i) = (x.floor() as usize, y.floor() as usize);
            [(i, j), (i, j + 1), (i + 1, j), (i + 1, j + 1)]
        })
        .filter(|&(i, j)| i < R && j < R && t.raster.face[i * R + j] != NO_FACE)
        .map(|(i, j)| i * R + j)
        .collect();
    read.sort_unstable();
    read.dedup();
    for (frame, sampling) in VARIANTS {
        let at = format!("{frame:?}, {sampling:?}");
        let (samples, d_local, _) = gpu_chain(&mesh, &t, frame, sampling, &local, &d_samples);
        let want = cpu_chain(&mesh, &t, frame, sampling, &local64);
        for (i, (&got, &w)) in samples.iter().zip(&want).enumerate() {
            assert!((f64::from(got) - w).abs() <= 1e-6 + 1e-4 * w.abs(), "{at}: sample value {i}: {got} vs {w}");
        }
        let loss = |local: &[f64]| -> f64 {
            cpu_chain(&mesh, &t, frame, sampling, local).iter().zip(&d_samples).map(|(a, &b)| a * f64::from(b)).sum()
        };
        let mut informative = 0;
        for probe in 0..30 {
            let texel = read[(probe * 7919) % read.len()];
            let channel = probe % LOCAL_CHANNELS;
            let index = channel * n + texel;
            let h = 1e-6;
            let mut plus = local64.clone();
            plus[index] += h;
            let mut minus = local64.clone();
            minus[index] -= h;
            let fd = (loss(&plus) - loss(&minus)) / (2.0 * h);
            let got = f64::from(d_local[index]);
            assert!(
                (got - fd).abs() <= 1e-6 + 1e-3 * fd.abs(),
                "{at}: texel {texel} channel {channel}: chained adjoint {got}, finite difference {fd}"
            );
            informative += usize::from(fd.abs() > 1e-5);
        }
        assert!(informative >= 25, "{at}: only {informative} of 30 probes move the loss; the check would be vacuous");
    }
}

/// One right isosceles face in 3D (legs 0.3, tilted), over most of the UV square.
fn one_right_isosceles_face() -> Mesh {
    let (c, s) = (0.6f32.cos(), 0.6f32.sin());
    let (x, y) = ([0.3 * c, 0.3 * s, 0.0], [-0.3 * s * 0.8, 0.3 * c * 0.8, 0.3 * 0.6]);
    let o = [0.1, -0.2, 0.5];
    let add = |a: [f32; 3], b: [f32; 3]| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
    Mesh {
        vertices: [o, add(o, x), add(o, y)].concat(),
        faces: vec![0, 1, 2],
        corner_uvs: vec![[0.02, 0.02], [0.98, 0.02], [0.02, 0.98]],
    }
}

#[test]
fn the_variants_agree_where_they_must() {
    let mesh = one_right_isosceles_face();
    let t = tables(&mesh);
    let k = t.points.len();
    assert!(k > 50, "{k} kept samples");
    let d_samples = vec![0.0; LIFTED_CHANNELS * k];
    // A right isosceles face: its Jacobian is a rotation times its leg, the scaled rotation.
    let mut local = random_maps(5, 0).0;
    let (global_jacobian, _, frames_jacobian) =
        gpu_chain(&mesh, &t, FaceFrame::Jacobian, Sampling::GlobalUv, &local, &d_samples);
    let (global_rotation, _, frames_rotation) =
        gpu_chain(&mesh, &t, FaceFrame::ScaledRotation, Sampling::GlobalUv, &local, &d_samples);
    for (i, (a, b)) in frames_jacobian.iter().zip(&frames_rotation).enumerate() {
        assert!((a - b).abs() <= 1e-6, "frame value {i}: {a} vs {b}");
    }
    for (i, (a, b)) in global_jacobian.iter().zip(&global_rotation).enumerate() {
        assert!((a - b).abs() <= 1e-6 + 1e-5 * a.abs(), "sample value {i}: {a} vs {b}");
    }
    // Inside one face, with one rotation and scale everywhere: lifting commutes with sampling
    // (the frame is constant and the position affine in UV), so local and global UV agree.
    let n = R * R;
    for c in 3..LOCAL_CHANNELS {
        let value = local[c * n];
        local[c * n..(c + 1) * n].fill(value);
    }
    for frame in [FaceFrame::Jacobian, FaceFrame::ScaledRotation] {
        let (global, _, _) = gpu_chain(&mesh, &t, frame, Sampling::GlobalUv, &local, &d_samples);
        let (local_uv, _, _) = gpu_chain(&mesh, &t, frame, Sampling::LocalUv, &local, &d_samples);
        for (i, (a, b)) in global.iter().zip(&local_uv).enumerate() {
            assert!((a - b).abs() <= 1e-6 + 1e-5 * a.abs(), "{frame:?}: sample value {i}: global {a} vs local {b}");
        }
    }
    // And where the maps vary within a footprint they do not: the check above is not vacuous.
    let varied = random_maps(6, 0).0;
    let (global, _, _) = gpu_chain(&mesh, &t, FaceFrame::Jacobian, Sampling::GlobalUv, &varied, &d_samples);
    let (local_uv, _, _) = gpu_chain(&mesh, &t, FaceFrame::Jacobian, Sampling::LocalUv, &varied, &d_samples);
    let differ = global.iter().zip(&local_uv).filter(|(a, b)| (*a - *b).abs() > 1e-4 * a.abs().max(1e-3)).count();
    assert!(differ > global.len() / 4, "only {differ} of {} values differ", global.len());
}

#[test]
fn scaled_rotation_frames_are_rotations_times_the_mean_of_edge_and_height() {
    let mut rng = Rng::new(99);
    let mut uniform = |a: f64, b: f64| a + (b - a) * f64::from(rng.next_u32()) / f64::from(u32::MAX);
    let mut vertices: Vec<[f64; 3]> =
        (0..300).map(|_| [uniform(-1.0, 1.0), uniform(-1.0, 1.0), uniform(-1.0, 1.0)]).collect();
    let mut faces: Vec<[u32; 3]> = (0..100u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
    // Degenerate faces: a repeated vertex, collinear corners.
    vertices.extend([[0.5, 0.5, 0.5], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]);
    faces.extend([[0, 0, 1], [300, 300, 301], [300, 301, 302]]);
    let frames = face_scaled_rotations_cpu(&vertices, &faces);
    for (f, (j, face)) in frames.iter().zip(&faces).enumerate().take(100) {
        let v = |k: usize| vertices[face[k] as usize];
        let e1: Vec<f64> = (0..3).map(|r| v(1)[r] - v(0)[r]).collect();
        let e2: Vec<f64> = (0..3).map(|r| v(2)[r] - v(0)[r]).collect();
        let col = |c: usize| [j[c], j[3 + c], j[6 + c]];
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let k = dot(col(0), col(0)).sqrt();
        for a in 0..3 {
            for b in 0..3 {
                let want = if a == b { k * k } else { 0.0 };
                assert!((dot(col(a), col(b)) - want).abs() < 1e-12, "face {f}: not k·R");
            }
        }
        let cross = [
            col(0)[1] * col(1)[2] - col(0)[2] * col(1)[1],
            col(0)[2] * col(1)[0] - col(0)[0] * col(1)[2],
            col(0)[0] * col(1)[1] - col(0)[1] * col(1)[0],
        ];
        assert!(dot(cross, col(2)) > 0.0, "face {f}: left-handed");
        let e1_len = dot([e1[0], e1[1], e1[2]], [e1[0], e1[1], e1[2]]).sqrt();
        let along = dot([e2[0], e2[1], e2[2]], [e1[0], e1[1], e1[2]]) / e1_len;
        let height = (dot([e2[0], e2[1], e2[2]], [e2[0], e2[1], e2[2]]) - along * along).max(0.0).sqrt();
        assert!((k - 0.5 * (e1_len + height)).abs() < 1e-12, "face {f}: scale {k}");
        assert!((dot(col(0), [e1[0], e1[1], e1[2]]) - k * e1_len).abs() < 1e-12, "face {f}: t is not along e1");
    }
    for j in &frames[100..] {
        assert!(j.iter().all(|x| x.is_finite()), "degenerate faces get finite frames: {j:?}");
    }
    // The GPU against the reference.
    let gpu = gpu();
    let flat: Vec<f32> = vertices.iter().flatten().map(|&x| x as f32).collect();
    let v32: Vec<[f64; 3]> = flat.chunks(3).map(|c| [c[0].into(), c[1].into(), c[2].into()]).collect();
    let want = face_scaled_rotations_cpu(&v32, &faces);
    let vb = Buffer::from_slice(&gpu, &flat, MemoryKind::DeviceLocal, "vertices").unwrap();
    let fb = Buffer::from_slice(&gpu, &faces.concat(), MemoryKind::DeviceLocal, "faces").unwrap();
    let out = Buffer::<f32>::new(&gpu, 9 * faces.len(), MemoryKind::DeviceLocal, "frames").unwrap();
    let mut rec = gpu.recorder().unwrap();
    FaceJacobians::with_frame(&gpu, FaceFrame::ScaledRotation).unwrap().record(&mut rec, &vb, &fb, &out);
    let got = rec.download(&out).unwrap();
    gpu.submit(rec).unwrap().wait().unwrap();
    for (i, (&g, w)) in got.read().iter().zip(want.iter().flatten()).enumerate() {
        assert!((f64::from(g) - w).abs() <= 2e-6 + 2e-6 * w.abs(), "frame value {i}: {g} vs {w}");
    }
}
