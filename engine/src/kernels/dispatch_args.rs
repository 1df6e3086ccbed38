//! Indirect dispatch arguments from a GPU-side count, so a fused iteration never reads counts
//! back: `args = (min(g, 65535), ceil(g / 65535), 1)` with `g = ceil(min(count[0], capacity) /
//! items_per_group)`, the same tiling the recorder applies to direct 1-D dispatches.

use crate::buffer::BufferRange;
use crate::kernel::Kernel;
use crate::recorder::{bind, Recorder, MAX_GROUPS_PER_ROW};
use crate::{Context, Result};

use super::{as_u32, GpuCount};

pub use crate::kernels::generated::{DispatchArgsParams, DISPATCH_ARGS};

/// CPU reference.
pub fn dispatch_args_cpu(count: u32, capacity: u32, items_per_group: u32) -> [u32; 3] {
    let groups = count.min(capacity).div_ceil(items_per_group);
    [groups.min(MAX_GROUPS_PER_ROW), groups.div_ceil(MAX_GROUPS_PER_ROW).max(1), 1]
}

/// Writes indirect dispatch arguments.
#[derive(Debug, Clone)]
pub struct DispatchArgs {
    kernel: Kernel<DispatchArgsParams>,
}

impl DispatchArgs {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &DISPATCH_ARGS)? })
    }

    /// Records the computation of `args` (3 words) from `n` (its count, 1 word, and capacity).
    pub fn record(&self, rec: &mut Recorder, n: GpuCount<'_>, items_per_group: u32, args: BufferRange<'_>) {
        let GpuCount { count, capacity } = n;
        assert!(items_per_group > 0, "items_per_group must be positive");
        assert!(args.bytes() >= 12, "indirect arguments need 3 words");
        let params = DispatchArgsParams { capacity: as_u32(capacity, "capacity"), items_per_group };
        rec.dispatch(&self.kernel, &[bind("Count", count), bind("Args", args)], &params, 1);
    }
}
