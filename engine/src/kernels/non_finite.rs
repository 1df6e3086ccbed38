//! Non-finite count: `count[slot] += #{ i < n : src[offset + i] is NaN or ±∞ }` over f32 data,
//! on the GPU, so a training loop learns that a gradient went bad from one word it reads back
//! anyway instead of downloading the gradient.
//!
//! - `count` is u32 words the caller zeroes (e.g. with [`super::fill::Fill`]) and reads; counts
//!   add up over calls, so several buffers (or iterations) can share one slot.
//! - The test is on the bits (exponent all ones), exact whatever float mode the driver uses.
//! - One invocation per element, 256 per workgroup; past 65,535 workgroups the recorder tiles.
//!   An atomic only per non-finite element: a finite buffer costs one read per element.
//! - Panics if `src.offset + n` exceeds `src.buffer` or `slot` is outside `count`.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::nn::layer::At;
use super::{as_u32, assert_span, dispatch_elementwise};

pub use crate::kernels::generated::{NonFiniteParams, NON_FINITE};

/// CPU reference: the count the kernel adds.
pub fn non_finite_cpu(src: &[f32], offset: usize, n: usize) -> u32 {
    src[offset..offset + n].iter().filter(|v| !v.is_finite()).count() as u32
}

/// See the module docs.
#[derive(Debug, Clone)]
pub struct NonFinite {
    kernel: Kernel<NonFiniteParams>,
}

impl NonFinite {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &NON_FINITE)? })
    }

    /// Records `count[slot] += ` the non-finite elements of `src.buffer[src.offset..][..n]`.
    pub fn record(&self, rec: &mut Recorder, src: At<'_>, n: usize, count: &Buffer<u32>, slot: usize) {
        let At { buffer: src, offset } = src;
        assert_span(src, offset, n, "floats counted");
        assert!(slot < count.len(), "count slot {slot} is outside \"{}\" (len {})", count.name(), count.len());
        let params = NonFiniteParams {
            n: as_u32(n, "non-finite n"),
            offset: as_u32(offset, "non-finite offset"),
            slot: as_u32(slot, "count slot"),
        };
        dispatch_elementwise(rec, &self.kernel, &[bind("Src", src), bind("Count", count)], &params, n);
    }
}
