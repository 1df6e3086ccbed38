//! The opacity side of the antialiased mode ([`super::project::ProjectMode::Antialiased`];
//! `splat/compensate.comp`): the opacities the binning and the rasterizer read are the scene's
//! times the projection's compensations, and the adjoint splits their gradient back.
//!
//! - Forward: `effective [N] = opacities [N] · compensations [N]`.
//! - Adjoint: from `d_effective [N]` writes `d_opacities = d_effective · compensations` and
//!   `d_compensations = d_effective · opacities` (written, not accumulated; no atomics).
//! - One Gaussian per invocation, 256 per workgroup, tiled past 65,535 workgroups.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::super::{as_u32, dispatch_elementwise, kernels};

pub use crate::kernels::generated::{
    CompensateParams, SPLAT_COMPENSATE as COMPENSATE, SPLAT_COMPENSATE_BACKWARD as COMPENSATE_BACKWARD,
};

/// The factors every buffer of a record call shares: the scene's opacities and the
/// projection's compensations, `[N]` each.
#[derive(Debug, Clone, Copy)]
pub struct Factors<'a> {
    /// `[N]` in `[0, 1]`.
    pub opacities: &'a Buffer<f32>,
    /// `[N]` in `[0, 1]`.
    pub compensations: &'a Buffer<f32>,
}

/// The two kernels.
#[derive(Debug)]
pub struct Compensate {
    forward: Kernel<CompensateParams>,
    backward: Kernel<CompensateParams>,
}

impl Compensate {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        let [forward, backward] = kernels(ctx, [&COMPENSATE, &COMPENSATE_BACKWARD])?;
        Ok(Self { forward, backward })
    }

    fn check(factors: Factors<'_>, n: usize) -> CompensateParams {
        factors.opacities.assert_holds(n, format_args!("the opacities of {n} Gaussians"));
        factors.compensations.assert_holds(n, format_args!("the compensations of {n} Gaussians"));
        CompensateParams { n: as_u32(n, "Gaussians") }
    }

    /// Records `effective = opacities · compensations` for the first `n` Gaussians.
    pub fn record(&self, rec: &mut Recorder, factors: Factors<'_>, effective: &Buffer<f32>, n: usize) {
        let params = Self::check(factors, n);
        effective.assert_holds(n, format_args!("the compensated opacities of {n} Gaussians"));
        let binds = [
            bind("Opacities", factors.opacities.range(0, n.max(1))),
            bind("Compensations", factors.compensations.range(0, n.max(1))),
            bind("Effective", effective.range(0, n.max(1))),
        ];
        dispatch_elementwise(rec, &self.forward, &binds, &params, n);
    }

    /// Records the adjoint: `d_opacities` and `d_compensations` from `d_effective`.
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        factors: Factors<'_>,
        d_effective: &Buffer<f32>,
        [d_opacities, d_compensations]: [&Buffer<f32>; 2],
        n: usize,
    ) {
        let params = Self::check(factors, n);
        for (buffer, what) in [
            (d_effective, "upstream gradient"),
            (d_opacities, "opacity gradient"),
            (d_compensations, "compensation gradient"),
        ] {
            buffer.assert_holds(n, format_args!("the {what} of {n} Gaussians"));
        }
        let binds = [
            bind("Opacities", factors.opacities.range(0, n.max(1))),
            bind("Compensations", factors.compensations.range(0, n.max(1))),
            bind("EffectiveGrad", d_effective.range(0, n.max(1))),
            bind("OpacitiesGrad", d_opacities.range(0, n.max(1))),
            bind("CompensationsGrad", d_compensations.range(0, n.max(1))),
        ];
        dispatch_elementwise(rec, &self.backward, &binds, &params, n);
    }
}
