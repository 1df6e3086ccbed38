//! Stable LSD radix sort of `(u32 key, u32 value)` pairs, reduce-then-scan, and the
//! order-preserving float → u32 key maps.
//!
//! - Inputs: `keys_in`, `values_in` (n each), `key_bits` in 1..=32 — only the low `key_bits`
//!   bits are compared, in the passes of [`passes`]: one pass for up to 10 bits, else
//!   `ceil(key_bits / 8)` passes of balanced width. Outputs: `keys_out`, `values_out`, sorted by
//!   `key & (2^key_bits − 1)`, pairs with equal (masked) keys in input order. Inputs are left
//!   unchanged and must not alias the outputs.
//! - Stability makes two sorts compose: sort by depth, then stably by tile id with few
//!   `key_bits`, gives (tile, depth) order without 64-bit keys.
//! - Per pass, three dispatches over tiles of [`RADIX_TILE`] pairs: upsweep (tile histograms),
//!   row scan (one workgroup per four digits scans their counts over the tiles and writes the
//!   digits' totals), downsweep (sorts the tile stably in shared memory in rounds of 4–5 digit bits,
//!   counting in registers, then scatters). No workgroup waits for another (no
//!   forward-progress assumption); no subgroup size is assumed; shared memory < 31 KiB per
//!   workgroup. See `glsl/radix_sort.comp`.
//! - The count may come from a GPU buffer ([`RadixSort::record_indirect`], capacity at record
//!   time). Scratch: [`RadixSort::scratch_requirements`] for the capacity.
//! - 64-bit keys ([`SortKey`] `u64` in [`RadixSort::record`]; `key_bits` 1..=64, little-endian
//!   words, digits of at most 8 bits: [`passes_u64`]) sort a packed `(tile << 32) | depth` key in
//!   one call; whether that beats two stable 32-bit sorts is measured in
//!   `benches/benches/radix_sort.rs`.
//! - n is limited to what one binding can cover: `maxStorageBufferRange / 4` pairs (32 Mi on
//!   lavapipe, 1 Gi on NVIDIA); half that for 64-bit keys.

use crate::buffer::{Buffer, BufferRange, MemoryKind};
use crate::kernel::{Kernel, KernelDecl};
use crate::recorder::{bind, Recorder};
use crate::{Capabilities, Context, DeviceProfile, Result};

use super::{as_u32, groups_for, kernels, with_count, GpuCount, ELEMENTWISE_WORKGROUP};

/// Pairs per workgroup tile.
pub const RADIX_TILE: usize = 2048;
/// Key bits per pass when a key needs more than one pass.
pub const DIGIT_BITS: u32 = 8;
/// Digit bits per ranking round in the downsweep (5 in the variant for 9–10-bit digits).
const ROUND_BITS: u32 = 4;
/// The widest digit one pass of a 32-bit-key sort takes (ranked in two rounds): keys of up to
/// this many bits sort in one pass.
pub const MAX_PASS_BITS: u32 = 10;
/// Digits one row-scan workgroup takes (one uvec4 per tile); histogram rows hold at least this
/// many.
const ROW_SCAN_DIGITS: usize = 4;
/// Histogram bins per tile the scratch is sized for, 32- and 64-bit keys.
const MAX_BINS: [usize; 2] = [1 << MAX_PASS_BITS, 1 << DIGIT_BITS];

use crate::kernels::generated;
pub use crate::kernels::generated::{FloatKeyParams, RadixParams};

/// Upsweeps (tile histograms), `[32-bit keys, 64-bit keys][count on the host, on the GPU]`.
pub static RADIX_UPSWEEPS: [[&KernelDecl; 2]; 2] = [
    [&generated::RADIX_UPSWEEP, &generated::RADIX_UPSWEEP_INDIRECT],
    [&generated::RADIX64_UPSWEEP, &generated::RADIX64_UPSWEEP_INDIRECT],
];
pub use crate::kernels::generated::RADIX_ROW_SCAN;
/// Downsweeps (rank, reorder, write), `[TileWrite][32-bit keys with 4-bit rounds, with 5-bit
/// rounds (9–10-bit digits), 64-bit keys][count on the host, on the GPU]`.
pub static RADIX_DOWNSWEEPS: [[[&KernelDecl; 2]; 3]; 2] = [
    [
        [&generated::RADIX_DOWNSWEEP, &generated::RADIX_DOWNSWEEP_INDIRECT],
        [&generated::RADIX_DOWNSWEEP_R5, &generated::RADIX_DOWNSWEEP_R5_INDIRECT],
        [&generated::RADIX64_DOWNSWEEP, &generated::RADIX64_DOWNSWEEP_INDIRECT],
    ],
    [
        [&generated::RADIX_DOWNSWEEP_SCATTER, &generated::RADIX_DOWNSWEEP_SCATTER_INDIRECT],
        [&generated::RADIX_DOWNSWEEP_R5_SCATTER, &generated::RADIX_DOWNSWEEP_R5_SCATTER_INDIRECT],
        [&generated::RADIX64_DOWNSWEEP_SCATTER, &generated::RADIX64_DOWNSWEEP_SCATTER_INDIRECT],
    ],
];
pub use crate::kernels::generated::FLOAT_KEYS;

/// Order-preserving key of any float: `a < b ⇒ key(a) < key(b)`; −0.0 sorts just below +0.0,
/// negative NaNs below −∞, positive NaNs above +∞. Mirrors `float_key.glsl`.
pub fn f32_to_ordered_u32(value: f32) -> u32 {
    let bits = value.to_bits();
    if bits & 0x8000_0000 != 0 {
        !bits
    } else {
        bits | 0x8000_0000
    }
}

/// Inverse of [`f32_to_ordered_u32`].
pub fn ordered_u32_to_f32(key: u32) -> f32 {
    f32::from_bits(if key & 0x8000_0000 != 0 { key & 0x7FFF_FFFF } else { !key })
}

/// Key of a non-negative float (+0.0 ..= +∞): its raw bits already sort correctly, so depths
/// in front of the camera need no conversion. Negative inputs would sort after the positives.
pub fn positive_f32_to_u32(value: f32) -> u32 {
    value.to_bits()
}

/// CPU reference: stable sort of pairs by the low `key_bits` bits of the key.
pub fn radix_sort_cpu(keys: &[u32], values: &[u32], key_bits: u32) -> (Vec<u32>, Vec<u32>) {
    assert!((1..=32).contains(&key_bits), "key_bits must be in 1..=32, got {key_bits}");
    let wide: Vec<u64> = keys.iter().map(|&k| u64::from(k)).collect();
    let (sorted, values) = radix_sort_u64_cpu(&wide, values, key_bits);
    (sorted.into_iter().map(|k| k as u32).collect(), values)
}

/// CPU reference for 64-bit keys.
pub fn radix_sort_u64_cpu(keys: &[u64], values: &[u32], key_bits: u32) -> (Vec<u64>, Vec<u32>) {
    assert_eq!(keys.len(), values.len());
    let mask = key_mask(key_bits, 64);
    let mut pairs: Vec<(u64, u32)> = keys.iter().copied().zip(values.iter().copied()).collect();
    pairs.sort_by_key(|&(k, _)| k & mask);
    pairs.into_iter().unzip()
}

fn key_mask(key_bits: u32, width: u32) -> u64 {
    assert!((1..=width).contains(&key_bits), "key_bits must be in 1..={width}, got {key_bits}");
    if key_bits == 64 {
        u64::MAX
    } else {
        (1u64 << key_bits) - 1
    }
}

/// `(shift, bits)` of every pass for `key_bits` (1..=64): the plan of a 32-bit-key sort for
/// `key_bits ≤ 32` (one pass up to [`MAX_PASS_BITS`]), else [`passes_u64`].
pub fn passes(key_bits: u32) -> Vec<(u32, u32)> {
    key_mask(key_bits, 64);
    plan(key_bits, if key_bits <= 32 { MAX_PASS_BITS } else { DIGIT_BITS })
}

/// `(shift, bits)` of every pass of a 64-bit-key sort (digits of at most [`DIGIT_BITS`]).
pub fn passes_u64(key_bits: u32) -> Vec<(u32, u32)> {
    key_mask(key_bits, 64);
    plan(key_bits, DIGIT_BITS)
}

/// One pass up to `single` bits; otherwise the fewest passes of at most [`DIGIT_BITS`], their
/// widths as equal as possible (narrower digits rank with fewer ballots and smaller tables).
fn plan(key_bits: u32, single: u32) -> Vec<(u32, u32)> {
    if key_bits <= single {
        return vec![(0, key_bits)];
    }
    let count = key_bits.div_ceil(DIGIT_BITS);
    let mut shift = 0;
    (0..count)
        .map(|p| {
            let bits = key_bits / count + u32::from(p < key_bits % count);
            let pass = (shift, bits);
            shift += bits;
            pass
        })
        .collect()
}

/// A key the sort takes: `u32`, or `u64` as two little-endian words.
pub trait SortKey: bytemuck::Pod + sealed::Sealed {
    /// 32-bit words per key.
    const WORDS: usize;
}

impl SortKey for u32 {
    const WORDS: usize = 1;
}

impl SortKey for u64 {
    const WORDS: usize = 2;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u32 {}
    impl Sealed for u64 {}
}

/// A sort's own buffers, owned by whoever sorts: the `u32` pairs it reads and the keys it writes,
/// sized once. The sorted values stay the owner's field, since they are what its later passes
/// read; [`SortStage::io`] pairs them with these.
#[derive(Debug)]
pub struct SortStage {
    /// Keys to sort.
    pub keys_in: Buffer<u32>,
    /// The value of each key.
    pub values_in: Buffer<u32>,
    /// Sorted keys.
    pub keys_out: Buffer<u32>,
}

impl SortStage {
    /// Device-local buffers of `len` pairs, named `[keys_in, values_in, keys_out]`.
    pub fn new(ctx: &Context, len: usize, names: [&str; 3]) -> Result<Self> {
        let [keys_in, values_in, keys_out] = names.map(|name| Buffer::new(ctx, len, MemoryKind::DeviceLocal, name));
        Ok(Self { keys_in: keys_in?, values_in: values_in?, keys_out: keys_out? })
    }

    /// The sort from these buffers into `values_out`.
    pub fn io<'a>(&'a self, values_out: &'a Buffer<u32>) -> SortIo<'a, u32> {
        SortIo::new(&self.keys_in, &self.values_in, &self.keys_out, values_out)
    }
}

/// The four buffers of a sort: pairs read from `keys_in` and `values_in`, written sorted to
/// `keys_out` and `values_out`, which must not alias the inputs.
#[derive(Debug, Clone, Copy)]
pub struct SortIo<'a, K: SortKey> {
    /// Keys to sort.
    pub keys_in: &'a Buffer<K>,
    /// The value of each key.
    pub values_in: &'a Buffer<u32>,
    /// Sorted keys.
    pub keys_out: &'a Buffer<K>,
    /// Values in the keys' sorted order.
    pub values_out: &'a Buffer<u32>,
}

impl<'a, K: SortKey> SortIo<'a, K> {
    /// The buffers in the order inputs, then outputs.
    pub fn new(
        keys_in: &'a Buffer<K>,
        values_in: &'a Buffer<u32>,
        keys_out: &'a Buffer<K>,
        values_out: &'a Buffer<u32>,
    ) -> Self {
        Self { keys_in, values_in, keys_out, values_out }
    }

    /// The four buffers checked and cut to `n` pairs.
    fn cut(self, n: usize) -> Io<'a> {
        self.keys_in.assert_holds(n, format_args!("the keys_in of a radix sort of {n} pairs"));
        self.values_in.assert_holds(n, format_args!("the values_in of a radix sort of {n} pairs"));
        self.keys_out.assert_holds(n, format_args!("the keys_out of a radix sort of {n} pairs"));
        self.values_out.assert_holds(n, format_args!("the values_out of a radix sort of {n} pairs"));
        for (input, name) in [(self.keys_in.raw(), self.keys_in.name()), (self.values_in.raw(), self.values_in.name())]
        {
            for output in [self.keys_out.raw(), self.values_out.raw()] {
                assert!(input.handle() != output.handle(), "radix sort outputs must not alias its inputs (\"{name}\")");
            }
        }
        Io {
            keys_in: self.keys_in.range(0, n),
            values_in: self.values_in.range(0, n),
            keys_out: self.keys_out.range(0, n),
            values_out: self.values_out.range(0, n),
        }
    }
}

/// The four buffers of a sort, checked and cut to `n` pairs.
struct Io<'a> {
    keys_in: BufferRange<'a>,
    values_in: BufferRange<'a>,
    keys_out: BufferRange<'a>,
    values_out: BufferRange<'a>,
}

/// Where each part of the scratch lives, in words.
#[derive(Debug, Clone, Copy)]
struct Layout {
    keys: usize,
    values: usize,
    histograms: usize,
    totals: usize,
    total: usize,
    tiles: usize,
}

/// How the downsweep writes a sorted tile out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TileWrite {
    /// The last round reorders the tile in shared memory, then invocations write consecutive
    /// slots, so a subgroup's stores land in few cache lines: what GPUs need.
    Reorder,
    /// The last round writes every pair from registers straight to its slot. For CPU drivers:
    /// nothing coalesces there, and the reorder costs two stores and two loads per pair, each a
    /// per-lane loop.
    Direct,
}

impl TileWrite {
    /// [`TileWrite::Direct`] on CPU devices, [`TileWrite::Reorder`] elsewhere (the device's
    /// [`Capabilities::profile`]).
    pub fn for_device(caps: &Capabilities) -> Self {
        match caps.profile() {
            DeviceProfile::Cpu => Self::Direct,
            DeviceProfile::Gpu => Self::Reorder,
        }
    }
}

/// The radix sort kernels and the float-key conversion.
#[derive(Debug, Clone)]
pub struct RadixSort {
    /// `[32-bit, 64-bit keys][direct, indirect]`.
    upsweeps: [[Kernel<RadixParams>; 2]; 2],
    /// `[4-bit rounds, 5-bit rounds, 64-bit keys][direct, indirect]`, for `tile_write`.
    downsweeps: [[Kernel<RadixParams>; 2]; 3],
    row_scan: Kernel<RadixParams>,
    float_keys: Kernel<FloatKeyParams>,
    tile_write: TileWrite,
    align_words: usize,
    max_pairs: usize,
}

/// How [`RadixSort::float_keys`] maps floats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FloatKeyMode {
    /// [`f32_to_ordered_u32`]: any float.
    General,
    /// [`positive_f32_to_u32`]: non-negative floats only (depths).
    Positive,
}

impl RadixSort {
    /// Creates the pipelines, writing tiles as [`TileWrite::for_device`] says.
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_tile_write(ctx, TileWrite::for_device(ctx.caps()))
    }

    /// Creates the pipelines with the given way of writing tiles (both give the same result;
    /// the tests run both on every device).
    pub fn with_tile_write(ctx: &Context, tile_write: TileWrite) -> Result<Self> {
        let downsweeps = &RADIX_DOWNSWEEPS[usize::from(tile_write == TileWrite::Direct)];
        Ok(Self {
            upsweeps: [kernels(ctx, RADIX_UPSWEEPS[0])?, kernels(ctx, RADIX_UPSWEEPS[1])?],
            downsweeps: [kernels(ctx, downsweeps[0])?, kernels(ctx, downsweeps[1])?, kernels(ctx, downsweeps[2])?],
            row_scan: Kernel::new(ctx, &RADIX_ROW_SCAN)?,
            float_keys: Kernel::new(ctx, &FLOAT_KEYS)?,
            tile_write,
            // At least 16 bytes: the row scan reads the histograms as uvec4.
            align_words: (ctx.caps().storage_buffer_offset_alignment as usize).div_ceil(4).max(ROW_SCAN_DIGITS),
            max_pairs: (ctx.caps().max_storage_buffer_range / 4) as usize,
        })
    }

    /// How this sort writes its tiles.
    pub fn tile_write(&self) -> TileWrite {
        self.tile_write
    }

    /// The most pairs one sort can take on this device.
    pub fn max_pairs(&self) -> usize {
        self.max_pairs
    }

    fn layout(&self, max_n: usize, key_words: usize) -> Layout {
        let align = |w: usize| w.next_multiple_of(self.align_words);
        let tiles = max_n.div_ceil(RADIX_TILE).max(1);
        let bins = MAX_BINS[key_words - 1];
        let keys = 0;
        let values = align(keys + key_words * max_n.max(1));
        let histograms = align(values + max_n.max(1));
        let totals = align(histograms + bins * tiles);
        Layout { keys, values, histograms, totals, total: totals + bins, tiles }
    }

    /// Scratch words a sort of up to `max_n` pairs with 32-bit keys needs.
    pub fn scratch_requirements(&self, max_n: usize) -> usize {
        self.layout(max_n, 1).total
    }

    /// Scratch words a sort of up to `max_n` pairs with 64-bit keys needs.
    pub fn scratch_requirements_u64(&self, max_n: usize) -> usize {
        self.layout(max_n, 2).total
    }

    /// Records the sort of the first `n` pairs by the low `key_bits` key bits (1..=32 for `u32`
    /// keys, 1..=64 for `u64`).
    pub fn record<K: SortKey>(
        &self,
        rec: &mut Recorder,
        io: SortIo<'_, K>,
        n: usize,
        key_bits: u32,
        scratch: &Buffer<u32>,
    ) {
        self.record_passes(rec, io.cut(n), K::WORDS, n, key_bits, scratch, None);
    }

    /// Records the sort of `min(count[0], capacity)` pairs, the count read on the GPU.
    pub fn record_indirect<K: SortKey>(
        &self,
        rec: &mut Recorder,
        io: SortIo<'_, K>,
        n: GpuCount<'_>,
        key_bits: u32,
        scratch: &Buffer<u32>,
    ) {
        let GpuCount { count, capacity } = n;
        self.record_passes(rec, io.cut(capacity), K::WORDS, capacity, key_bits, scratch, Some(count));
    }

    /// Records `keys[i] = key(floats[i])` for `i < n` (see [`FloatKeyMode`]).
    pub fn float_keys(
        &self,
        rec: &mut Recorder,
        floats: &Buffer<f32>,
        keys: &Buffer<u32>,
        n: usize,
        mode: FloatKeyMode,
    ) {
        floats.assert_holds(n, format_args!("float keys of {n}"));
        keys.assert_holds(n, format_args!("float keys of {n}"));
        if n == 0 {
            return;
        }
        let params = FloatKeyParams { n: as_u32(n, "float keys n"), mode: u32::from(mode == FloatKeyMode::Positive) };
        rec.dispatch(
            &self.float_keys,
            &[bind("Floats", floats), bind("Keys", keys)],
            &params,
            groups_for(n, ELEMENTWISE_WORKGROUP as usize),
        );
    }

    #[allow(clippy::too_many_arguments)]
    fn record_passes<'a>(
        &self,
        rec: &mut Recorder,
        io: Io<'a>,
        key_words: usize,
        n: usize,
        key_bits: u32,
        scratch: &'a Buffer<u32>,
        count: Option<BufferRange<'a>>,
    ) {
        key_mask(key_bits, 32 * key_words as u32);
        let pass_list = if key_words == 1 { passes(key_bits) } else { passes_u64(key_bits) };
        let max_pairs = self.max_pairs / key_words;
        assert!(n <= max_pairs, "sorting {n} pairs exceeds this device's {max_pairs} (maxStorageBufferRange)");
        let layout = self.layout(n, key_words);
        scratch.assert_holds(layout.total, format_args!("the scratch words of a radix sort of {n} pairs"));
        if n == 0 {
            return;
        }
        let part = |start: usize, len: usize| scratch.range(start, len);
        let tmp_keys = part(layout.keys, key_words * n);
        let tmp_values = part(layout.values, n);
        let indirect = usize::from(count.is_some());
        let upsweep = &self.upsweeps[key_words - 1][indirect];
        let tiles = as_u32(layout.tiles, "tiles");
        let p_count = pass_list.len();
        let mut source = (io.keys_in, io.values_in);
        for (p, &(shift, bits)) in pass_list.iter().enumerate() {
            // Ping-pong so the last pass lands in the outputs.
            let destination =
                if (p_count - 1 - p) % 2 == 0 { (io.keys_out, io.values_out) } else { (tmp_keys, tmp_values) };
            let bins = 1usize << bits;
            let histograms = part(layout.histograms, bins.max(ROW_SCAN_DIGITS) * layout.tiles);
            let totals = part(layout.totals, bins.max(ROW_SCAN_DIGITS));
            let params = RadixParams { n: as_u32(n, "sort n"), shift, bits, num_tiles: tiles };
            rec.dispatch(
                upsweep,
                &with_count(vec![bind("KeysIn", source.0), bind("TileHistograms", histograms)], count),
                &params,
                tiles,
            );
            rec.dispatch(
                &self.row_scan,
                &[bind("TileHistograms", histograms), bind("DigitTotals", totals)],
                &params,
                as_u32(bins.div_ceil(ROW_SCAN_DIGITS), "bins"),
            );
            let binds = with_count(
                vec![
                    bind("KeysIn", source.0),
                    bind("ValuesIn", source.1),
                    bind("TileOffsets", histograms),
                    bind("DigitTotals", totals),
                    bind("KeysOut", destination.0),
                    bind("ValuesOut", destination.1),
                ],
                count,
            );
            // Digits wider than two 4-bit rounds (32-bit keys only) take the 5-bit-round variant.
            let downsweep =
                &self.downsweeps[if key_words == 2 { 2 } else { usize::from(bits > 2 * ROUND_BITS) }][indirect];
            rec.dispatch(downsweep, &binds, &params, tiles);
            source = destination;
        }
    }
}
