//! A squared-error loss gradient for tests of the decoder stack:
//! `d_y[i] = scale·(y[offset + i] − target[i])`, the gradient of `scale/2·Σ (y − t)²`.
//! (The training losses are elsewhere.)

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, assert_span, dispatch_elementwise};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

pub use crate::kernels::generated::{SqErrorParams, NN_SQ_ERROR};

/// Squared-error gradient kernel.
#[derive(Debug, Clone)]
pub struct SqError {
    kernel: Kernel<SqErrorParams>,
}

impl SqError {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &NN_SQ_ERROR)? })
    }

    /// Records `gradient[..n] = scale·(prediction[offset..offset + n] − target[..n])`.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        rec: &mut Recorder,
        prediction: &Buffer<f32>,
        offset: usize,
        target: &Buffer<f32>,
        gradient: &Buffer<f32>,
        n: usize,
        scale: f32,
    ) {
        assert_span(prediction, offset, n, "predictions");
        target.assert_holds(n, format_args!("{n} targets"));
        gradient.assert_holds(n, format_args!("{n} gradients"));
        let p = SqErrorParams { n: as_u32(n, "n"), offset: as_u32(offset, "offset"), scale };
        let binds = [bind("Prediction", prediction), bind("Target", target), bind("Gradient", gradient)];
        dispatch_elementwise(rec, &self.kernel, &binds, &p, n);
    }
}
