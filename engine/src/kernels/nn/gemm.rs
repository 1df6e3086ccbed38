//! Implicit-GEMM convolutions: every convolution of the decoder layers and of VGG16 — the
//! forward passes of the 3×3 conv (stride 1, 2) and of the 4×4/2/1 transposed conv, their input
//! adjoints, and their weight gradients — as tiled matrix products with `M` = output pixels,
//! `N` = output channels and `K` = input channels × taps, recorded into a caller's
//! [`Recorder`].
//!
//! - **Gather maps** ([`GatherMap`], [`GatherShape`]): a conv or its input adjoint reads, per
//!   output pixel `q` and tap `k`, input `p(q, k)` — a correlation `p = q·s − pad + k` or a
//!   transposed map `p = (q + pad − k)/s` where exact. Each is computed as a correlation: along
//!   an axis output `a` reads inputs `a·S + origin + u`, `u < TU` (the stride-1 transposed map
//!   is a correlation with flipped taps, `origin = pad − k + 1`). A stride-2 transposed map
//!   (pad 1) splits into four phases, `TU = ⌈k/2⌉`: the output `2a + 1 − φ` of position `a` and
//!   phase `φ` reads `a − φ + u` with tap `φ + 2·(TU − 1 − u)` (missing taps of `k = 3` are
//!   zero), so the four outputs of a position read one 3×3 input window.
//! - **Packing** (`gemm_pack.comp`, one pass per use): the weights become
//!   `[y phase][n block][c][x phase][uy][ux][tn]` floats (one phase for correlations),
//!   zero-padded to whole blocks, with the tap walk of the map and the weight-norm scale `g/‖v‖`
//!   (of the output channel in forward passes, of the input channel in adjoints, or none for
//!   plain weights) folded in; the product kernel reads them as aligned vec4s with no
//!   per-element index arithmetic or bounds. [`packed_len`] floats at a 4-aligned offset;
//!   [`packed_len_bound`] bounds it for any device. The layout depends on the channels and the
//!   device only, not on the image size, so frozen weights (VGG16) are packed once.
//! - **Products** (`gemm_conv.comp`): per workgroup a tile of positions × channel blocks (× both
//!   y phases), the input window staged in shared memory once per stage of input channels; per
//!   invocation a register block of `tm` positions (× both x phases) × `tn` channels; the
//!   weights are read at addresses the same across each group of `sg` invocations (one load
//!   broadcast to a subgroup); no subgroup operations (roles from `gl_SubgroupID` read wrong on
//!   llvmpipe at 32 and 64 lanes). Bias (tied or untied), LeakyReLU and accumulation into
//!   the output in the epilogue; an activation derivative read from `y` applied to the input at
//!   staging (adjoints).
//! - **Weight gradients** (`gemm_wgrad.comp`): `M` = input channels (one per lane), `N` = output
//!   channels, `K` = pixels, the same window staging and phases: partial sums per chunk of rows
//!   ([`wgrad_chunks`], device-independent) written to caller scratch in the layer's weight
//!   layout, summed afterwards in a fixed order, so gradients are bit-reproducible run to run (no
//!   atomics).
//! - **Tiles** ([`conv_tiles`], [`wgrad_tiles`]): specialization constants ([`ConvSpec`],
//!   [`WgradSpec`]) chosen per device and shape from [`DeviceLimits`]: the subgroup size fixes
//!   the tile granularity (whole subgroups per block of positions), the invocation limit the workgroup, shared
//!   memory the stage depth and tile size; the shape picks narrower channel blocks (and wider
//!   position blocks) for narrow outputs and smaller tiles for small images. One pipeline per
//!   (variant, specialization), created on first use ([`Gemm::prepare`] creates them ahead) and
//!   kept.
//! - **Bad input**: any channel count and image size (padding channels and positions compute on
//!   zeros and are not stored); tensors are bound whole, so one over `maxStorageBufferRange` is
//!   refused when recorded (the recorder's check), never accessed out of bounds.
//! - Needs a power-of-two subgroup size in 4..=64
//!   ([`Gemm::new`] names what is missing). A cooperative-matrix (tensor core) path would be a
//!   further product kernel reading the same packed weights behind a capability check; none
//!   ships (no device was at hand to test one).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::buffer::Buffer;
use crate::context::Shared;
use crate::kernel::{Access, BindingDecl, Kernel, KernelDecl};
use crate::kernels::as_u32;
use crate::recorder::{bind, Recorder};
use crate::{include_spirv, push_constants, spec_constants, Context, Error, Result};

push_constants! {
    /// Push constants of the GEMM kernels (`glsl/nn/gemm_params.glsl`).
    pub struct GemmParams {
        pub in_offset: u32, pub act_offset: u32, pub x_offset: u32, pub out_offset: u32,
        pub packed_offset: u32, pub weight_offset: u32, pub bias_offset: u32, pub scale_offset: u32,
        pub in_channels: u32, pub in_height: u32, pub in_width: u32,
        pub out_channels: u32, pub out_height: u32, pub out_width: u32,
        pub pad: u32, pub origin: i32, pub ksize: u32,
        pub weight_stride_out: u32, pub weight_stride_in: u32,
        pub n_blocks: u32, pub count: u32, pub chunks: u32, pub flags: u32, pub slope: f32,
    }
}

spec_constants! {
    /// Tiles of `gemm_conv.comp`: subgroup size, invocations, positions and channels per
    /// invocation, pixel groups per tile row, tile rows, channel blocks per workgroup, input
    /// channels per shared-memory stage.
    pub struct ConvSpec {
        pub sg: u32 = 0, pub wg: u32 = 1, pub tm: u32 = 2, pub tn: u32 = 3,
        pub gx: u32 = 4, pub gy: u32 = 5, pub ns_blocks: u32 = 6, pub cb: u32 = 7,
    }
}

spec_constants! {
    /// Tiles of `gemm_wgrad.comp`: subgroup size, invocations, positions per step, output
    /// channels per invocation, pixel groups per tile row, tile rows, subgroups along output and
    /// along input channels.
    pub struct WgradSpec {
        pub sg: u32 = 0, pub wg: u32 = 1, pub tm: u32 = 2, pub tn: u32 = 3,
        pub gx: u32 = 4, pub gy: u32 = 5, pub gn: u32 = 6, pub gc: u32 = 7,
    }
}

pub(crate) const FLAG_INPUT_GRAD: u32 = 1;
pub(crate) const FLAG_ACCUMULATE: u32 = 2;
pub(crate) const FLAG_BIAS_TIED: u32 = 4;
pub(crate) const FLAG_BIAS_UNTIED: u32 = 8;
pub(crate) const FLAG_ACTIVATE: u32 = 32;
const FLAG_SCALE_OUT: u32 = 64;
const FLAG_SCALE_IN: u32 = 128;
const PACK_MODE_SHIFT: u32 = 8;
const PACK_CORR: u32 = 0;
const PACK_FLIP: u32 = 1;
const PACK_PHASE: u32 = 2;
/// Input channels per pack workgroup (`gemm_pack.comp`).
const PACK_CHANNELS: usize = 8;

/// Largest `tn` [`conv_tiles`] picks (the bound of [`packed_len_bound`]).
pub const TN_MAX: usize = 32;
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

const fn b(name: &'static str, access: Access) -> BindingDecl {
    BindingDecl { name, access }
}
const CONV_BINDINGS: &[BindingDecl] = &[
    b("In", Access::Read),
    b("InAct", Access::Read),
    b("Packed", Access::Read),
    b("Params", Access::Read),
    b("Out", Access::ReadWrite),
];
const WGRAD_BINDINGS: &[BindingDecl] =
    &[b("In", Access::Read), b("InAct", Access::Read), b("X", Access::Read), b("Partials", Access::Write)];

/// The product kernel, one variant per correlation form: `(TU, S, phased)` =
/// (3, 1, no), (3, 2, no), (4, 2, no), (2, 1, four phases).
pub static NN_GEMM_CONV: [KernelDecl; 4] = [
    KernelDecl { name: "nn_gemm_conv_u3_s1", spirv: include_spirv!("nn_gemm_conv_u3_s1"), bindings: CONV_BINDINGS },
    KernelDecl { name: "nn_gemm_conv_u3_s2", spirv: include_spirv!("nn_gemm_conv_u3_s2"), bindings: CONV_BINDINGS },
    KernelDecl { name: "nn_gemm_conv_u4_s2", spirv: include_spirv!("nn_gemm_conv_u4_s2"), bindings: CONV_BINDINGS },
    KernelDecl {
        name: "nn_gemm_conv_u2_phased",
        spirv: include_spirv!("nn_gemm_conv_u2_phased"),
        bindings: CONV_BINDINGS,
    },
];
/// The weight-gradient kernel for the layers' forward maps: 3×3 stride 1, 3×3 stride 2, 4×4/2
/// transposed (phased).
pub static NN_GEMM_WGRAD: [KernelDecl; 3] = [
    KernelDecl { name: "nn_gemm_wgrad_u3_s1", spirv: include_spirv!("nn_gemm_wgrad_u3_s1"), bindings: WGRAD_BINDINGS },
    KernelDecl { name: "nn_gemm_wgrad_u3_s2", spirv: include_spirv!("nn_gemm_wgrad_u3_s2"), bindings: WGRAD_BINDINGS },
    KernelDecl {
        name: "nn_gemm_wgrad_u2_phased",
        spirv: include_spirv!("nn_gemm_wgrad_u2_phased"),
        bindings: WGRAD_BINDINGS,
    },
];
/// Weight packing.
pub static NN_GEMM_PACK: KernelDecl = KernelDecl {
    name: "nn_gemm_pack",
    spirv: include_spirv!("nn_gemm_pack"),
    bindings: &[b("Params", Access::Read), b("WnState", Access::Read), b("Packed", Access::Write)],
};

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

    fn check(&self) {
        let ok = matches!((self.ksize, self.stride, self.transposed), (3, 1, _) | (3, 2, _) | (4, 2, _));
        assert!(ok, "no implicit-GEMM form for the gather map {self:?}");
    }

    fn conv_variant(&self) -> usize {
        self.check();
        match (self.taps_per_axis(), self.input_stride(), self.phased()) {
            (3, 1, false) => 0,
            (3, 2, false) => 1,
            (4, 2, false) => 2,
            (2, 1, true) => 3,
            other => unreachable!("correlation form {other:?}"),
        }
    }

    fn wgrad_variant(&self) -> usize {
        match (self.ksize, self.stride, self.transposed) {
            (3, 1, false) => 0,
            (3, 2, false) => 1,
            (4, 2, true) => 2,
            other => panic!("no weight-gradient kernel for the forward map {other:?}"),
        }
    }

    fn pack_mode(&self) -> u32 {
        if self.phased() {
            PACK_PHASE
        } else if self.transposed {
            PACK_FLIP
        } else {
            PACK_CORR
        }
    }

    /// `IOFF` of the (non-phased) correlation form; phased maps derive theirs per phase.
    fn origin(&self, pad: usize) -> i32 {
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
}

impl DeviceLimits {
    /// The limits of `ctx`'s device.
    pub fn of(ctx: &Context) -> Self {
        let caps = ctx.caps();
        Self {
            subgroup_size: caps.subgroup_size,
            max_shared_bytes: caps.max_shared_memory_bytes,
            max_invocations: crate::vk::device::REQUIRED_WORKGROUP_INVOCATIONS,
        }
    }

    fn shared_budget(&self) -> u32 {
        self.max_shared_bytes.min(SHARED_BUDGET)
    }
}

fn pow2_at_least(n: usize) -> u32 {
    n.max(1).next_power_of_two() as u32
}

/// `tn` for `n` output channels: [`TN_MAX`], or the smallest multiple of 4 covering fewer, so
/// that narrow outputs (3, 11 channels) do not pad to a wide block.
fn channel_block(n: usize) -> u32 {
    n.next_multiple_of(4).min(TN_MAX) as u32
}

/// `(tn, ns_blocks)`: channels per invocation and channel blocks per workgroup, from the
/// channels and the device only — the packed weights' layout does not depend on the image size,
/// so frozen weights are packed once for every size.
fn pack_layout(limits: &DeviceLimits, shape: &GatherShape) -> (u32, u32) {
    let tn = channel_block(shape.out_channels);
    let blocks = shape.out_channels.div_ceil(tn as usize);
    let budget = limits.max_invocations.min(TARGET_INVOCATIONS);
    let py = if shape.map.phased() { 2 } else { 1 };
    let ns_blocks = if blocks % 2 == 0 && 2 * py * limits.subgroup_size <= budget { 2 } else { 1 };
    (tn, ns_blocks)
}

/// The product kernel's tiles for `shape` on a device with `limits`.
///
/// `tm` = 4 positions × `tn` ≤ 32 channels per invocation; a tile of `gx·tm` columns (8, 16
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
    let tn = (REGISTER_BLOCK / taps).next_power_of_two().clamp(4, TN_MAX as u32).min(channel_block(shape.out_channels));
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
fn packed_blocks(spec: &ConvSpec, shape: &GatherShape) -> usize {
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

/// Where a pack pass takes the weight-norm scale from.
#[derive(Debug, Clone, Copy)]
pub enum Scale<'a> {
    /// Plain weights.
    None,
    /// `g/‖v‖` of the output channel `n`, from a weight-norm state at this element offset.
    Out(&'a Buffer<f32>, usize),
    /// `g/‖v‖` of the input channel `c` (an adjoint's), from a weight-norm state.
    In(&'a Buffer<f32>, usize),
}

/// Packed weights: a buffer and a 4-aligned float offset.
#[derive(Debug, Clone, Copy)]
pub struct PackedAt<'a> {
    /// The buffer (bound whole).
    pub buffer: &'a Buffer<f32>,
    /// Float offset (a multiple of 4).
    pub offset: usize,
}

/// The epilogue of a product pass.
#[derive(Debug, Clone, Copy)]
pub struct Epilogue<'a> {
    /// Bias buffer and how it is added.
    pub bias: Bias<'a>,
    /// LeakyReLU slope applied to the output (`None`: no activation).
    pub activation: Option<f32>,
    /// Add into the output instead of writing it.
    pub accumulate: bool,
}

/// The bias a product pass adds.
#[derive(Debug, Clone, Copy)]
pub enum Bias<'a> {
    /// None.
    None,
    /// `b[n]` at this element offset.
    Tied(&'a Buffer<f32>, usize),
    /// `b[n][qy][qx]` at this element offset.
    Untied(&'a Buffer<f32>, usize),
}

/// A tensor in a buffer: the buffer and its element offset.
pub type Tensor<'a> = (&'a Buffer<f32>, usize);

type Cache = Mutex<HashMap<(usize, [u32; 8]), Kernel<GemmParams>>>;

/// The GEMM pipelines of one device: the pack kernel, and the product and weight-gradient
/// kernels per specialization, created on first use.
#[derive(Clone)]
pub struct Gemm {
    shared: Arc<Shared>,
    limits: DeviceLimits,
    pack: Kernel<GemmParams>,
    conv: Arc<Cache>,
    wgrad: Arc<Cache>,
}

impl std::fmt::Debug for Gemm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gemm").field("limits", &self.limits).finish_non_exhaustive()
    }
}

impl Gemm {
    /// Checks the device offers what the kernels need and creates the pack pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        let caps = ctx.caps();
        let missing = |feature: String| Error::MissingFeature { device: caps.device_name.clone(), feature };
        let sg = caps.subgroup_size;
        if !(sg.is_power_of_two() && (4..=64).contains(&sg)) {
            return Err(missing(format!(
                "a power-of-two subgroup size from 4 to 64 (the implicit-GEMM convolutions; this device has {sg})"
            )));
        }
        Ok(Self {
            shared: Arc::clone(&ctx.shared),
            limits: DeviceLimits::of(ctx),
            pack: Kernel::new(ctx, &NN_GEMM_PACK)?,
            conv: Arc::default(),
            wgrad: Arc::default(),
        })
    }

    /// [`Gemm::new`] choosing tiles for tighter `limits` than the device's (tests: other
    /// devices' tile shapes on this one). Panics unless `limits` has the device's subgroup size,
    /// at most its shared memory and invocations, and room for two subgroups (the engine's 256
    /// invocations always have it).
    pub fn with_limits(ctx: &Context, limits: DeviceLimits) -> Result<Self> {
        let device = DeviceLimits::of(ctx);
        assert!(
            limits.subgroup_size == device.subgroup_size
                && limits.max_shared_bytes <= device.max_shared_bytes
                && limits.max_invocations <= device.max_invocations
                && limits.max_invocations >= 2 * limits.subgroup_size,
            "limits {limits:?} are not within the device's {device:?}"
        );
        Ok(Self { limits, ..Self::new(ctx)? })
    }

    /// The limits tiles are chosen from.
    pub fn limits(&self) -> &DeviceLimits {
        &self.limits
    }

    /// The product kernel's tiles for `shape` on this device.
    pub fn conv_tiles(&self, shape: &GatherShape) -> ConvSpec {
        conv_tiles(&self.limits, shape)
    }

    fn kernel<S: crate::kernel::SpecConstants + std::fmt::Debug>(
        &self,
        cache: &Cache,
        decl: &KernelDecl,
        variant: usize,
        spec: &S,
    ) -> Kernel<GemmParams> {
        let key: [u32; 8] =
            bytemuck::cast_slice::<u8, u32>(bytemuck::bytes_of(spec)).try_into().expect("8 spec constants");
        let mut cache = cache.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(k) = cache.get(&(variant, key)) {
            return k.clone();
        }
        // Creation only fails when the driver runs out of memory compiling: not a caller bug,
        // but record_* have no error path; Gemm::prepare creates ahead of time with one.
        let kernel = Kernel::specialized_on(&self.shared, decl, spec)
            .unwrap_or_else(|e| panic!("creating \"{}\" with {spec:?}: {e}", decl.name));
        cache.insert((variant, key), kernel.clone());
        kernel
    }

    /// Creates the pipelines the product passes of `shapes` use (optional: they are otherwise
    /// created when first recorded), so that creation errors surface here.
    pub fn prepare(&self, shapes: &[GatherShape]) -> Result<()> {
        for shape in shapes {
            let spec = self.conv_tiles(shape);
            let variant = shape.map.conv_variant();
            let key: [u32; 8] = bytemuck::cast(spec);
            let mut cache = self.conv.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((variant, key)) {
                e.insert(Kernel::specialized_on(&self.shared, &NN_GEMM_CONV[variant], &spec)?);
            }
        }
        Ok(())
    }

    /// Records the packing of `W(n, c, k) = v[weight + n·so + c·si + k]` (times `scale`; the
    /// tensor holds `weight_len` floats) for the product pass of `shape` into `packed`
    /// ([`packed_len`] floats).
    pub fn record_pack(
        &self,
        rec: &mut Recorder,
        shape: &GatherShape,
        weights: Tensor<'_>,
        weight_len: usize,
        scale: Scale<'_>,
        packed: PackedAt<'_>,
    ) {
        let spec = self.conv_tiles(shape);
        let len = packed_len(&spec, shape);
        check_packed(&packed, len);
        let (scale_buf, scale_offset, flag) = match scale {
            Scale::None => (weights.0, 0, 0),
            Scale::Out(b, o) => (b, o, FLAG_SCALE_OUT),
            Scale::In(b, o) => (b, o, FLAG_SCALE_IN),
        };
        check_tensor(weights, weight_len, "weights");
        let p = GemmParams {
            packed_offset: as_u32(packed.offset / 4, "packed offset"),
            weight_offset: as_u32(weights.1, "weight offset"),
            scale_offset: as_u32(scale_offset, "scale offset"),
            in_channels: as_u32(shape.in_channels, "channels"),
            out_channels: as_u32(shape.out_channels, "channels"),
            ksize: shape.map.ksize as u32,
            weight_stride_out: as_u32(shape.weight_stride_out, "weight stride"),
            weight_stride_in: as_u32(shape.weight_stride_in, "weight stride"),
            n_blocks: packed_blocks(&spec, shape) as u32,
            count: as_u32(len, "packed weights"),
            chunks: spec.tn,
            flags: flag | (shape.map.pack_mode() << PACK_MODE_SHIFT),
            ..GemmParams::default()
        };
        rec.dispatch_grid(
            &self.pack,
            &[bind("Params", weights.0), bind("WnState", scale_buf), bind("Packed", packed.buffer)],
            &p,
            [as_u32(shape.in_channels.div_ceil(PACK_CHANNELS), "packed channels"), shape.map.phases() as u32, 1],
        );
    }

    /// Records `out (+)= epilogue(Σ in·W)` for `shape` with weights packed by
    /// [`Gemm::record_pack`]. `act`: the layer output whose activation derivative (slope
    /// `act_slope`) multiplies the input, for adjoints.
    #[allow(clippy::too_many_arguments)]
    pub fn record_conv(
        &self,
        rec: &mut Recorder,
        shape: &GatherShape,
        input: Tensor<'_>,
        act: Option<(Tensor<'_>, f32)>,
        packed: PackedAt<'_>,
        out: Tensor<'_>,
        epilogue: Epilogue<'_>,
    ) {
        shape.map.check();
        let spec = self.conv_tiles(shape);
        check_packed(&packed, packed_len(&spec, shape));
        let in_len = shape.in_channels * shape.in_height * shape.in_width;
        let out_len = shape.out_channels * shape.out_height * shape.out_width;
        check_tensor(input, in_len, "input");
        check_tensor(out, out_len, "output");
        let mut flags = 0;
        let mut p = GemmParams {
            in_offset: as_u32(input.1, "input offset"),
            out_offset: as_u32(out.1, "output offset"),
            packed_offset: as_u32(packed.offset / 4, "packed offset"),
            in_channels: as_u32(shape.in_channels, "channels"),
            in_height: as_u32(shape.in_height, "height"),
            in_width: as_u32(shape.in_width, "width"),
            out_channels: as_u32(shape.out_channels, "channels"),
            out_height: as_u32(shape.out_height, "height"),
            out_width: as_u32(shape.out_width, "width"),
            pad: shape.pad as u32,
            origin: shape.map.origin(shape.pad),
            ksize: shape.map.ksize as u32,
            n_blocks: packed_blocks(&spec, shape) as u32,
            slope: 1.0,
            ..GemmParams::default()
        };
        let act_buf = match act {
            Some((y, slope)) => {
                check_tensor(y, in_len, "activation");
                p.act_offset = as_u32(y.1, "activation offset");
                p.slope = slope;
                flags |= FLAG_INPUT_GRAD;
                y.0
            }
            None => input.0,
        };
        let bias_buf = match epilogue.bias {
            Bias::None => packed.buffer,
            Bias::Tied(b, o) => {
                check_tensor((b, o), shape.out_channels, "bias");
                p.bias_offset = as_u32(o, "bias offset");
                flags |= FLAG_BIAS_TIED;
                b
            }
            Bias::Untied(b, o) => {
                check_tensor((b, o), out_len, "bias");
                p.bias_offset = as_u32(o, "bias offset");
                flags |= FLAG_BIAS_UNTIED;
                b
            }
        };
        if let Some(slope) = epilogue.activation {
            assert!(act.is_none(), "a product pass applies an activation or reads a derivative, not both");
            p.slope = slope;
            flags |= FLAG_ACTIVATE;
        }
        if epilogue.accumulate {
            flags |= FLAG_ACCUMULATE;
        }
        p.flags = flags;
        let (npy, npx) = shape.phase_grid();
        let tiles = npy.div_ceil(spec.gy as usize) * npx.div_ceil((spec.gx * spec.tm) as usize);
        assert!(!shape.map.phased() || shape.pad == 1, "phased maps are written for pad 1, not {}", shape.pad);
        let grid = [
            as_u32(tiles, "conv tiles"),
            as_u32(packed_blocks(&spec, shape) / spec.ns_blocks as usize, "conv channel blocks"),
            1,
        ];
        let variant = shape.map.conv_variant();
        let kernel = self.kernel(&self.conv, &NN_GEMM_CONV[variant], variant, &spec);
        rec.dispatch_grid(
            &kernel,
            &[
                bind("In", input.0),
                bind("InAct", act_buf),
                bind("Packed", packed.buffer),
                bind("Params", bias_buf),
                bind("Out", out.0),
            ],
            &p,
            grid,
        );
    }

    /// Records the weight-gradient partials of the forward map `shape` (`x` its input, `y` its
    /// output, `d_y` the upstream gradient, activation slope `slope`) into `partials`:
    /// `[chunk][weight layout]`, [`wgrad_chunks`] chunks of `weight_len` floats from offset 0.
    #[allow(clippy::too_many_arguments)]
    pub fn record_wgrad(
        &self,
        rec: &mut Recorder,
        shape: &GatherShape,
        weight_len: usize,
        x: Tensor<'_>,
        y: Tensor<'_>,
        d_y: Tensor<'_>,
        slope: f32,
        partials: &Buffer<f32>,
    ) {
        let variant = shape.map.wgrad_variant();
        let spec = wgrad_tiles(&self.limits, shape);
        let (chunks, rows) = wgrad_chunks(shape, weight_len);
        assert!(partials.len() >= chunks * weight_len, "weight-gradient partials overflow \"{}\"", partials.name());
        let out_len = shape.out_channels * shape.out_height * shape.out_width;
        check_tensor(x, shape.in_channels * shape.in_height * shape.in_width, "x");
        check_tensor(y, out_len, "y");
        check_tensor(d_y, out_len, "d_y");
        let p = GemmParams {
            in_offset: as_u32(d_y.1, "d_y offset"),
            act_offset: as_u32(y.1, "y offset"),
            x_offset: as_u32(x.1, "x offset"),
            in_channels: as_u32(shape.in_channels, "channels"),
            in_height: as_u32(shape.in_height, "height"),
            in_width: as_u32(shape.in_width, "width"),
            out_channels: as_u32(shape.out_channels, "channels"),
            out_height: as_u32(shape.out_height, "height"),
            out_width: as_u32(shape.out_width, "width"),
            pad: shape.pad as u32,
            origin: shape.map.origin(shape.pad),
            ksize: shape.map.ksize as u32,
            weight_stride_out: as_u32(shape.weight_stride_out, "weight stride"),
            weight_stride_in: as_u32(shape.weight_stride_in, "weight stride"),
            n_blocks: as_u32(rows, "rows per chunk"),
            count: as_u32(weight_len, "weights"),
            chunks: chunks as u32,
            slope,
            ..GemmParams::default()
        };
        let c_blocks = shape.in_channels.div_ceil((spec.sg * spec.gc) as usize);
        let n_blocks = shape.out_channels.div_ceil((spec.tn * spec.gn) as usize);
        let kernel = self.kernel(&self.wgrad, &NN_GEMM_WGRAD[variant], variant, &spec);
        rec.dispatch_grid(
            &kernel,
            &[bind("In", d_y.0), bind("InAct", y.0), bind("X", x.0), bind("Partials", partials)],
            &p,
            [as_u32(c_blocks * n_blocks, "weight-gradient blocks"), chunks as u32, 1],
        );
    }
}

fn check_packed(packed: &PackedAt<'_>, len: usize) {
    assert!(packed.offset % 4 == 0, "packed weights must start at a multiple of 4 floats, not {}", packed.offset);
    assert!(
        packed.offset + len <= packed.buffer.len(),
        "packed weights: {len} floats at {} overflow \"{}\" (len {})",
        packed.offset,
        packed.buffer.name(),
        packed.buffer.len()
    );
}

fn check_tensor(t: Tensor<'_>, len: usize, what: &str) {
    assert!(
        t.1.checked_add(len).is_some_and(|end| end <= t.0.len()),
        "{what}: {len} floats at {} overflow \"{}\" (len {})",
        t.1,
        t.0.name(),
        t.0.len()
    );
    as_u32(t.1 + len, what);
}
