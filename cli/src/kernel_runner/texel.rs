//! Runner adapters for the texel kernels: grid sample, face Jacobians, lift.

use engine::kernels::texel::face_jacobian::FaceJacobians;
use engine::kernels::texel::grid_sample::{GridSample, GridSampleInverse, MapShape, SampleInputs};
use engine::kernels::texel::lift::{Lift, LiftInputs, FRAME_CHANNELS, LIFTED_CHANNELS, LOCAL_CHANNELS};
use engine::{Buffer, Context, MemoryKind};

use super::dims::{C, D2, D3, D4, D6, F, H, N, V, W};
use super::tensors::{interleaved, planar, Outputs};
use super::{f32_tensor, grad, i32_tensor, KernelInfo, RunnerError, Session, TensorInfo};

pub(super) fn upload(ctx: &Context, data: &[f32], name: &str) -> Result<Buffer<f32>, RunnerError> {
    Ok(Buffer::from_slice(ctx, if data.is_empty() { &[0.0] } else { data }, MemoryKind::DeviceLocal, name)?)
}

pub(super) fn scratch(ctx: &Context, len: usize, name: &str) -> Result<Buffer<f32>, RunnerError> {
    Ok(Buffer::new(ctx, len.max(1), MemoryKind::DeviceLocal, name)?)
}

pub(super) fn download(ctx: &Context, buffer: &Buffer<f32>, len: usize) -> Result<Vec<f32>, RunnerError> {
    let mut all = ctx.download(buffer)?;
    all.truncate(len);
    Ok(all)
}

const GS_INPUT: TensorInfo = f32_tensor("input", &[C, H, W]);
const GS_GRID: TensorInfo = f32_tensor("grid", &[N, D2]);
const GS_OUTPUT: TensorInfo = f32_tensor("output", &[N, C]);
const GS_D_OUTPUT: TensorInfo = f32_tensor("d_output", &[N, C]);

/// Grid sample.
pub static GRID_SAMPLE: KernelInfo = KernelInfo {
    name: "grid_sample",
    about: "bilinear sampling, zeros padding, align_corners=False (PyTorch grid_sample)",
    params: &[],
    inputs: &[GS_INPUT, GS_GRID],
    outputs: &[GS_OUTPUT],
    upstream: &[GS_D_OUTPUT],
    grads: &[grad("d_input", GS_INPUT), grad("d_grid", GS_GRID)],
    unit: "points",
    run: run_grid_sample,
};

fn run_grid_sample(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let map = s.f32(&GS_INPUT)?;
    let grid = s.f32(&GS_GRID)?;
    let (c, h, w, n) = (s.size("C"), s.size("H"), s.size("W"), s.size("N"));
    let d_out = if s.backward { s.f32(&GS_D_OUTPUT)? } else { Vec::new() };
    let shape = MapShape { channels: c, height: h, width: w };
    let kernel = GridSample::new(s.ctx)?;
    let inverse = GridSampleInverse::new(s.ctx, &kernel, h, w, n)?;
    let (map_b, grid_b) = (upload(s.ctx, &map, "input")?, upload(s.ctx, &grid, "grid")?);
    let d_out_b = upload(s.ctx, &planar(&d_out, c), "d_output")?;
    let (out_b, d_map_b, d_grid_b) =
        (scratch(s.ctx, c * n, "output")?, scratch(s.ctx, shape.len(), "d_input")?, scratch(s.ctx, 2 * n, "d_grid")?);
    let inputs = SampleInputs { map: &map_b, shape, points: &grid_b, n };
    s.execute(n, &|rec| kernel.record(rec, inputs, &out_b), &|rec| {
        kernel.record_inverse(rec, &grid_b, &inverse);
        kernel.record_backward(rec, inputs, &inverse, &d_out_b, &d_map_b, &d_grid_b)
    })?;
    let mut out = Outputs::default();
    out.f32("output", vec![n, c], interleaved(&download(s.ctx, &out_b, c * n)?, c));
    if s.backward {
        out.f32("d_input", vec![c, h, w], download(s.ctx, &d_map_b, shape.len())?);
        out.f32("d_grid", vec![n, 2], download(s.ctx, &d_grid_b, 2 * n)?);
    }
    Ok(out)
}

const FJ_VERTS: TensorInfo = f32_tensor("verts", &[V, D3]);
const FJ_FACES: TensorInfo = i32_tensor("faces", &[F, D3]);

/// Face Jacobians.
pub static FACE_JACOBIAN: KernelInfo = KernelInfo {
    name: "face_jacobian",
    about: "per-face frame J = [v1-v0, v2-v0, n/sqrt(|n|)], row-major (no adjoint: meshes are data)",
    params: &[],
    inputs: &[FJ_VERTS, FJ_FACES],
    outputs: &[f32_tensor("jacobian", &[F, D3, D3])],
    upstream: &[],
    grads: &[],
    unit: "faces",
    run: run_face_jacobian,
};

fn run_face_jacobian(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let verts = s.f32(&FJ_VERTS)?;
    let faces = s.i32(&FJ_FACES)?;
    let (v, f) = (s.size("V"), s.size("F"));
    if let Some((i, &bad)) = faces.iter().enumerate().find(|(_, &x)| x < 0 || x as usize >= v) {
        return Err(RunnerError::BadParam {
            name: "faces".into(),
            reason: format!("faces[{}][{}] = {bad} is out of range for {v} vertices", i / 3, i % 3),
        });
    }
    let kernel = FaceJacobians::new(s.ctx)?;
    let verts_b = upload(s.ctx, &verts, "verts")?;
    let faces_u: Vec<u32> = faces.iter().map(|&x| x as u32).collect();
    let faces_b = Buffer::from_slice(
        s.ctx,
        if faces_u.is_empty() { &[0, 0, 0] } else { &faces_u },
        MemoryKind::DeviceLocal,
        "faces",
    )?;
    let jac_b = scratch(s.ctx, 9 * f, "jacobian")?;
    // An empty face list still binds a three-index buffer; record only real faces.
    let faces_view = if f == 0 { None } else { Some(&faces_b) };
    s.execute(
        f,
        &|rec| {
            if let Some(faces) = faces_view {
                kernel.record(rec, &verts_b, faces, &jac_b)
            }
        },
        &|_| {},
    )?;
    let mut out = Outputs::default();
    out.f32("jacobian", vec![f, 3, 3], download(s.ctx, &jac_b, 9 * f)?);
    Ok(out)
}

const L_MU_LOCAL: TensorInfo = f32_tensor("mu_local", &[N, D3]);
const L_QUAT: TensorInfo = f32_tensor("quat", &[N, D4]);
const L_LOG_SCALE: TensorInfo = f32_tensor("log_scale", &[N, D3]);
const L_JACOBIAN: TensorInfo = f32_tensor("jacobian", &[N, D3, D3]);
const L_POSITION: TensorInfo = f32_tensor("position", &[N, D3]);
const L_D_MU: TensorInfo = f32_tensor("d_mu", &[N, D3]);
const L_D_COV6: TensorInfo = f32_tensor("d_cov6", &[N, D6]);

/// Lift.
pub static LIFT: KernelInfo = KernelInfo {
    name: "lift",
    about: "texel-local Gaussian to global: mu = J mu_local + position, cov = J R S S^T R^T J^T as (xx,xy,xz,yy,yz,zz)",
    params: &[],
    inputs: &[L_MU_LOCAL, L_QUAT, L_LOG_SCALE, L_JACOBIAN, L_POSITION],
    outputs: &[f32_tensor("mu", &[N, D3]), f32_tensor("cov6", &[N, D6])],
    upstream: &[L_D_MU, L_D_COV6],
    grads: &[grad("d_mu_local", L_MU_LOCAL), grad("d_quat", L_QUAT), grad("d_log_scale", L_LOG_SCALE)],
    unit: "texels",
    run: run_lift,
};

fn rows(parts: &[(&[f32], usize)], n: usize) -> Vec<f32> {
    (0..n).flat_map(|i| parts.iter().flat_map(move |(data, k)| data[i * k..(i + 1) * k].iter().copied())).collect()
}

fn columns(rows: &[f32], width: usize, from: usize, count: usize) -> Vec<f32> {
    rows.chunks(width).flat_map(|r| r[from..from + count].iter().copied()).collect()
}

fn run_lift(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let (mu_local, quat, log_scale, jac, pos) =
        (s.f32(&L_MU_LOCAL)?, s.f32(&L_QUAT)?, s.f32(&L_LOG_SCALE)?, s.f32(&L_JACOBIAN)?, s.f32(&L_POSITION)?);
    let n = s.size("N");
    if let Some(i) = quat.chunks(4).position(|q| q.iter().all(|&x| x == 0.0)) {
        return Err(RunnerError::BadParam {
            name: "quat".into(),
            reason: format!("row {i} is the zero quaternion, which has no rotation"),
        });
    }
    let (d_mu, d_cov6) =
        if s.backward { (s.f32(&L_D_MU)?, s.f32(&L_D_COV6)?) } else { (vec![0.0; 3 * n], vec![0.0; 6 * n]) };
    let local = planar(&rows(&[(&mu_local, 3), (&quat, 4), (&log_scale, 3)], n), LOCAL_CHANNELS);
    let frames = planar(&rows(&[(&jac, 9), (&pos, 3)], n), FRAME_CHANNELS);
    let d_lifted = planar(&rows(&[(&d_cov6, 6), (&d_mu, 3)], n), LIFTED_CHANNELS);
    let kernel = Lift::new(s.ctx)?;
    let (local_b, frames_b, d_lifted_b) =
        (upload(s.ctx, &local, "local")?, upload(s.ctx, &frames, "frames")?, upload(s.ctx, &d_lifted, "d_lifted")?);
    let (lifted_b, d_local_b) =
        (scratch(s.ctx, LIFTED_CHANNELS * n, "lifted")?, scratch(s.ctx, LOCAL_CHANNELS * n, "d_local")?);
    let inputs = LiftInputs { local: &local_b, frames: &frames_b, n };
    s.execute(n, &|rec| kernel.record(rec, inputs, &lifted_b), &|rec| {
        kernel.record_backward(rec, inputs, &d_lifted_b, &d_local_b)
    })?;
    let lifted = interleaved(&download(s.ctx, &lifted_b, LIFTED_CHANNELS * n)?, LIFTED_CHANNELS);
    let mut out = Outputs::default();
    out.f32("mu", vec![n, 3], columns(&lifted, 9, 6, 3));
    out.f32("cov6", vec![n, 6], columns(&lifted, 9, 0, 6));
    if s.backward {
        let d_local = interleaved(&download(s.ctx, &d_local_b, LOCAL_CHANNELS * n)?, LOCAL_CHANNELS);
        out.f32("d_mu_local", vec![n, 3], columns(&d_local, 10, 0, 3));
        out.f32("d_quat", vec![n, 4], columns(&d_local, 10, 3, 4));
        out.f32("d_log_scale", vec![n, 3], columns(&d_local, 10, 7, 3));
    }
    Ok(out)
}
