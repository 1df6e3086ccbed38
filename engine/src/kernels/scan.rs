//! Exclusive prefix sum of `u32` (wrapping), any length, reduce-then-scan: no kernel relies on
//! forward progress between workgroups.
//!
//! - Inputs: `src` (n words), optionally `n` from a GPU buffer (`count[0]`, clamped to the
//!   capacity given at record time). Outputs: `dst[i] = src[0] + … + src[i-1]` (mod 2^32) and
//!   the total in `total[0]` (or in scratch when the caller does not ask). `src` may equal `dst`.
//! - Blocks of [`SCAN_BLOCK`] = 2048 words (256 threads × 8). For `n > 2048` the block sums
//!   form the next level, recursively, until one workgroup can scan them; every level lives in
//!   the caller's scratch ([`ExclusiveScan::scratch_requirements`]).
//! - Inputs longer than one binding may cover (`maxStorageBufferRange`: 128 MiB on lavapipe)
//!   are scanned in chunks; each chunk's top-level pass starts from the previous chunk's
//!   running total, which stays on the GPU.
//! - Dispatches per chunk: `2·L + 1` for `L` levels above the input (L = 0 for n ≤ 2048, 1 up
//!   to 4M, 2 beyond).

use crate::buffer::{Buffer, BufferRange};
use crate::kernel::{Kernel, KernelDecl};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::generated::SCAN_FLAG_CARRY_IN;
use super::{as_u32, groups_for, kernels, with_count, GpuCount};

/// Words per scan block.
pub const SCAN_BLOCK: usize = 2048;
const SCAN_BLOCK_SHIFT: u32 = 11;

pub use crate::kernels::generated::{
    ScanParams, SCAN_DOWNSWEEP, SCAN_DOWNSWEEP_INDIRECT, SCAN_REDUCE, SCAN_REDUCE_INDIRECT, SCAN_SINGLE,
    SCAN_SINGLE_INDIRECT,
};

/// CPU reference: exclusive scan (wrapping) and the total.
pub fn exclusive_scan_cpu(src: &[u32]) -> (Vec<u32>, u32) {
    let mut running = 0u32;
    let out = src
        .iter()
        .map(|&v| {
            let before = running;
            running = running.wrapping_add(v);
            before
        })
        .collect();
    (out, running)
}

/// Word counts of the levels above the input for `n` elements (empty when one block suffices).
pub fn level_counts(n: usize) -> Vec<usize> {
    let mut levels = Vec::new();
    let mut count = n;
    while count > SCAN_BLOCK {
        count = count.div_ceil(SCAN_BLOCK);
        levels.push(count);
    }
    levels
}

/// The three kernels of one count source (the host's `n`, or `count[0]` on the GPU).
#[derive(Debug, Clone)]
struct Pipelines {
    reduce: Kernel<ScanParams>,
    downsweep: Kernel<ScanParams>,
    single: Kernel<ScanParams>,
}

impl Pipelines {
    fn new(ctx: &Context, [reduce, downsweep, single]: [&'static KernelDecl; 3]) -> Result<Self> {
        let [reduce, downsweep, single] = kernels(ctx, [reduce, downsweep, single])?;
        Ok(Self { reduce, downsweep, single })
    }
}

/// The caller's scratch buffer from a word offset on.
#[derive(Debug, Clone, Copy)]
struct Scratch<'a> {
    buffer: &'a Buffer<u32>,
    offset: usize,
}

impl<'a> Scratch<'a> {
    fn range(&self, start: usize, len: usize) -> BufferRange<'a> {
        self.buffer.range(self.offset + start, len)
    }
}

/// One chunk's bindings and where its running total comes from and goes.
struct Chunk<'a> {
    base: usize,
    len: usize,
    src: BufferRange<'a>,
    dst: BufferRange<'a>,
    carry_in: Option<BufferRange<'a>>,
    total: BufferRange<'a>,
}

/// The scan kernels (direct and indirect-count variants).
#[derive(Debug, Clone)]
pub struct ExclusiveScan {
    direct: Pipelines,
    indirect: Pipelines,
    align_words: usize,
    chunk_words: usize,
}

impl ExclusiveScan {
    /// Creates the six pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        let caps = ctx.caps();
        let align_words = (caps.storage_buffer_offset_alignment as usize).div_ceil(4).max(1);
        assert!(
            SCAN_BLOCK.is_multiple_of(align_words),
            "storage offset alignment {} does not divide a scan block",
            caps.storage_buffer_offset_alignment
        );
        let chunk_words = ((caps.max_storage_buffer_range as usize / 4) / SCAN_BLOCK * SCAN_BLOCK).max(SCAN_BLOCK);
        Ok(Self {
            direct: Pipelines::new(ctx, [&SCAN_REDUCE, &SCAN_DOWNSWEEP, &SCAN_SINGLE])?,
            indirect: Pipelines::new(ctx, [&SCAN_REDUCE_INDIRECT, &SCAN_DOWNSWEEP_INDIRECT, &SCAN_SINGLE_INDIRECT])?,
            align_words,
            chunk_words: chunk_words.min(u32::MAX as usize / 2),
        })
    }

    /// Elements per chunk on this device (inputs longer than this are scanned in pieces).
    pub fn chunk_len(&self) -> usize {
        self.chunk_words
    }

    /// Scratch words a scan of up to `max_n` elements needs: two running-total slots, then
    /// every level of one chunk, each at a storage-buffer offset alignment.
    pub fn scratch_requirements(&self, max_n: usize) -> usize {
        self.layout(max_n).last().map_or(2 * self.align_words, |&(start, len)| start + len)
    }

    /// `(start, len)` in words of every level in scratch; running-total slots at 0 and align.
    fn layout(&self, max_n: usize) -> Vec<(usize, usize)> {
        let mut start = 2 * self.align_words;
        level_counts(max_n.min(self.chunk_words))
            .into_iter()
            .map(|len| {
                let level = (start, len);
                start = (start + len).next_multiple_of(self.align_words);
                level
            })
            .collect()
    }

    /// Records the scan of the first `n` words of `src` into `dst`.
    pub fn record(
        &self,
        rec: &mut Recorder,
        src: &Buffer<u32>,
        dst: &Buffer<u32>,
        n: usize,
        total: Option<BufferRange<'_>>,
        scratch: &Buffer<u32>,
    ) {
        self.record_buffers(rec, src, dst, n, total, scratch, None);
    }

    /// Records the scan of `n` words of a range into another (or the same) range, using
    /// `scratch` from word `scratch_offset` (a multiple of the storage alignment) on — for
    /// kernels that keep their data inside one scratch buffer. The total goes to scratch.
    pub fn record_range(
        &self,
        rec: &mut Recorder,
        src: BufferRange<'_>,
        dst: BufferRange<'_>,
        n: usize,
        scratch: &Buffer<u32>,
        scratch_offset: usize,
    ) {
        assert!(src.bytes() >= 4 * n as u64 && dst.bytes() >= 4 * n as u64, "scan of {n} words overflows its ranges");
        assert!(
            scratch_offset.is_multiple_of(self.align_words),
            "scan scratch offset {scratch_offset} is not aligned to {} words",
            self.align_words
        );
        self.record_chunks(
            rec,
            src.sub(0, 4 * n as u64),
            dst.sub(0, 4 * n as u64),
            n,
            None,
            Scratch { buffer: scratch, offset: scratch_offset },
            None,
        );
    }

    /// Records the scan of `min(count[0], capacity)` words, the count read on the GPU.
    pub fn record_indirect(
        &self,
        rec: &mut Recorder,
        src: &Buffer<u32>,
        dst: &Buffer<u32>,
        n: GpuCount<'_>,
        total: Option<BufferRange<'_>>,
        scratch: &Buffer<u32>,
    ) {
        self.record_buffers(rec, src, dst, n.capacity, total, scratch, Some(n.count));
    }

    /// The scan of the first `n` words of whole buffers, scratch from word 0 on; `count` as in
    /// `record_chunks`.
    #[allow(clippy::too_many_arguments)]
    fn record_buffers<'a>(
        &self,
        rec: &mut Recorder,
        src: &'a Buffer<u32>,
        dst: &'a Buffer<u32>,
        n: usize,
        total: Option<BufferRange<'a>>,
        scratch: &'a Buffer<u32>,
        count: Option<BufferRange<'a>>,
    ) {
        src.assert_holds(n, format_args!("the source of a scan of {n} words"));
        dst.assert_holds(n, format_args!("the destination of a scan of {n} words"));
        let scratch = Scratch { buffer: scratch, offset: 0 };
        self.record_chunks(rec, src.range(0, n), dst.range(0, n), n, total, scratch, count);
    }

    /// The scan of `n` words, with the indirect pipelines reading `count[0]` when `count` is
    /// `Some` (`n` is then the capacity).
    #[allow(clippy::too_many_arguments)]
    fn record_chunks<'a>(
        &self,
        rec: &mut Recorder,
        src: BufferRange<'a>,
        dst: BufferRange<'a>,
        n: usize,
        total: Option<BufferRange<'a>>,
        scratch: Scratch<'a>,
        count: Option<BufferRange<'a>>,
    ) {
        let needed = self.scratch_requirements(n);
        let available = scratch.buffer.len().saturating_sub(scratch.offset);
        assert!(
            available >= needed,
            "scan of {n} words needs {needed} scratch words; \"{}\" has {available} from word {}",
            scratch.buffer.name(),
            scratch.offset
        );
        let chunks = n.div_ceil(self.chunk_words).max(1);
        let slot = |i: usize| scratch.range((i % 2) * self.align_words, 1);
        for c in 0..chunks {
            let base = c * self.chunk_words;
            let len = (n - base).min(self.chunk_words);
            let last = c + 1 == chunks;
            let chunk = Chunk {
                base,
                len,
                src: if len == 0 { src } else { src.sub(4 * base as u64, 4 * len as u64) },
                dst: if len == 0 { dst } else { dst.sub(4 * base as u64, 4 * len as u64) },
                carry_in: (c > 0).then(|| slot(c - 1)),
                total: if last { total.unwrap_or_else(|| slot(c)) } else { slot(c) },
            };
            self.record_chunk(rec, &chunk, scratch, count);
        }
    }

    fn record_chunk<'a>(
        &self,
        rec: &mut Recorder,
        chunk: &Chunk<'a>,
        scratch: Scratch<'a>,
        count: Option<BufferRange<'a>>,
    ) {
        let k = if count.is_some() { &self.indirect } else { &self.direct };
        let levels = self.layout(chunk.len);
        let level_len = |level: usize| if level == 0 { chunk.len } else { levels[level - 1].1 };
        // Direct: `n` is the level's own count. Indirect: `n` is the chunk's capacity and the
        // shader derives the level's count from count[0], chunk_base and level_shift.
        let params = |level: usize, flags: u32| match count {
            None => ScanParams { n: as_u32(level_len(level), "scan n"), level_shift: 0, chunk_base: 0, flags },
            Some(_) => ScanParams {
                n: as_u32(chunk.len, "scan chunk"),
                level_shift: SCAN_BLOCK_SHIFT * level as u32,
                chunk_base: as_u32(chunk.base, "scan chunk base"),
                flags,
            },
        };
        let level_range = |level: usize| -> BufferRange<'a> {
            let (start, len) = levels[level - 1];
            scratch.range(start, len)
        };
        let top = levels.len();
        for level in 0..top {
            let input = if level == 0 { chunk.src } else { level_range(level) };
            let binds = with_count(vec![bind("Src", input), bind("BlockSums", level_range(level + 1))], count);
            rec.dispatch(&k.reduce, &binds, &params(level, 0), groups_for(level_len(level), SCAN_BLOCK));
        }
        let (top_src, top_dst) = if top == 0 { (chunk.src, chunk.dst) } else { (level_range(top), level_range(top)) };
        let flags = if chunk.carry_in.is_some() { SCAN_FLAG_CARRY_IN } else { 0 };
        // Without a carry the binding is unread; the total slot stands in for it.
        let carry = chunk.carry_in.unwrap_or(chunk.total);
        let binds = with_count(
            vec![bind("Src", top_src), bind("Dst", top_dst), bind("Total", chunk.total), bind("CarryIn", carry)],
            count,
        );
        rec.dispatch(&k.single, &binds, &params(top, flags), 1);
        for level in (0..top).rev() {
            let (input, output) =
                if level == 0 { (chunk.src, chunk.dst) } else { (level_range(level), level_range(level)) };
            let binds = with_count(
                vec![bind("Src", input), bind("BlockOffsets", level_range(level + 1)), bind("Dst", output)],
                count,
            );
            rec.dispatch(&k.downsweep, &binds, &params(level, 0), groups_for(level_len(level), SCAN_BLOCK));
        }
    }
}
