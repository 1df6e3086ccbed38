//! Face Jacobians and the lift, forward and adjoint: against the shared reference vectors
//! (PyTorch, float64), against the float64 CPU references, and the adjoint against central
//! finite differences; edge sizes, zero-area and malformed faces.
//!
//! Sizes stop at 10^6: one binding may cover 128 MiB on lavapipe, which caps these kernels
//! below 65,535 workgroups (1-D tiling past that is tested with fill and copy).

use engine::kernels::texel::face_jacobian::{face_jacobians_cpu, FaceJacobians};
use engine::kernels::texel::lift::{
    lift_cpu, lift_loss_cpu, Lift, LiftInputs, LocalGaussian, FRAME_CHANNELS, LIFTED_CHANNELS, LOCAL_CHANNELS,
};
use texavatars_tests::{alloc, assert_close, decode, f64s, gpu, record_and_read, upload, Gpu, Reference, Rng};

fn planar(rows: &[f32], channels: usize) -> Vec<f32> {
    let n = rows.len() / channels;
    (0..channels).flat_map(|c| (0..n).map(move |i| rows[i * channels + c])).collect()
}

fn interleaved(planes: &[f32], channels: usize) -> Vec<f32> {
    let n = planes.len() / channels;
    (0..n).flat_map(|i| (0..channels).map(move |c| planes[c * n + i])).collect()
}

fn run_face_jacobians(gpu: &Gpu, kernel: &FaceJacobians, vertices: &[f32], faces: &[u32]) -> Vec<f32> {
    let (v, f) = (upload(gpu, vertices, "vertices"), upload(gpu, faces, "faces"));
    let j = alloc(gpu, 9 * faces.len() / 3, "jacobians");
    let [out] = record_and_read(gpu, [&j], |rec| kernel.record(rec, &v, &f, &j));
    out
}

#[test]
fn face_jacobians_match_the_reference_vectors() {
    let reference = Reference::open("face_jacobian");
    let verts = reference.f32("verts");
    let (want, shape) = reference.f32_shaped("jacobian");
    let st = reference.tensors();
    let faces_view = st.tensor("faces").unwrap();
    assert_eq!(faces_view.dtype(), safetensors::Dtype::I32);
    let faces: Vec<u32> = decode::<i32>(faces_view.data()).into_iter().map(|i| i as u32).collect();
    assert_eq!(shape, vec![faces.len() / 3, 3, 3]);
    let gpu = gpu();
    let got = run_face_jacobians(&gpu, &FaceJacobians::new(&gpu).unwrap(), &verts, &faces);
    assert_close("face_jacobian", &got, &want, 1e-5, 1e-4);
}

#[test]
fn face_jacobians_match_the_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let kernel = FaceJacobians::new(&gpu).unwrap();
    for faces_count in [0usize, 1, 255, 256, 257, 1_000_000] {
        let mut rng = Rng::new(faces_count as u64);
        let vertex_count = faces_count / 2 + 3;
        let vertices: Vec<f32> = (0..3 * vertex_count).map(|_| rng.unit() - 0.5).collect();
        let mut faces: Vec<u32> = (0..3 * faces_count).map(|_| rng.next_u32() % vertex_count as u32).collect();
        if faces_count > 0 {
            // A zero-area face (repeated vertex) must still give a finite frame.
            faces[1] = faces[0];
        }
        let got = run_face_jacobians(&gpu, &kernel, &vertices, &faces);
        let v64: Vec<[f64; 3]> = vertices.chunks(3).map(|c| [c[0].into(), c[1].into(), c[2].into()]).collect();
        let f3: Vec<[u32; 3]> = faces.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        let want: Vec<f32> = face_jacobians_cpu(&v64, &f3).iter().flatten().map(|&x| x as f32).collect();
        assert!(got.iter().all(|v| v.is_finite()), "non-finite frame for {faces_count} faces");
        // Near-degenerate random faces amplify float32 rounding in the third column.
        assert_close(&format!("face_jacobian, {faces_count} faces"), &got, &want, 1e-5, 1e-3);
    }
}

#[test]
fn a_face_with_an_out_of_range_vertex_gets_a_nan_frame() {
    let gpu = gpu();
    let got = run_face_jacobians(&gpu, &FaceJacobians::new(&gpu).unwrap(), &[0.0; 9], &[0, 1, 2, 0, 1, 3]);
    assert!(got[..9].iter().all(|v| v.is_finite()) && got[9..].iter().all(|v| v.is_nan()), "{got:?}");
}

struct LiftCase {
    local: Vec<f32>,    // planar [10][n]
    frames: Vec<f32>,   // planar [12][n]
    d_lifted: Vec<f32>, // planar [9][n]
}

fn run_lift(gpu: &Gpu, lift: &Lift, case: &LiftCase) -> (Vec<f32>, Vec<f32>) {
    let n = case.local.len() / LOCAL_CHANNELS;
    let local = upload(gpu, &case.local, "local");
    let frames = upload(gpu, &case.frames, "frames");
    let d_lifted = upload(gpu, &case.d_lifted, "d_lifted");
    let lifted = alloc(gpu, LIFTED_CHANNELS * n, "lifted");
    let d_local = alloc(gpu, LOCAL_CHANNELS * n, "d_local");
    let [out, grads] = record_and_read(gpu, [&lifted, &d_local], |rec| {
        lift.record(rec, LiftInputs { local: &local, frames: &frames, n }, &lifted);
        lift.record_backward(rec, LiftInputs { local: &local, frames: &frames, n }, &d_lifted, &d_local);
    });
    (out, grads)
}

#[test]
fn lift_matches_the_reference_vectors() {
    let reference = Reference::open("lift");
    let get = |name: &str| reference.f32(name);
    let n = reference.tensors().tensor("mu").unwrap().shape()[0];
    let local_rows: Vec<f32> = (0..n)
        .flat_map(|i| {
            [&get("mu_local")[3 * i..3 * i + 3], &get("quat")[4 * i..4 * i + 4], &get("log_scale")[3 * i..3 * i + 3]]
                .concat()
        })
        .collect();
    let frame_rows: Vec<f32> = (0..n)
        .flat_map(|i| [&get("jacobian")[9 * i..9 * i + 9], &get("position")[3 * i..3 * i + 3]].concat())
        .collect();
    let grad_rows: Vec<f32> =
        (0..n).flat_map(|i| [&get("d_cov6")[6 * i..6 * i + 6], &get("d_mu")[3 * i..3 * i + 3]].concat()).collect();
    let case = LiftCase {
        local: planar(&local_rows, LOCAL_CHANNELS),
        frames: planar(&frame_rows, FRAME_CHANNELS),
        d_lifted: planar(&grad_rows, LIFTED_CHANNELS),
    };
    let gpu = gpu();
    let (lifted, d_local) = run_lift(&gpu, &Lift::new(&gpu).unwrap(), &case);
    let lifted = interleaved(&lifted, LIFTED_CHANNELS);
    let d_local = interleaved(&d_local, LOCAL_CHANNELS);
    let pick = |rows: &[f32], width: usize, from: usize, count: usize| -> Vec<f32> {
        rows.chunks(width).flat_map(|r| r[from..from + count].to_vec()).collect()
    };
    assert_close("cov6", &pick(&lifted, 9, 0, 6), &get("cov6"), 1e-5, 1e-4);
    assert_close("mu", &pick(&lifted, 9, 6, 3), &get("mu"), 1e-5, 1e-4);
    assert_close("d_mu_local", &pick(&d_local, 10, 0, 3), &get("d_mu_local"), 1e-4, 1e-3);
    assert_close("d_quat", &pick(&d_local, 10, 3, 4), &get("d_quat"), 1e-4, 1e-3);
    assert_close("d_log_scale", &pick(&d_local, 10, 7, 3), &get("d_log_scale"), 1e-4, 1e-3);
}

/// One texel in float64: local Gaussian, frame J and T, upstream d_cov6 and d_mu.
type Texel = (LocalGaussian, [[f64; 3]; 3], [f64; 3], [f64; 6], [f64; 3]);

fn random_case(n: usize, seed: u64) -> (LiftCase, Vec<Texel>) {
    let mut rng = Rng::new(seed);
    let mut uniform = |a: f32, b: f32| a + (b - a) * rng.unit();
    let mut local_rows = Vec::with_capacity(n * LOCAL_CHANNELS);
    let mut frame_rows = Vec::with_capacity(n * FRAME_CHANNELS);
    let mut grad_rows = Vec::with_capacity(n * LIFTED_CHANNELS);
    let mut texels = Vec::new();
    for _ in 0..n {
        // μˡ and quaternion in [-1, 1), log-scales in [-3, 0.5).
        let l: Vec<f32> = (0..10).map(|c| if c < 7 { uniform(-1.0, 1.0) } else { uniform(-3.0, 0.5) }).collect();
        let f: Vec<f32> = (0..12).map(|_| uniform(-0.5, 0.5)).collect();
        let g: Vec<f32> = (0..9).map(|_| uniform(-1.0, 1.0)).collect();
        let (l64, jt64, g64) = (f64s(&l), f64s(&f), f64s(&g));
        texels.push((
            LocalGaussian {
                mu: [l64[0], l64[1], l64[2]],
                quat: [l64[3], l64[4], l64[5], l64[6]],
                log_scale: [l64[7], l64[8], l64[9]],
            },
            [[jt64[0], jt64[1], jt64[2]], [jt64[3], jt64[4], jt64[5]], [jt64[6], jt64[7], jt64[8]]],
            [jt64[9], jt64[10], jt64[11]],
            [g64[0], g64[1], g64[2], g64[3], g64[4], g64[5]],
            [g64[6], g64[7], g64[8]],
        ));
        local_rows.extend(l);
        frame_rows.extend(f);
        grad_rows.extend(g);
    }
    let case = LiftCase {
        local: planar(&local_rows, LOCAL_CHANNELS),
        frames: planar(&frame_rows, FRAME_CHANNELS),
        d_lifted: planar(&grad_rows, LIFTED_CHANNELS),
    };
    (case, texels)
}

#[test]
fn lift_matches_the_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let lift = Lift::new(&gpu).unwrap();
    for n in [0usize, 1, 255, 256, 257, 1_000_000] {
        let (case, texels) = random_case(n, n as u64);
        let (lifted, _) = run_lift(&gpu, &lift, &case);
        let want: Vec<f32> = texels
            .iter()
            .flat_map(|(g, j, t, _, _)| {
                let (cov, mu) = lift_cpu(g, j, *t);
                cov.into_iter().chain(mu).map(|x| x as f32).collect::<Vec<_>>()
            })
            .collect();
        assert_close(&format!("lift of {n}"), &interleaved(&lifted, LIFTED_CHANNELS), &want, 1e-5, 1e-4);
    }
}

#[test]
fn lift_adjoint_matches_central_finite_differences() {
    let gpu = gpu();
    let lift = Lift::new(&gpu).unwrap();
    let n = 64;
    let (case, texels) = random_case(n, 4242);
    let (_, d_local) = run_lift(&gpu, &lift, &case);
    let d_local = interleaved(&d_local, LOCAL_CHANNELS);
    let h = 1e-6;
    for (i, (g, j, t, d_cov6, d_mu)) in texels.iter().enumerate() {
        for k in 0..LOCAL_CHANNELS {
            let nudge = |delta: f64| {
                let mut p = *g;
                match k {
                    0..=2 => p.mu[k] += delta,
                    3..=6 => p.quat[k - 3] += delta,
                    _ => p.log_scale[k - 7] += delta,
                }
                lift_loss_cpu(&p, j, *t, d_cov6, d_mu)
            };
            let fd = (nudge(h) - nudge(-h)) / (2.0 * h);
            let got = f64::from(d_local[i * LOCAL_CHANNELS + k]);
            assert!(
                (got - fd).abs() <= 1e-4 + 1e-3 * fd.abs(),
                "texel {i}, channel {k}: adjoint {got}, finite difference {fd}"
            );
        }
    }
}

#[test]
fn texel_frames_match_the_cpu_reference() {
    use engine::kernels::texel::texel_frames::{texel_frames_cpu, FrameMesh, TexelCoverage, TexelFrames, NO_FACE};
    let gpu = gpu();
    let jac_kernel = FaceJacobians::new(&gpu).unwrap();
    let frames_kernel = TexelFrames::new(&gpu).unwrap();
    let mut rng = Rng::new(31);
    let (vertex_count, face_count) = (500usize, 900usize);
    let vertices: Vec<f32> = (0..3 * vertex_count).map(|_| rng.unit() - 0.5).collect();
    let faces: Vec<u32> = (0..3 * face_count).map(|_| rng.next_u32() % vertex_count as u32).collect();
    for n in [0usize, 1, 257, 37 * 41, 300_000] {
        let texel_faces: Vec<u32> = (0..n)
            .map(|_| if rng.next_u32().is_multiple_of(5) { NO_FACE } else { rng.next_u32() % face_count as u32 })
            .collect();
        let bary: Vec<f32> = (0..n)
            .flat_map(|_| {
                let (a, b) = (rng.unit(), rng.unit());
                let (a, b) = if a + b > 1.0 { (1.0 - a, 1.0 - b) } else { (a, b) };
                [a, b, 1.0 - a - b]
            })
            .collect();
        let (v, f) = (upload(&gpu, &vertices, "vertices"), upload(&gpu, &faces, "faces"));
        let j = alloc(&gpu, 9 * face_count, "jacobians");
        let tf = upload(&gpu, &texel_faces, "texel faces");
        let tb = upload(&gpu, &bary, "texel barycentrics");
        let frames = alloc(&gpu, 12 * n, "frames");
        let [out] = record_and_read(&gpu, [&frames], |rec| {
            jac_kernel.record(rec, &v, &f, &j);
            frames_kernel.record(
                rec,
                FrameMesh { jacobians: &j, vertices: &v, faces: &f },
                &TexelCoverage { faces: &tf, barycentrics: &tb },
                &frames,
            );
        });
        let v64: Vec<[f64; 3]> = vertices.chunks(3).map(|c| [c[0].into(), c[1].into(), c[2].into()]).collect();
        let f3: Vec<[u32; 3]> = faces.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        let b64: Vec<[f64; 3]> = bary.chunks(3).map(|c| [c[0].into(), c[1].into(), c[2].into()]).collect();
        let want: Vec<f32> = texel_frames_cpu(&face_jacobians_cpu(&v64, &f3), &v64, &f3, &texel_faces, &b64)
            .iter()
            .map(|&x| x as f32)
            .collect();
        // Random faces include near-degenerate ones, whose third column amplifies float32
        // rounding (as in the face-Jacobian edge-size test); the reference vectors use 1e-4.
        assert_close(&format!("texel frames, n = {n}"), &out, &want, 1e-5, 1e-3);
    }
}
