//! Tile choice of the implicit-GEMM kernels: gather maps in correlation form, the device
//! limits tiles are chosen from, the specialization constants of the product and weight-gradient
//! kernels, and the sizes (packed weights, weight-gradient chunks) callers allocate from.
//! The contract of the kernels is in `gemm/mod.rs`.

use crate::{Context, LoadPath};

pub use crate::kernels::generated::{GemmConvSpec as ConvSpec, GemmWgradSpec as WgradSpec};

const PACK_CORR: u32 = 0;
const PACK_FLIP: u32 = 1;
const PACK_PHASE: u32 = 2;

/// Largest `tn` [`conv_tiles`] picks (the bound of [`packed_len_bound`]).
pub const TN_MAX: usize = 32;
/// Largest `tn` on devices whose loads run lane by lane ([`DeviceLimits::loads_per_lane`]).
pub const TN_MAX_LOADS_PER_LANE: usize = 8;
/// There, outputs of up to this many channels (rounded to 4) still take one block.
pub const TN_ONE_BLOCK_LOADS_PER_LANE: usize = 16;
/// Positions per register block along a row, at least (a multiple of 4: vec4 row segments).
const TM: u32 = 4;
/// Accumulators a register block aims at (positions × channels).
const REGISTER_BLOCK: u32 = 128;
/// Shared memory a tile may use when the device offers more (DESIGN §4).
const SHARED_BUDGET: u32 = 32 * 1024;
/// Invocations a workgroup aims at (the engine's pipelines stay within 256).
const TARGET_INVOCATIONS: u32 = 128;
/// Phase grids of at least this many positions get tiles of the whole invocation budget; smaller
/// ones [`SMALL_TILE_GROUPS`] register blocks (an 8×8 grid would leave most of a large tile
/// empty). Few tile shapes also mean few pipelines to compile.
const LARGE_GRID: usize = 1024;
const SMALL_TILE_GROUPS: u32 = 16;
/// Phase positions a weight-gradient chunk covers at least (sets the chunk count).
const WGRAD_CHUNK_POSITIONS: usize = 4096;
/// Cap on the weight-gradient partials (floats) of one layer.
const MAX_PARTIAL_FLOATS: usize = 1 << 22;

/// A gather map: kernel side, stride, and whether it is the transposed map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct GatherMap {
    /// Kernel side (3 or 4).
    pub ksize: usize,
    /// Stride (1 or 2).
    pub stride: usize,
    /// `p = (q + pad − k)/s` instead of `p = q·s − pad + k`.
    pub transposed: bool,
}

impl GatherMap {
    /// Whether the map splits into four stride phases.
    pub fn phased(&self) -> bool {
        self.transposed && self.stride == 2
    }

    /// Phases (1 or 4).
    pub fn phases(&self) -> usize {
        if self.phased() {
            4
        } else {
            1
        }
    }

    /// Taps per axis of the correlation form.
    pub fn taps_per_axis(&self) -> usize {
        if self.phased() {
            self.ksize.div_ceil(2)
        } else {
            self.ksize
        }
    }

    /// Input step per phase position of the correlation form.
    pub fn input_stride(&self) -> usize {
        if self.transposed {
            1
        } else {
            self.stride
        }
    }

    pub(super) fn check(&self) {
        let ok = matches!((self.ksize, self.stride, self.transposed), (3, 1, _) | (3, 2, _) | (4, 2, _));
        assert!(ok, "no implicit-GEMM form for the gather map {self:?}");
    }

    pub(super) fn conv_variant(&self) -> usize {
        self.check();
        match (self.taps_per_axis(), self.input_stride(), self.phased()) {
            (3, 1, false) => 0,
            (3, 2, false) => 1,
            (4, 2, false) => 2,
            (2, 1, true) => 3,
            other => unreachable!("correlation form {other:?}"),
        }
    }

    pub(super) fn wgrad_variant(&self) -> usize {
        match (self.ksize, self.stride, self.transposed) {
            (3, 1, false) => 0,
            (3, 2, false) => 1,
            (4, 2, true) => 2,
            other => panic!("no weight-gradient kernel for the forward map {other:?}"),
        }
    }

    pub(super) fn pack_mode(&self) -> u32 {
        if self.phased() {
            PACK_PHASE
        } else if self.transposed {
            PACK_FLIP
        } else {
            PACK_CORR
        }
    }

    /// `IOFF` of the (non-phased) correlation form; phased maps derive theirs per phase.
    pub(super) fn origin(&self, pad: usize) -> i32 {
        if self.transposed {
            pad as i32 - self.ksize as i32 + 1
        } else {
            -(pad as i32)
        }
    }
}

/// A convolution in gather form: `out[n][q] = Σ_c Σ_k in[c][p(q, k)] · W(n, c, k)` with
/// `W(n, c, k) = v[n·so + c·si + k]` (times a scale, see [`Scale`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GatherShape {
    /// The map.
    pub map: GatherMap,
    /// Channels read (`c`).
    pub in_channels: usize,
    /// Input rows.
    pub in_height: usize,
    /// Input columns.
    pub in_width: usize,
    /// Channels written (`n`).
    pub out_channels: usize,
    /// Output rows.
    pub out_height: usize,
    /// Output columns.
    pub out_width: usize,
    /// Padding.
    pub pad: usize,
    /// Stride of `n` in the weight tensor.
    pub weight_stride_out: usize,
    /// Stride of `c` in the weight tensor.
    pub weight_stride_in: usize,
}

impl GatherShape {
    /// Phase-grid size `(rows, columns)` (the largest phase's).
    pub fn phase_grid(&self) -> (usize, usize) {
        let qs = if self.map.phased() { 2 } else { 1 };
        (self.out_height.div_ceil(qs), self.out_width.div_ceil(qs))
    }

    /// Floats of the input tensor.
    pub fn input_len(&self) -> usize {
        self.in_channels * self.in_height * self.in_width
    }

    /// Floats of the output tensor.
    pub fn output_len(&self) -> usize {
        self.out_channels * self.out_height * self.out_width
    }

    fn taps(&self) -> usize {
        self.map.taps_per_axis().pow(2)
    }
}

/// The device limits tiles are chosen from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceLimits {
    /// Subgroup size compute shaders see.
    pub subgroup_size: u32,
    /// `maxComputeSharedMemorySize`.
    pub max_shared_bytes: u32,
    /// Invocations per workgroup the engine's pipelines may use.
    pub max_invocations: u32,
    /// The device executes a load one lane at a time, whatever its address: CPU drivers, whose
    /// subgroup is one SIMD register (llvmpipe emits a scalar load per lane and component, even
    /// where every lane reads the same word). There loads, not FMAs, bound the product kernel,
    /// and its register block takes more positions × fewer channels
    /// ([`TN_MAX_LOADS_PER_LANE`]): a weight load feeds `tm` FMAs per lane, so 16 × 8 needs a
    /// quarter of the weight loads of 4 × 32 for the same 128 accumulators. GPUs broadcast a
    /// subgroup-uniform load in hardware and keep the wide channel blocks.
    pub loads_per_lane: bool,
    /// How the product and weight-gradient kernels read their inputs: [`LoadPath::Fetch`] runs
    /// the `GEMM_FETCH` variants of `gemm_conv.comp` and `gemm_wgrad.comp` (inputs and weights
    /// read through uniform texel buffers, nothing staged in shared memory) instead of the
    /// staged ones; the tiles, and so the results, are the same. The device's
    /// [`crate::Capabilities::load_path`]: fetch where loads run lane by lane (on llvmpipe a
    /// storage or shared-memory load is a loop over the lanes, a texel fetch one gather).
    pub load_path: LoadPath,
    /// `maxTexelBufferElements`: a tensor's buffer with more texels than this takes the staged
    /// kernels (texel buffers are bound whole).
    pub max_texel_elements: u64,
}

impl DeviceLimits {
    /// The limits of `ctx`'s device.
    pub fn of(ctx: &Context) -> Self {
        let caps = ctx.caps();
        Self {
            subgroup_size: caps.subgroup_size,
            max_shared_bytes: caps.max_shared_memory_bytes,
            max_invocations: crate::vk::device::REQUIRED_WORKGROUP_INVOCATIONS,
            loads_per_lane: caps.profile().loads_per_lane(),
            load_path: caps.load_path(),
            max_texel_elements: caps.max_texel_buffer_elements,
        }
    }

    fn shared_budget(&self) -> u32 {
        self.max_shared_bytes.min(SHARED_BUDGET)
    }

    /// Largest `tn` [`conv_tiles`] picks on this device.
    pub fn tn_max(&self) -> usize {
        if self.loads_per_lane {
            TN_MAX_LOADS_PER_LANE
        } else {
            TN_MAX
        }
    }
}

fn pow2_at_least(n: usize) -> u32 {
    n.max(1).next_power_of_two() as u32
}

/// `tn` for `n` output channels: the device's [`DeviceLimits::tn_max`], or the smallest multiple
/// of 4 covering fewer, so that narrow outputs (3, 11 channels) do not pad to a wide block; where
/// loads run per lane, outputs of up to 16 channels keep one block (11 channels as one block of
/// 12, not two of 8).
fn channel_block(limits: &DeviceLimits, n: usize) -> u32 {
    let n4 = n.next_multiple_of(4);
    let one_block = TN_ONE_BLOCK_LOADS_PER_LANE;
    let cap = if limits.loads_per_lane && n4 <= one_block { one_block } else { limits.tn_max() };
    n4.min(cap) as u32
}

/// `(tn, ns_blocks)`: channels per invocation and channel blocks per workgroup, from the
/// channels and the device only — the packed weights' layout does not depend on the image size,
/// so frozen weights are packed once for every size.
fn pack_layout(limits: &DeviceLimits, shape: &GatherShape) -> (u32, u32) {
    let tn = channel_block(limits, shape.out_channels);
    let blocks = shape.out_channels.div_ceil(tn as usize);
    let budget = limits.max_invocations.min(TARGET_INVOCATIONS);
    let py = if shape.map.phased() { 2 } else { 1 };
    let ns_blocks = if blocks.is_multiple_of(2) && 2 * py * limits.subgroup_size <= budget { 2 } else { 1 };
    (tn, ns_blocks)
}

/// The product kernel's tiles for `shape` on a device with `limits`.
///
/// `tm` ≥ 4 positions × `tn` ≤ [`DeviceLimits::tn_max`] channels per invocation (about 128
/// accumulators: 4 × 32 on GPUs, 16 × 8 where loads run per lane); a tile of `gx·tm` columns (8, 16
/// or 32 for narrow outputs) × `gy` rows with `gx·gy` a multiple of the subgroup size
/// (one subgroup never spans two channel blocks); `ns_blocks` channel blocks share one staged
/// patch, within [`TARGET_INVOCATIONS`] invocations in all; the deepest stage of ≤ 8 input
/// channels whose patch fits the shared-memory budget.
pub fn conv_tiles(limits: &DeviceLimits, shape: &GatherShape) -> ConvSpec {
    let sg = limits.subgroup_size;
    let (npy, npx) = shape.phase_grid();
    let (tn, ns_blocks) = pack_layout(limits, shape);
    // Narrow outputs take more positions per register block (about 128 accumulators), so each
    // weight load still feeds as many FMAs.
    let px = if shape.map.phased() { 2 } else { 1 };
    let tm = (REGISTER_BLOCK / (px * tn)).clamp(TM, 16).next_power_of_two().min(16);
    let tm = if tm * px * tn > 2 * REGISTER_BLOCK { (tm / 2).max(TM) } else { tm };
    // No wider than two blocks cover the grid's row (8² grids would compute mostly padding).
    let tm = tm.min(pow2_at_least(npx.div_ceil(2)).max(TM));
    let gx = pow2_at_least(npx.div_ceil(tm as usize)).clamp(2, 8);
    // Phased maps: both y phases in one workgroup (one staged window for the four phases).
    let py = if shape.map.phased() { 2 } else { 1 };
    let budget = (limits.max_invocations.min(TARGET_INVOCATIONS) / (ns_blocks * py)).max(sg);
    let groups = if npy * npx >= LARGE_GRID { budget } else { SMALL_TILE_GROUPS.min(budget) }.max(sg);
    let gy = (groups / gx).max(1);
    let (s, tu) = (shape.map.input_stride() as u32, shape.map.taps_per_axis() as u32);
    let stage_bytes = |gx: u32, gy: u32, tm: u32, cb: u32| {
        let ph = (gy - 1) * s + tu + py - 1;
        let pw4 = ((gx * tm - 1) * s + tu + py - 1).div_ceil(4);
        cb * ph * pw4 * 16
    };
    // Fit the shared-memory budget: stages of 8 input channels, then 4, then smaller tiles (down
    // to one subgroup), then shallower stages, then narrower register blocks. Fewer channels per
    // stage mean more barriers per FMA, as fewer rows per tile do; a shallow stage of a wide
    // window (stride 2) is the worse of the two.
    let (mut gx, mut gy, mut tm) = (gx, gy, tm);
    let mut cb = 8;
    let fits = |gx, gy, tm, cb| stage_bytes(gx, gy, tm, cb) <= limits.shared_budget();
    while !fits(gx, gy, tm, cb) && cb > 4 {
        cb /= 2;
    }
    while !fits(gx, gy, tm, cb) && gx * gy > sg {
        if gy > 1 {
            gy /= 2;
        } else {
            gx /= 2;
        }
    }
    while !fits(gx, gy, tm, cb) && cb > 1 {
        cb /= 2;
    }
    while !fits(gx, gy, tm, cb) && tm > TM {
        tm /= 2;
    }
    assert!(
        stage_bytes(gx, gy, tm, cb) <= limits.max_shared_bytes,
        "conv tile for {shape:?} needs {} bytes of shared memory; the device offers {}",
        stage_bytes(gx, gy, tm, cb),
        limits.max_shared_bytes
    );
    ConvSpec { sg, wg: gx * gy * ns_blocks * py, tm, tn, gx, gy, ns_blocks, cb }
}

/// The weight-gradient kernel's tiles for the forward map `shape` on a device with `limits`:
/// one input channel per lane (`gc` subgroups), `tn` output channels per invocation (about
/// [`REGISTER_BLOCK`] accumulators: taps × `tn`), a tile of `gx·4` columns × `gy` rows.
pub fn wgrad_tiles(limits: &DeviceLimits, shape: &GatherShape) -> WgradSpec {
    let sg = limits.subgroup_size;
    let (_, npx) = shape.phase_grid();
    // Phased: both x phases per invocation and both y phases per workgroup, as in conv_tiles.
    let (px, py): (u32, u32) = if shape.map.phased() { (2, 2) } else { (1, 1) };
    let taps = px * shape.taps() as u32;
    let tn = (REGISTER_BLOCK / taps)
        .next_power_of_two()
        .clamp(4, TN_MAX as u32)
        .min(shape.out_channels.next_multiple_of(4) as u32);
    let tn = if tn * taps > REGISTER_BLOCK * 3 / 2 { tn / 2 } else { tn }.max(4);
    let gx = pow2_at_least(npx.div_ceil(TM as usize)).clamp(1, 4);
    let budget = limits.max_invocations.min(TARGET_INVOCATIONS).max(sg * py);
    let n_blocks = shape.out_channels.div_ceil(tn as usize) as u32;
    let c_subgroups = shape.in_channels.div_ceil(sg as usize) as u32;
    let mut gn = 1;
    let mut gc = 1;
    // More subgroups share the staged tiles while the budget lasts and there are channels.
    while sg * gn * gc * py * 2 <= budget && (gc < c_subgroups || gn < n_blocks) {
        if gc < c_subgroups && (gc <= gn || gn >= n_blocks) {
            gc *= 2;
        } else {
            gn *= 2;
        }
    }
    let (s, tu) = (shape.map.input_stride() as u32, shape.map.taps_per_axis() as u32);
    let mut spec = WgradSpec { sg, wg: sg * gn * gc * py, tm: TM, tn, gx, gy: 8, gn, gc };
    let bytes = |spec: &WgradSpec| {
        let ph = (spec.gy - 1) * s + tu + py - 1;
        let pw4 = ((spec.gx * TM - 1) * s + tu + px - 1).div_ceil(4);
        (sg * spec.gc * ph * pw4 + spec.tn * spec.gn * py * spec.gy * px * spec.gx) * 16
    };
    while bytes(&spec) > limits.shared_budget() && (spec.gy > 1 || spec.gx > 1 || spec.gc > 1 || spec.gn > 1) {
        if spec.gy > 1 {
            spec.gy /= 2;
        } else if spec.gn > 1 {
            spec.gn /= 2;
        } else if spec.gc > 1 {
            spec.gc /= 2;
        } else {
            spec.gx /= 2;
        }
        spec.wg = sg * spec.gn * spec.gc * py;
    }
    assert!(bytes(&spec) <= limits.max_shared_bytes, "weight-gradient tile for {shape:?} does not fit shared memory");
    spec
}

/// Channel blocks of the packed weights (whole workgroups' worth).
pub(super) fn packed_blocks(spec: &ConvSpec, shape: &GatherShape) -> usize {
    shape.out_channels.div_ceil(spec.tn as usize).next_multiple_of(spec.ns_blocks as usize)
}

/// Floats of the packed weights for `spec` (a multiple of 4).
pub fn packed_len(spec: &ConvSpec, shape: &GatherShape) -> usize {
    shape.map.phases() * packed_blocks(spec, shape) * spec.tn as usize * shape.in_channels * shape.taps()
}

/// An upper bound of [`packed_len`] over every device's tiles.
pub fn packed_len_bound(shape: &GatherShape) -> usize {
    shape.map.phases() * shape.out_channels.next_multiple_of(TN_MAX) * shape.in_channels * shape.taps()
}

/// `(chunks, phase rows per chunk)` of the weight gradient of the forward map `shape` for a
/// weight tensor of `weight_len` floats: bands of at least [`WGRAD_CHUNK_POSITIONS`] positions,
/// at most [`MAX_PARTIAL_FLOATS`] partials and 65,535 chunks. Independent of the device, so
/// scratch sizes are too.
pub fn wgrad_chunks(shape: &GatherShape, weight_len: usize) -> (usize, usize) {
    let (npy, npx) = shape.phase_grid();
    let rows = WGRAD_CHUNK_POSITIONS.div_ceil(npx).max(1);
    let most = (MAX_PARTIAL_FLOATS / weight_len).clamp(1, 65_535);
    let chunks = npy.div_ceil(rows).min(most);
    (chunks, npy.div_ceil(chunks))
}
