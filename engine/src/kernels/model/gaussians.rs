//! The splatting inputs from the sampled payload, and the adjoint (`glsl/model/gaussians.comp`).
//!
//! - Input: `samples [13][N]` planar (covariance 0..6, mean 6..9, rgb 9..12, opacity logit 12;
//!   see [`super::PAYLOAD_CHANNELS`]). The covariances are used in place: the projection reads
//!   `samples` as its `[6][N]` covariance buffer (its first 6N floats).
//! - Forward outputs: `means [3][N]`, `colors [3][N]`, `opacities [N] = sigmoid(logit)`.
//! - Adjoint: from `d_means`, `d_colors`, `d_opacities` and the forward's `opacities`, writes
//!   channels 6..13 of `d_samples [13][N]` (`d_logit = d_o·o·(1 − o)`). Channels 0..6 belong to
//!   the projection adjoint, which writes them in place (pass `d_samples` as its covariance
//!   gradient); this kernel never touches them.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, dispatch_elementwise};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::PAYLOAD_CHANNELS;

pub use crate::kernels::generated::{GaussiansParams, MODEL_GAUSSIANS, MODEL_GAUSSIANS_BACKWARD};

/// The splatting inputs of `N` Gaussians (planar).
#[derive(Debug, Clone, Copy)]
pub struct GaussianInputs<'a> {
    /// `[3][N]`.
    pub means: &'a Buffer<f32>,
    /// `[3][N]`.
    pub colors: &'a Buffer<f32>,
    /// `[N]`.
    pub opacities: &'a Buffer<f32>,
}

/// CPU reference (float64): `(means, colors, opacities)` from `samples [13][N]`.
pub fn gaussians_cpu(samples: &[f64], n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    assert_eq!(samples.len(), PAYLOAD_CHANNELS * n, "samples are [13][N]");
    let means = samples[6 * n..9 * n].to_vec();
    let colors = samples[9 * n..12 * n].to_vec();
    let opacities = samples[12 * n..].iter().map(|&l| 1.0 / (1.0 + (-l).exp())).collect();
    (means, colors, opacities)
}

/// CPU reference of the adjoint: channels 6..13 of `d_samples` (channels 0..6 zero).
pub fn gaussians_backward_cpu(opacities: &[f64], d_means: &[f64], d_colors: &[f64], d_opacities: &[f64]) -> Vec<f64> {
    let n = opacities.len();
    let mut d = vec![0.0; PAYLOAD_CHANNELS * n];
    d[6 * n..9 * n].copy_from_slice(d_means);
    d[9 * n..12 * n].copy_from_slice(d_colors);
    for i in 0..n {
        d[12 * n + i] = d_opacities[i] * opacities[i] * (1.0 - opacities[i]);
    }
    d
}

/// Both kernels.
#[derive(Debug, Clone)]
pub struct Gaussians {
    forward: Kernel<GaussiansParams>,
    backward: Kernel<GaussiansParams>,
}

impl Gaussians {
    /// Creates both pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self {
            forward: Kernel::new(ctx, &MODEL_GAUSSIANS)?,
            backward: Kernel::new(ctx, &MODEL_GAUSSIANS_BACKWARD)?,
        })
    }

    fn check_inputs(out: &GaussianInputs<'_>, n: usize) {
        out.means.assert_holds(3 * n, format_args!("the means of {n} Gaussians"));
        out.colors.assert_holds(3 * n, format_args!("the colors of {n} Gaussians"));
        out.opacities.assert_holds(n, format_args!("the opacities of {n} Gaussians"));
    }

    /// Records the forward split of the first `n` samples.
    pub fn record(&self, rec: &mut Recorder, samples: &Buffer<f32>, out: &GaussianInputs<'_>, n: usize) {
        samples.assert_holds(PAYLOAD_CHANNELS * n, format_args!("the samples of {n} Gaussians"));
        Self::check_inputs(out, n);
        let binds = [
            bind("Samples", samples.range(0, PAYLOAD_CHANNELS * n)),
            bind("Means", out.means),
            bind("Colors", out.colors),
            bind("Opacities", out.opacities),
        ];
        dispatch_elementwise(rec, &self.forward, &binds, &GaussiansParams { n: as_u32(n, "Gaussians") }, n);
    }

    /// Records the adjoint: `grads` are the gradients of the splatting inputs, `opacities` the
    /// forward's; writes channels 6..13 of `d_samples`.
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        opacities: &Buffer<f32>,
        grads: &GaussianInputs<'_>,
        d_samples: &Buffer<f32>,
        n: usize,
    ) {
        opacities.assert_holds(n, format_args!("the opacities of {n} Gaussians"));
        Self::check_inputs(grads, n);
        d_samples.assert_holds(PAYLOAD_CHANNELS * n, format_args!("the sample gradients of {n} Gaussians"));
        // The shader indexes channels by n, so the whole [13][N] run is bound; it writes
        // channels 6..13 only.
        let binds = [
            bind("Opacities", opacities),
            bind("MeansGrad", grads.means),
            bind("ColorsGrad", grads.colors),
            bind("OpacitiesGrad", grads.opacities),
            bind("SamplesGrad", d_samples.range(0, PAYLOAD_CHANNELS * n)),
        ];
        dispatch_elementwise(rec, &self.backward, &binds, &GaussiansParams { n: as_u32(n, "Gaussians") }, n);
    }
}
