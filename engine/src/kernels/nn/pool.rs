//! 2×2 max pool, stride 2, and its adjoint (`glsl/nn/max_pool.comp`), on planar `[C][H][W]`
//! float32 at element offsets, with a float64 CPU reference.
//!
//! - Floor mode (PyTorch `max_pool2d(2)`, flax `max_pool((2,2), strides=(2,2))`): output
//!   `[C][⌊H/2⌋][⌊W/2⌋]`; an odd last row/column is dropped and gets gradient 0. `H` or `W` of 1
//!   gives an empty output (nothing is dispatched forward; the adjoint writes zeros).
//! - Ties: the first maximum in row-major window order wins (strict `>`, PyTorch's CPU kernel);
//!   a NaN always wins, so NaN propagates.
//! - Adjoint in gather form (each input element checks whether it is its window's argmax):
//!   deterministic, no atomics; `d_x` is written, or added to (fan-out).
//! - Push constants and the shared header are the decoder layers' ([`super::NnParams`]).

use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::layer::At;
use super::{NnParams, NN_FLAG_ACCUMULATE};

pub use crate::kernels::generated::{NN_MAX_POOL, NN_MAX_POOL_BACKWARD};

const WORKGROUP: usize = 256;

/// `(channels, rows, columns)` of a pool input; the output is `(c, h/2, w/2)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoolShape {
    /// Channels.
    pub channels: usize,
    /// Input rows.
    pub height: usize,
    /// Input columns.
    pub width: usize,
}

impl PoolShape {
    /// Output rows.
    pub fn out_height(&self) -> usize {
        self.height / 2
    }
    /// Output columns.
    pub fn out_width(&self) -> usize {
        self.width / 2
    }
    /// Input elements.
    pub fn input_len(&self) -> usize {
        self.channels * self.height * self.width
    }
    /// Output elements.
    pub fn output_len(&self) -> usize {
        self.channels * self.out_height() * self.out_width()
    }
    fn params(&self) -> NnParams {
        NnParams {
            in_channels: as_u32(self.channels, "pool channels"),
            in_height: as_u32(self.height, "pool height"),
            in_width: as_u32(self.width, "pool width"),
            out_channels: as_u32(self.channels, "pool channels"),
            out_height: self.out_height() as u32,
            out_width: self.out_width() as u32,
            ..NnParams::default()
        }
    }
}

/// The pool kernels.
#[derive(Debug, Clone)]
pub struct MaxPool {
    forward: Kernel<NnParams>,
    backward: Kernel<NnParams>,
}

impl MaxPool {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { forward: Kernel::new(ctx, &NN_MAX_POOL)?, backward: Kernel::new(ctx, &NN_MAX_POOL_BACKWARD)? })
    }

    /// Records `y = maxpool(x)`.
    pub fn record_forward(&self, rec: &mut Recorder, shape: PoolShape, x: At<'_>, y: At<'_>) {
        let mut p = shape.params();
        p.in_offset = x.check(shape.input_len(), "pool x");
        p.out_offset = y.check(shape.output_len(), "pool y");
        p.count = as_u32(shape.output_len(), "pool outputs");
        if p.count > 0 {
            rec.dispatch(
                &self.forward,
                &[bind("In", x.buffer), bind("Out", y.buffer)],
                &p,
                groups_for(shape.output_len(), WORKGROUP),
            );
        }
    }

    /// Records `d_x (+)= maxpoolᵀ(d_y)` routed to each window's argmax in `x`.
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        shape: PoolShape,
        x: At<'_>,
        d_y: At<'_>,
        d_x: At<'_>,
        accumulate: bool,
    ) {
        let mut p = shape.params();
        p.x_offset = x.check(shape.input_len(), "pool x");
        p.in_offset = d_y.check(shape.output_len(), "pool d_y");
        p.out_offset = d_x.check(shape.input_len(), "pool d_x");
        p.count = as_u32(shape.input_len(), "pool inputs");
        p.flags = if accumulate { NN_FLAG_ACCUMULATE } else { 0 };
        if p.count > 0 {
            rec.dispatch(
                &self.backward,
                &[bind("In", d_y.buffer), bind("X", x.buffer), bind("Out", d_x.buffer)],
                &p,
                groups_for(shape.input_len(), WORKGROUP),
            );
        }
    }
}

/// Row-major index (0..4) of the first maximum of window `(i, j)` of channel `c` (NaN wins).
fn argmax(shape: PoolShape, x: &[f64], c: usize, i: usize, j: usize) -> usize {
    let at = |k: usize| x[(c * shape.height + 2 * i + k / 2) * shape.width + 2 * j + k % 2];
    let (mut best, mut arg) = (at(0), 0);
    for k in 1..4 {
        let v = at(k);
        if v > best || v.is_nan() {
            (best, arg) = (v, k);
        }
    }
    arg
}

/// CPU reference of the forward pass (float64).
pub fn max_pool_cpu(shape: PoolShape, x: &[f64]) -> Vec<f64> {
    assert_eq!(x.len(), shape.input_len(), "pool input length");
    let (oh, ow) = (shape.out_height(), shape.out_width());
    let mut y = Vec::with_capacity(shape.output_len());
    for c in 0..shape.channels {
        for i in 0..oh {
            for j in 0..ow {
                let k = argmax(shape, x, c, i, j);
                y.push(x[(c * shape.height + 2 * i + k / 2) * shape.width + 2 * j + k % 2]);
            }
        }
    }
    y
}

/// CPU reference of the adjoint (float64): `d_x` with each window's `d_y` at its argmax.
pub fn max_pool_adjoint_cpu(shape: PoolShape, x: &[f64], d_y: &[f64]) -> Vec<f64> {
    assert_eq!(d_y.len(), shape.output_len(), "pool d_y length");
    let (oh, ow) = (shape.out_height(), shape.out_width());
    let mut d_x = vec![0.0; shape.input_len()];
    for c in 0..shape.channels {
        for i in 0..oh {
            for j in 0..ow {
                let k = argmax(shape, x, c, i, j);
                d_x[(c * shape.height + 2 * i + k / 2) * shape.width + 2 * j + k % 2] = d_y[(c * oh + i) * ow + j];
            }
        }
    }
    d_x
}
