//! The texel regularizers of DESIGN §6 (the released code's), value and gradient in one pass
//! (`glsl/model/regularizer.comp`):
//!
//! `R = λ_μ·mean_i relu(‖μˡ_i‖ − t_μ) + λ_s·mean_{i,k} relu(exp(sˡ_ik) − t_s)`
//!
//! over all `n = R²` texels of the geometry decoder's output `geometry [11][n]` (μˡ channels
//! 0..3, log-scale 7..10; the means run over `n` texels and `3n` scale entries, as
//! `torch.mean` over the released code's tensors). Defaults `λ_μ = 1e-2, t_μ = 1`,
//! `λ_s = 1, t_s = 0.6`.
//!
//! - Gradient: **added** to `d_geometry [11][n]` (channels 0..3 and 7..10; the lift adjoint
//!   writes them first), `relu'(0) = 0` as in PyTorch.
//! - Value: one pair of weighted partial sums per 256-texel workgroup in `partials
//!   [2][groups]` ([`Regularizer::partials_len`]), each summed in a fixed tree order; the host
//!   adds them when it wants the value ([`RegularizerValues::from_partials`]), so nothing is
//!   read back per iteration and the value is bit-reproducible.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::{GEOMETRY_CHANNELS, GEOMETRY_LOG_SCALE};

pub use crate::kernels::generated::{RegularizerParams, MODEL_REGULARIZER};

/// Weights and thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegularizerWeights {
    /// `λ_μ` (1e-2).
    pub mu: f32,
    /// `t_μ` (1).
    pub mu_threshold: f32,
    /// `λ_s` (1).
    pub scale: f32,
    /// `t_s` (0.6).
    pub scale_threshold: f32,
}

impl Default for RegularizerWeights {
    fn default() -> Self {
        Self { mu: 1e-2, mu_threshold: 1.0, scale: 1.0, scale_threshold: 0.6 }
    }
}

/// The two weighted terms.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RegularizerValues {
    /// `λ_μ·mean relu(‖μˡ‖ − t_μ)`.
    pub mu: f64,
    /// `λ_s·mean relu(exp(sˡ) − t_s)`.
    pub scale: f64,
}

impl RegularizerValues {
    /// Sums the kernel's `partials [2][groups]` (in order, float64).
    pub fn from_partials(partials: &[f32]) -> Self {
        assert!(partials.len().is_multiple_of(2), "partials are [2][groups]");
        let groups = partials.len() / 2;
        let sum = |s: &[f32]| s.iter().map(|&v| f64::from(v)).sum();
        Self { mu: sum(&partials[..groups]), scale: sum(&partials[groups..]) }
    }

    /// Both terms.
    pub fn total(&self) -> f64 {
        self.mu + self.scale
    }
}

/// CPU reference (float64): the value and the gradient to `geometry [11][n]` (zero outside
/// channels 0..3 and 7..10).
pub fn regularizer_cpu(geometry: &[f64], n: usize, w: RegularizerWeights) -> (RegularizerValues, Vec<f64>) {
    assert_eq!(geometry.len(), GEOMETRY_CHANNELS * n, "geometry is [11][n]");
    let mut grad = vec![0.0; geometry.len()];
    let mut value = RegularizerValues::default();
    if n == 0 {
        return (value, grad);
    }
    let (wm, ws) = (f64::from(w.mu) / n as f64, f64::from(w.scale) / (3 * n) as f64);
    let (tm, ts) = (f64::from(w.mu_threshold), f64::from(w.scale_threshold));
    for i in 0..n {
        let mu = [geometry[i], geometry[n + i], geometry[2 * n + i]];
        let norm = mu.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm > tm {
            value.mu += wm * (norm - tm);
            for c in 0..3 {
                grad[c * n + i] = wm * mu[c] / norm;
            }
        }
        for k in 0..3 {
            let at = (GEOMETRY_LOG_SCALE + k) * n + i;
            let e = geometry[at].exp();
            if e > ts {
                value.scale += ws * (e - ts);
                grad[at] = ws * e;
            }
        }
    }
    (value, grad)
}

/// The regularizer kernel.
#[derive(Debug, Clone)]
pub struct Regularizer {
    kernel: Kernel<RegularizerParams>,
}

impl Regularizer {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &MODEL_REGULARIZER)? })
    }

    /// Floats of the `partials` buffer for `n` texels.
    pub fn partials_len(n: usize) -> usize {
        2 * n.div_ceil(ELEMENTWISE_WORKGROUP as usize)
    }

    /// Records the value (into `partials`) and adds the gradient to `d_geometry`.
    pub fn record(
        &self,
        rec: &mut Recorder,
        geometry: &Buffer<f32>,
        d_geometry: &Buffer<f32>,
        partials: &Buffer<f32>,
        n: usize,
        w: RegularizerWeights,
    ) {
        for (what, b) in [("geometry", geometry), ("its gradient", d_geometry)] {
            b.assert_holds(GEOMETRY_CHANNELS * n, format_args!("the regularizer's {what} over {n} texels"));
        }
        partials.assert_holds(Self::partials_len(n), format_args!("the regularizer's partials over {n} texels"));
        if n == 0 {
            return;
        }
        let groups = groups_for(n, ELEMENTWISE_WORKGROUP as usize);
        let params = RegularizerParams {
            n: as_u32(n, "texels"),
            groups,
            mu_weight: w.mu / n as f32,
            mu_threshold: w.mu_threshold,
            scale_weight: w.scale / (3 * n) as f32,
            scale_threshold: w.scale_threshold,
        };
        let binds = [
            bind("Geometry", geometry.range(0, GEOMETRY_CHANNELS * n)),
            bind("GeometryGrad", d_geometry.range(0, GEOMETRY_CHANNELS * n)),
            bind("Partials", partials.range(0, Self::partials_len(n))),
        ];
        rec.dispatch(&self.kernel, &binds, &params, groups);
    }
}
