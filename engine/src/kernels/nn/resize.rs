//! Bilinear resize with PyTorch `F.interpolate(mode="bilinear", align_corners=False)` semantics
//! (no antialias) of a planar `[C][H][W]` map to `[C][OH][OW]`, and its adjoint.
//!
//! - Per axis, `src = (dst + 0.5)·in/out − 0.5` clamped below at 0, `i0 = ⌊src⌋`,
//!   `i1 = min(i0 + 1, in − 1)`, weights `(1 − l, l)` with `l = src − i0` (PyTorch's scale
//!   when an output size is given).
//! - Adjoint by gather (one input element per invocation over the outputs that read it):
//!   deterministic, and `d_x` is fully written, so it needs no zeroing pass.
//! - Buffers bound whole from element 0; sizes checked (caller bugs panic).

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

pub use crate::kernels::generated::{ResizeParams, NN_RESIZE_BILINEAR, NN_RESIZE_BILINEAR_BACKWARD};

/// Source and destination sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResizeShape {
    /// Channels.
    pub channels: usize,
    /// Source `(rows, columns)`, both positive.
    pub src: (usize, usize),
    /// Destination `(rows, columns)`, both positive.
    pub dst: (usize, usize),
}

impl ResizeShape {
    fn checked(self) -> Self {
        assert!(
            self.src.0 > 0 && self.src.1 > 0 && self.dst.0 > 0 && self.dst.1 > 0,
            "resize {self:?}: spatial sizes must be positive"
        );
        self
    }

    /// Source elements.
    pub fn src_len(&self) -> usize {
        self.channels * self.src.0 * self.src.1
    }

    /// Destination elements.
    pub fn dst_len(&self) -> usize {
        self.channels * self.dst.0 * self.dst.1
    }
}

/// The two source indices an output index reads along one axis, and the second one's weight.
type Taps = (usize, usize, f64);

fn axis(o: usize, n_in: usize, n_out: usize) -> Taps {
    let scale = n_in as f64 / n_out as f64;
    let src = ((o as f64 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (src.floor() as usize).min(n_in - 1);
    (i0, (i0 + 1).min(n_in - 1), src - i0 as f64)
}

/// Calls `f(o, src, rows, columns)` for every output element `o`, with `src(row, column)` the
/// index of a source element in `o`'s channel and the two source rows and columns `o` reads:
/// the sampling both CPU references walk.
fn for_each_output(shape: ResizeShape, mut f: impl FnMut(usize, &dyn Fn(usize, usize) -> usize, Taps, Taps)) {
    let ((h, w), (oh, ow)) = (shape.src, shape.dst);
    for c in 0..shape.channels {
        let src = |yy: usize, xx: usize| (c * h + yy) * w + xx;
        for oy in 0..oh {
            let rows = axis(oy, h, oh);
            for ox in 0..ow {
                f((c * oh + oy) * ow + ox, &src, rows, axis(ox, w, ow));
            }
        }
    }
}

/// CPU reference (float64).
pub fn resize_cpu(shape: ResizeShape, x: &[f64]) -> Vec<f64> {
    let shape = shape.checked();
    assert_eq!(x.len(), shape.src_len(), "resize input length");
    let mut y = vec![0.0; shape.dst_len()];
    for_each_output(shape, |o, src, (y0, y1, ly), (x0, x1, lx)| {
        let v = |yy: usize, xx: usize| x[src(yy, xx)];
        y[o] = (1.0 - ly) * ((1.0 - lx) * v(y0, x0) + lx * v(y0, x1)) + ly * ((1.0 - lx) * v(y1, x0) + lx * v(y1, x1));
    });
    y
}

/// CPU reference of the adjoint (float64, scatter form).
pub fn resize_backward_cpu(shape: ResizeShape, d_y: &[f64]) -> Vec<f64> {
    let shape = shape.checked();
    assert_eq!(d_y.len(), shape.dst_len(), "resize d_y length");
    let mut d_x = vec![0.0; shape.src_len()];
    for_each_output(shape, |o, src, (y0, y1, ly), (x0, x1, lx)| {
        for (yy, wy) in [(y0, 1.0 - ly), (y1, ly)] {
            for (xx, wx) in [(x0, 1.0 - lx), (x1, lx)] {
                d_x[src(yy, xx)] += wy * wx * d_y[o];
            }
        }
    });
    d_x
}

/// The resize kernels.
#[derive(Debug, Clone)]
pub struct Resize {
    forward: Kernel<ResizeParams>,
    backward: Kernel<ResizeParams>,
}

impl Resize {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self {
            forward: Kernel::new(ctx, &NN_RESIZE_BILINEAR)?,
            backward: Kernel::new(ctx, &NN_RESIZE_BILINEAR_BACKWARD)?,
        })
    }

    fn params(shape: ResizeShape) -> ResizeParams {
        ResizeParams {
            channels: as_u32(shape.channels, "channels"),
            in_height: as_u32(shape.src.0, "height"),
            in_width: as_u32(shape.src.1, "width"),
            out_height: as_u32(shape.dst.0, "height"),
            out_width: as_u32(shape.dst.1, "width"),
            scale_y: (shape.src.0 as f64 / shape.dst.0 as f64) as f32,
            scale_x: (shape.src.1 as f64 / shape.dst.1 as f64) as f32,
        }
    }

    /// Records `y = resize(x)`.
    pub fn record(&self, rec: &mut Recorder, shape: ResizeShape, x: &Buffer<f32>, y: &Buffer<f32>) {
        let shape = shape.checked();
        Self::record_pass(rec, &self.forward, shape, (x, shape.src_len()), (y, shape.dst_len()));
    }

    /// Records `d_x = resizeᵀ(d_y)` (overwrites `d_x`).
    pub fn record_backward(&self, rec: &mut Recorder, shape: ResizeShape, d_y: &Buffer<f32>, d_x: &Buffer<f32>) {
        let shape = shape.checked();
        Self::record_pass(rec, &self.backward, shape, (d_y, shape.dst_len()), (d_x, shape.src_len()));
    }

    /// Either direction reads `src` and writes every element of `dst`, one per invocation
    /// (`len` is what each buffer must hold).
    fn record_pass(
        rec: &mut Recorder,
        kernel: &Kernel<ResizeParams>,
        shape: ResizeShape,
        (src, src_len): (&Buffer<f32>, usize),
        (dst, dst_len): (&Buffer<f32>, usize),
    ) {
        src.assert_holds(src_len, format_args!("the input of resize {shape:?}"));
        dst.assert_holds(dst_len, format_args!("the output of resize {shape:?}"));
        as_u32(shape.src_len().max(shape.dst_len()), "resize elements");
        rec.dispatch(
            kernel,
            &[bind("Src", src), bind("Dst", dst)],
            &Self::params(shape),
            groups_for(dst_len, ELEMENTWISE_WORKGROUP as usize),
        );
    }
}
