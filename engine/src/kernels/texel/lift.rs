//! Lift texel-local Gaussians to global space and its adjoint, one texel per invocation.
//!
//! - Inputs (planar, `n` texels): `local [10][n]` = μˡ (3), quaternion `(w, x, y, z)` (4,
//!   unnormalized, normalized before use), log-scale (3) — the first 10 channels of the
//!   geometry decoder's output; `frames [12][n]` = `J` row-major (9) and position `T` (3).
//! - Output: `lifted [9][n]` = Σ as `(xx, xy, xz, yy, yz, zz)` (6) and μ (3) — the first 9
//!   channels of the sampling payload. `μ = J μˡ + T`, `Σ = J R S Sᵀ Rᵀ Jᵀ`, `S = diag(e^s)`.
//! - Adjoint: from `d_lifted [9][n]` (d_cov6 counts off-diagonals once) to `d_local [10][n]`;
//!   `J` and `T` get no gradient (they come from the tracked mesh).
//! - A zero quaternion is a caller bug (no direction to normalize): its outputs are NaN.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, dispatch_elementwise};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

/// Channels of the local input.
pub const LOCAL_CHANNELS: usize = 10;
/// Channels of the frame input.
pub const FRAME_CHANNELS: usize = 12;
/// Channels of the lifted output.
pub const LIFTED_CHANNELS: usize = 9;

pub use crate::kernels::generated::{LiftParams, LIFT, LIFT_BACKWARD};

/// One texel's local Gaussian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalGaussian {
    /// μˡ.
    pub mu: [f64; 3],
    /// `(w, x, y, z)`, not necessarily unit.
    pub quat: [f64; 4],
    /// Log of the three scales.
    pub log_scale: [f64; 3],
}

type Mat = [[f64; 3]; 3];

fn mul(a: &Mat, b: &Mat) -> Mat {
    let mut c = [[0.0; 3]; 3];
    for r in 0..3 {
        for k in 0..3 {
            c[r][k] = (0..3).map(|m| a[r][m] * b[m][k]).sum();
        }
    }
    c
}

fn transpose(a: &Mat) -> Mat {
    let mut t = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            t[c][r] = a[r][c];
        }
    }
    t
}

/// Rotation of a unit quaternion `(w, x, y, z)`, gsplat's convention (row-major).
pub fn rotation(q: [f64; 4]) -> Mat {
    let [w, x, y, z] = q;
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// CPU reference (float64): `(cov6, μ)` for one texel with frame `j` (row-major) and `t`.
pub fn lift_cpu(g: &LocalGaussian, j: &Mat, t: [f64; 3]) -> ([f64; 6], [f64; 3]) {
    let norm = g.quat.iter().map(|v| v * v).sum::<f64>().sqrt();
    let r = rotation(g.quat.map(|v| v / norm));
    let d = g.log_scale.map(|s| (2.0 * s).exp());
    let rd = [
        [r[0][0] * d[0], r[0][1] * d[1], r[0][2] * d[2]],
        [r[1][0] * d[0], r[1][1] * d[1], r[1][2] * d[2]],
        [r[2][0] * d[0], r[2][1] * d[1], r[2][2] * d[2]],
    ];
    let m = mul(&rd, &transpose(&r));
    let cov = mul(&mul(j, &m), &transpose(j));
    let mu = [0, 1, 2].map(|row| (0..3).map(|c| j[row][c] * g.mu[c]).sum::<f64>() + t[row]);
    ([cov[0][0], cov[0][1], cov[0][2], cov[1][1], cov[1][2], cov[2][2]], mu)
}

/// The loss `Σ d_cov6 · cov6 + d_μ · μ` whose gradient the adjoint computes (for finite
/// differences).
pub fn lift_loss_cpu(g: &LocalGaussian, j: &Mat, t: [f64; 3], d_cov6: &[f64; 6], d_mu: &[f64; 3]) -> f64 {
    let (cov, mu) = lift_cpu(g, j, t);
    cov.iter().zip(d_cov6).map(|(a, b)| a * b).sum::<f64>() + mu.iter().zip(d_mu).map(|(a, b)| a * b).sum::<f64>()
}

/// What both directions read, for `n` texels: `local [10][n]` and `frames [12][n]` (planar
/// maps with channel stride `n`).
#[derive(Debug, Clone, Copy)]
pub struct LiftInputs<'a> {
    /// The texel-local Gaussians.
    pub local: &'a Buffer<f32>,
    /// The texel frames.
    pub frames: &'a Buffer<f32>,
    /// Texels.
    pub n: usize,
}

impl LiftInputs<'_> {
    fn check(&self) -> usize {
        check("local", self.local, LOCAL_CHANNELS, self.n);
        check("frames", self.frames, FRAME_CHANNELS, self.n);
        self.n
    }
}

/// The lift kernels.
#[derive(Debug, Clone)]
pub struct Lift {
    forward: Kernel<LiftParams>,
    backward: Kernel<LiftParams>,
}

fn check(what: &str, buffer: &Buffer<f32>, channels: usize, n: usize) {
    buffer.assert_holds(channels * n, format_args!("the {what} of the lift of {n} texels ({channels} channels)"));
}

impl Lift {
    /// Creates both pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { forward: Kernel::new(ctx, &LIFT)?, backward: Kernel::new(ctx, &LIFT_BACKWARD)? })
    }

    /// Records `lifted = lift(io.local, io.frames)`.
    pub fn record(&self, rec: &mut Recorder, io: LiftInputs<'_>, lifted: &Buffer<f32>) {
        let n = io.check();
        check("lifted", lifted, LIFTED_CHANNELS, n);
        let binds = [bind("Local", io.local), bind("Frames", io.frames), bind("Lifted", lifted)];
        dispatch_elementwise(rec, &self.forward, &binds, &LiftParams { n: as_u32(n, "texels") }, n);
    }

    /// Records `d_local = adjoint(io.local, io.frames, d_lifted)`.
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        io: LiftInputs<'_>,
        d_lifted: &Buffer<f32>,
        d_local: &Buffer<f32>,
    ) {
        let n = io.check();
        check("d_lifted", d_lifted, LIFTED_CHANNELS, n);
        check("d_local", d_local, LOCAL_CHANNELS, n);
        let binds = [
            bind("Local", io.local),
            bind("Frames", io.frames),
            bind("LiftedGrad", d_lifted),
            bind("LocalGrad", d_local),
        ];
        dispatch_elementwise(rec, &self.backward, &binds, &LiftParams { n: as_u32(n, "texels") }, n);
    }
}
