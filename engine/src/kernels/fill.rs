//! Fill: `dst[offset + i] = value` for `i < n`, 32-bit words (fill f32 data through
//! `Buffer::cast::<u32>()` and `f32::to_bits`).
//!
//! Direct: `n` known at record time. Indirect: `n = min(count[0], capacity)` read on the GPU,
//! the dispatch sized for `capacity`. One invocation per element, 256 per workgroup.
//! Panics if `offset + n` (or `offset + capacity`) exceeds `dst`.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::{as_u32, assert_span, dispatch_elementwise, GpuCount};

pub use crate::kernels::generated::{FillParams, FILL, FILL_INDIRECT};

/// CPU reference.
pub fn fill_cpu(dst: &mut [u32], offset: usize, n: usize, value: u32) {
    dst[offset..offset + n].fill(value);
}

/// The fill kernels.
#[derive(Debug, Clone)]
pub struct Fill {
    direct: Kernel<FillParams>,
    indirect: Kernel<FillParams>,
}

impl Fill {
    /// Creates both pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { direct: Kernel::new(ctx, &FILL)?, indirect: Kernel::new(ctx, &FILL_INDIRECT)? })
    }

    /// Records `dst[offset..offset + n] = value`.
    pub fn record(&self, rec: &mut Recorder, dst: &Buffer<u32>, offset: usize, n: usize, value: u32) {
        assert_span(dst, offset, n, "words filled");
        let params = FillParams { n: as_u32(n, "fill n"), offset: as_u32(offset, "fill offset"), value };
        dispatch_elementwise(rec, &self.direct, &[bind("Dst", dst)], &params, n);
    }

    /// Records a fill of `min(count[0], capacity)` words.
    pub fn record_indirect(&self, rec: &mut Recorder, dst: &Buffer<u32>, offset: usize, n: GpuCount<'_>, value: u32) {
        let GpuCount { count, capacity } = n;
        assert_span(dst, offset, capacity, "words of fill capacity");
        let params = FillParams { n: as_u32(capacity, "fill capacity"), offset: as_u32(offset, "fill offset"), value };
        dispatch_elementwise(rec, &self.indirect, &[bind("Dst", dst), bind("Count", count)], &params, capacity);
    }
}
