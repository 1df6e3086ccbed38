//! Fill: `dst[offset + i] = value` for `i < n`, 32-bit words (fill f32 data through
//! `Buffer::cast::<u32>()` and `f32::to_bits`).
//!
//! Direct: `n` known at record time. Indirect: `n = min(count[0], capacity)` read on the GPU,
//! the dispatch sized for `capacity`. One invocation per element, 256 per workgroup.
//! Panics if `offset + n` (or `offset + capacity`) exceeds `dst`.

use crate::buffer::{Buffer, BufferRange};
use crate::kernel::Kernel;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};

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
        assert!(
            offset.checked_add(n).is_some_and(|end| end <= dst.len()),
            "fill of {n} at {offset} overflows \"{}\" (len {})",
            dst.name(),
            dst.len()
        );
        if n == 0 {
            return;
        }
        let params = FillParams { n: as_u32(n, "fill n"), offset: as_u32(offset, "fill offset"), value };
        rec.dispatch(&self.direct, &[bind("Dst", dst)], &params, groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }

    /// Records a fill of `min(count[0], capacity)` words; `count` is a GPU buffer range.
    pub fn record_indirect(
        &self,
        rec: &mut Recorder,
        dst: &Buffer<u32>,
        offset: usize,
        capacity: usize,
        count: BufferRange<'_>,
        value: u32,
    ) {
        assert!(
            offset.checked_add(capacity).is_some_and(|end| end <= dst.len()),
            "fill capacity {capacity} at {offset} overflows \"{}\" (len {})",
            dst.name(),
            dst.len()
        );
        if capacity == 0 {
            return;
        }
        let params = FillParams { n: as_u32(capacity, "fill capacity"), offset: as_u32(offset, "fill offset"), value };
        rec.dispatch(
            &self.indirect,
            &[bind("Dst", dst), bind("Count", count)],
            &params,
            groups_for(capacity, ELEMENTWISE_WORKGROUP as usize),
        );
    }
}
