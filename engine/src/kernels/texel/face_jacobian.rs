//! Face frames from deformed vertices `[V][3]` and faces `[F][3]` (u32), written row-major
//! `[F][3][3]`, one of two kinds ([`FaceFrame`]):
//!
//! - [`FaceFrame::Jacobian`] (the paper's): `J_f = [v1 − v0, v2 − v0, n/√max(‖n‖, 1e-20)]`
//!   (columns), `n = (v1 − v0) × (v2 − v0)`. Zero-area faces give a finite frame with a zero
//!   third column.
//! - [`FaceFrame::ScaledRotation`] (GaussianAvatars', the deformation ablation): `J_f = k·R`,
//!   `R = [t, b, n̂]` with `t = e1/‖e1‖`, `n̂ = n/‖n‖`, `b = n̂ × t` (orthonormal, right-handed) and
//!   `k = (‖e1‖ + |b·e2|)/2`, the mean of one edge and the height over it: a rotation and one
//!   isotropic scale per face, no shear or stretch. A face with `‖e1‖` or `‖n‖` below 1e-20 gets
//!   `k·I` with `k = (‖e1‖ + ‖e2‖)/2`. For a right isosceles face (`e1 ⟂ e2`, `‖e1‖ = ‖e2‖`) both
//!   kinds are the same matrix.
//!
//! Neither has an adjoint: the mesh is an input, not trained.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, dispatch_elementwise};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

pub use crate::kernels::generated::{FaceJacobianParams, FACE_JACOBIAN};

/// Which frame each face gets (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FaceFrame {
    /// `[e1, e2, n/√‖n‖]`.
    #[default]
    Jacobian,
    /// `k·[t, b, n̂]`.
    ScaledRotation,
}

pub use crate::kernels::generated::FACE_SCALED_ROTATION;

/// CPU reference of [`FaceFrame::ScaledRotation`] (float64): row-major `[F][9]`.
pub fn face_scaled_rotations_cpu(vertices: &[[f64; 3]], faces: &[[u32; 3]]) -> Vec<[f64; 9]> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross =
        |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    faces
        .iter()
        .map(|f| {
            let v = |k: usize| vertices[f[k] as usize];
            let (e1, e2) = (sub(v(1), v(0)), sub(v(2), v(0)));
            let n = cross(e1, e2);
            let (e1_len, n_len) = (dot(e1, e1).sqrt(), dot(n, n).sqrt());
            let mut j = [0.0; 9];
            if e1_len < 1e-20 || n_len < 1e-20 {
                let k = 0.5 * (e1_len + dot(e2, e2).sqrt());
                for d in 0..3 {
                    j[4 * d] = k;
                }
                return j;
            }
            let t = e1.map(|x| x / e1_len);
            let n_hat = n.map(|x| x / n_len);
            let b = cross(n_hat, t);
            let k = 0.5 * (e1_len + dot(b, e2).abs());
            for r in 0..3 {
                j[3 * r] = k * t[r];
                j[3 * r + 1] = k * b[r];
                j[3 * r + 2] = k * n_hat[r];
            }
            j
        })
        .collect()
}

/// CPU reference of either kind.
pub fn face_frames_cpu(frame: FaceFrame, vertices: &[[f64; 3]], faces: &[[u32; 3]]) -> Vec<[f64; 9]> {
    match frame {
        FaceFrame::Jacobian => face_jacobians_cpu(vertices, faces),
        FaceFrame::ScaledRotation => face_scaled_rotations_cpu(vertices, faces),
    }
}

/// CPU reference of [`FaceFrame::Jacobian`] (float64): row-major `[F][9]`.
pub fn face_jacobians_cpu(vertices: &[[f64; 3]], faces: &[[u32; 3]]) -> Vec<[f64; 9]> {
    faces
        .iter()
        .map(|f| {
            let v = |k: usize| vertices[f[k] as usize];
            let (v0, v1, v2) = (v(0), v(1), v(2));
            let e1 = [v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]];
            let e2 = [v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]];
            let n = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
            let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let root = norm.max(1e-20).sqrt();
            let mut j = [0.0; 9];
            for r in 0..3 {
                j[3 * r] = e1[r];
                j[3 * r + 1] = e2[r];
                j[3 * r + 2] = n[r] / root;
            }
            j
        })
        .collect()
}

/// The face-Jacobian kernel.
#[derive(Debug, Clone)]
pub struct FaceJacobians {
    kernel: Kernel<FaceJacobianParams>,
}

impl FaceJacobians {
    /// Creates the pipeline of the paper's Jacobian frames.
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_frame(ctx, FaceFrame::Jacobian)
    }

    /// Creates the pipeline of `frame`'s kind.
    pub fn with_frame(ctx: &Context, frame: FaceFrame) -> Result<Self> {
        let decl = match frame {
            FaceFrame::Jacobian => &FACE_JACOBIAN,
            FaceFrame::ScaledRotation => &FACE_SCALED_ROTATION,
        };
        Ok(Self { kernel: Kernel::new(ctx, decl)? })
    }

    /// Records the frames of all `faces.len() / 3` faces into `jacobians` (`[F][9]`).
    pub fn record(&self, rec: &mut Recorder, vertices: &Buffer<f32>, faces: &Buffer<u32>, jacobians: &Buffer<f32>) {
        assert!(vertices.len().is_multiple_of(3) && faces.len().is_multiple_of(3), "vertices and faces are triples");
        let face_count = faces.len() / 3;
        jacobians.assert_holds(9 * face_count, format_args!("the frames of {face_count} faces"));
        let params =
            FaceJacobianParams { faces: as_u32(face_count, "faces"), vertices: as_u32(vertices.len() / 3, "vertices") };
        let binds = [bind("Vertices", vertices), bind("Faces", faces), bind("Jacobians", jacobians)];
        dispatch_elementwise(rec, &self.kernel, &binds, &params, face_count);
    }
}
