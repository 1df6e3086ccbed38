//! Copy: `dst[dst_offset + i] = src[src_offset + i]` for `i < n`, 32-bit words, on the compute
//! queue (so it fuses with kernels without a transfer-stage barrier). Offsets are in elements
//! and need no descriptor alignment. `src` and `dst` must not overlap within one buffer.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::{as_u32, assert_span, dispatch_elementwise};

pub use crate::kernels::generated::{CopyParams, COPY};

/// CPU reference.
pub fn copy_cpu(src: &[u32], src_offset: usize, dst: &mut [u32], dst_offset: usize, n: usize) {
    dst[dst_offset..dst_offset + n].copy_from_slice(&src[src_offset..src_offset + n]);
}

/// The copy kernel.
#[derive(Debug, Clone)]
pub struct Copy {
    kernel: Kernel<CopyParams>,
}

impl Copy {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &COPY)? })
    }

    /// Records the copy of `n` words.
    pub fn record(
        &self,
        rec: &mut Recorder,
        src: &Buffer<u32>,
        src_offset: usize,
        dst: &Buffer<u32>,
        dst_offset: usize,
        n: usize,
    ) {
        assert_span(src, src_offset, n, "words read");
        assert_span(dst, dst_offset, n, "words written");
        let params = CopyParams {
            n: as_u32(n, "copy n"),
            src_offset: as_u32(src_offset, "src offset"),
            dst_offset: as_u32(dst_offset, "dst offset"),
        };
        dispatch_elementwise(rec, &self.kernel, &[bind("Src", src), bind("Dst", dst)], &params, n);
    }
}
