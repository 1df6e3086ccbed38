//! Per-texel frames `J_uv`, `T_uv` for one frame of the tracked mesh: the face Jacobian of the
//! face covering each texel (from [`super::face_jacobian`]) and the barycentric interpolation of
//! the deformed vertices, written as the planar `frames [12][n]` the lift reads. Texels covered
//! by no face (`NO_FACE`) get the identity frame and position 0.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, dispatch_elementwise};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

pub use super::uv_raster::NO_FACE;

pub use crate::kernels::generated::{TexelFrameParams, TEXEL_FRAMES};

/// CPU reference (float64): planar `[12][n]`.
pub fn texel_frames_cpu(
    jacobians: &[[f64; 9]],
    vertices: &[[f64; 3]],
    faces: &[[u32; 3]],
    texel_faces: &[u32],
    barycentrics: &[[f64; 3]],
) -> Vec<f64> {
    let n = texel_faces.len();
    let mut frames = vec![0.0; 12 * n];
    for (i, &f) in texel_faces.iter().enumerate() {
        if f == NO_FACE {
            for k in [0, 4, 8] {
                frames[k * n + i] = 1.0;
            }
            continue;
        }
        let f = f as usize;
        for k in 0..9 {
            frames[k * n + i] = jacobians[f][k];
        }
        for axis in 0..3 {
            frames[(9 + axis) * n + i] =
                (0..3).map(|c| barycentrics[i][c] * vertices[faces[f][c] as usize][axis]).sum();
        }
    }
    frames
}

/// Inputs fixed per template: which face covers each texel, and where.
#[derive(Debug)]
pub struct TexelCoverage<'a> {
    /// `[n]`, [`NO_FACE`] where uncovered; every other entry must be a valid face index.
    pub faces: &'a Buffer<u32>,
    /// `[n][3]`.
    pub barycentrics: &'a Buffer<f32>,
}

/// One frame of the tracked mesh: its deformed vertices and faces and their face frames.
#[derive(Debug, Clone, Copy)]
pub struct FrameMesh<'a> {
    /// `[F][9]`, from [`super::face_jacobian`].
    pub jacobians: &'a Buffer<f32>,
    /// `[V][3]`.
    pub vertices: &'a Buffer<f32>,
    /// `[F][3]`.
    pub faces: &'a Buffer<u32>,
}

/// The texel-frame kernel.
#[derive(Debug, Clone)]
pub struct TexelFrames {
    kernel: Kernel<TexelFrameParams>,
}

impl TexelFrames {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &TEXEL_FRAMES)? })
    }

    /// Records `frames [12][n]` for the `n = coverage.faces.len()` texels.
    pub fn record(&self, rec: &mut Recorder, mesh: FrameMesh<'_>, coverage: &TexelCoverage<'_>, frames: &Buffer<f32>) {
        let FrameMesh { jacobians, vertices, faces } = mesh;
        let n = coverage.faces.len();
        coverage.barycentrics.assert_holds(3 * n, format_args!("the barycentrics of {n} texels"));
        frames.assert_holds(12 * n, format_args!("the frames of {n} texels"));
        assert!(jacobians.len() >= 9 * (faces.len() / 3), "one Jacobian per face is needed");
        let binds = [
            bind("Jacobians", jacobians),
            bind("Vertices", vertices),
            bind("Faces", faces),
            bind("TexelFaces", coverage.faces),
            bind("TexelBarycentrics", coverage.barycentrics),
            bind("Frames", frames),
        ];
        dispatch_elementwise(rec, &self.kernel, &binds, &TexelFrameParams { n: as_u32(n, "texels") }, n);
    }
}
