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
//!   weights are read as vec4s at addresses the same across each group of `sg` invocations (one load
//!   broadcast to a subgroup); no subgroup operations (roles from `gl_SubgroupID` read wrong on
//!   llvmpipe at 32 and 64 lanes). Bias (tied or untied), LeakyReLU and accumulation into
//!   the output in the epilogue; an activation derivative read from `y` applied to the input at
//!   staging (adjoints).
//! - **Weight gradients** (`gemm_wgrad.comp`): `M` = input channels (one per lane), `N` = output
//!   channels, `K` = pixels, the same window staging and phases: partial sums per chunk of rows
//!   ([`wgrad_chunks`], device-independent) written to caller scratch in the layer's weight
//!   layout, summed afterwards in a fixed order, so gradients are bit-reproducible run to run (no
//!   atomics).
//! - **Fetch kernels** (the `GEMM_FETCH` variants of `gemm_conv.comp` and `gemm_wgrad.comp`, where
//!   [`DeviceLimits::load_path`] is [`LoadPath::Fetch`]: CPU drivers): the same tiles, grid and summation order as the
//!   staged kernels — so bitwise the same results — with the input, the activation, `x` and the
//!   packed weights read through uniform texel buffers (whole buffers, views cached per buffer)
//!   and nothing staged in shared memory; the weight gradient reads `d_y·act'(y)` from
//!   `gemm_dpre.comp`'s row-padded copy ([`dpre_len`] floats of caller scratch), 4 positions per
//!   fetch. On llvmpipe every storage-buffer or shared-memory load whose address the compiler
//!   cannot prove constant (a loop counter is not) is a loop over the lanes with a branch per
//!   lane and component, and a texel fetch is one branch-free gather. A buffer over
//!   `maxTexelBufferElements` texels takes the staged kernel.
//! - **Tiles** ([`conv_tiles`], [`wgrad_tiles`]): specialization constants ([`ConvSpec`],
//!   [`WgradSpec`]) chosen per device and shape from [`DeviceLimits`]: the subgroup size fixes
//!   the tile granularity (whole subgroups per block of positions), the invocation limit the
//!   workgroup, shared memory the stage depth and tile size, and whether loads run lane by lane
//!   (CPU drivers) the register block's shape (16 positions × 8 channels rather than 4 × 32); the
//!   shape picks narrower channel blocks (and wider position blocks) for narrow outputs and
//!   smaller tiles for small images. One pipeline per
//!   (variant, specialization), created on first use ([`Gemm::prepare`] creates them ahead) and
//!   kept.
//! - **Bad input**: any channel count and image size (padding channels and positions compute on
//!   zeros and are not stored); tensors are bound whole, so one over `maxStorageBufferRange` is
//!   refused when recorded (the recorder's check), never accessed out of bounds.
//! - Needs a power-of-two subgroup size in 4..=64
//!   ([`Gemm::new`] names what is missing). A cooperative-matrix (tensor core) path would be a
//!   further product kernel reading the same packed weights behind a capability check; none
//!   ships (no device was at hand to test one).

mod tiles;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::buffer::{Buffer, TexelFormat};
use crate::context::Shared;
use crate::kernel::{Kernel, KernelDecl};
use crate::kernels::{as_u32, groups_for};
use crate::recorder::{bind, bind_texels, Recorder};
use crate::{Context, Error, LoadPath, Result};

pub use tiles::*;

pub use crate::kernels::generated::GemmParams;
use crate::kernels::generated::{
    self, GEMM_FLAG_ACCUMULATE, GEMM_FLAG_ACTIVATE, GEMM_FLAG_BIAS_TIED, GEMM_FLAG_BIAS_UNTIED, GEMM_FLAG_INPUT_GRAD,
    GEMM_FLAG_SCALE_IN, GEMM_FLAG_SCALE_OUT,
};

const PACK_MODE_SHIFT: u32 = 8;
/// Input channels per pack workgroup (`gemm_pack.comp`).
const PACK_CHANNELS: usize = 8;

/// The product kernel, one variant per correlation form: `(TU, S, phased)` =
/// (3, 1, no), (3, 2, no), (4, 2, no), (2, 1, four phases).
pub static NN_GEMM_CONV: [&KernelDecl; 4] = [
    &generated::NN_GEMM_CONV_U3_S1,
    &generated::NN_GEMM_CONV_U3_S2,
    &generated::NN_GEMM_CONV_U4_S2,
    &generated::NN_GEMM_CONV_U2_PHASED,
];
/// The product kernel for devices whose loads run lane by lane ([`LoadPath::Fetch`]): the
/// `GEMM_FETCH` variant of `gemm_conv.comp`, the same tiles and results as [`NN_GEMM_CONV`], reading through
/// texel buffers; per correlation form, without and with the input's activation derivative.
pub static NN_GEMM_CONV_FETCH: [&KernelDecl; 8] = [
    &generated::NN_GEMM_CONV_FETCH_U3_S1,
    &generated::NN_GEMM_CONV_FETCH_U3_S1_GRAD,
    &generated::NN_GEMM_CONV_FETCH_U3_S2,
    &generated::NN_GEMM_CONV_FETCH_U3_S2_GRAD,
    &generated::NN_GEMM_CONV_FETCH_U4_S2,
    &generated::NN_GEMM_CONV_FETCH_U4_S2_GRAD,
    &generated::NN_GEMM_CONV_FETCH_U2_PHASED,
    &generated::NN_GEMM_CONV_FETCH_U2_PHASED_GRAD,
];

/// The weight-gradient kernel for the layers' forward maps: 3×3 stride 1, 3×3 stride 2, 4×4/2
/// transposed (phased).
pub static NN_GEMM_WGRAD: [&KernelDecl; 3] =
    [&generated::NN_GEMM_WGRAD_U3_S1, &generated::NN_GEMM_WGRAD_U3_S2, &generated::NN_GEMM_WGRAD_U2_PHASED];
/// The weight-gradient kernel for devices whose loads run lane by lane: the `GEMM_FETCH` variant
/// of `gemm_wgrad.comp`,
/// the same tiles and results as [`NN_GEMM_WGRAD`], reading `x` and the padded pre-activation
/// gradient of [`NN_GEMM_DPRE`] through texel buffers.
pub static NN_GEMM_WGRAD_FETCH: [&KernelDecl; 3] = [
    &generated::NN_GEMM_WGRAD_FETCH_U3_S1,
    &generated::NN_GEMM_WGRAD_FETCH_U3_S2,
    &generated::NN_GEMM_WGRAD_FETCH_U2_PHASED,
];

pub use crate::kernels::generated::NN_GEMM_DPRE;

/// Floats of the padded pre-activation gradient a weight-gradient pass of the forward map
/// `shape` needs as scratch (a multiple of 4; used on devices whose loads run lane by lane).
pub fn dpre_len(shape: &GatherShape) -> usize {
    shape.out_channels * shape.out_height * shape.out_width.next_multiple_of(4)
}

pub use crate::kernels::generated::NN_GEMM_PACK;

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
    dpre: Kernel<GemmParams>,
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
            dpre: Kernel::new(ctx, &NN_GEMM_DPRE)?,
            conv: Arc::default(),
            wgrad: Arc::default(),
        })
    }

    /// [`Gemm::new`] choosing tiles and kernels for tighter `limits` than the device's (tests:
    /// other devices' tile shapes and kernels on this one). Panics unless `limits` has the
    /// device's subgroup size, at most its shared memory, invocations and texels per view, and
    /// room for two subgroups (the engine's 256 invocations always have it).
    pub fn with_limits(ctx: &Context, limits: DeviceLimits) -> Result<Self> {
        let device = DeviceLimits::of(ctx);
        assert!(
            limits.subgroup_size == device.subgroup_size
                && limits.max_shared_bytes <= device.max_shared_bytes
                && limits.max_texel_elements <= device.max_texel_elements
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
    /// created when first recorded), so that creation errors surface here; `input_grad`: the
    /// passes read an activation derivative (adjoints).
    pub fn prepare(&self, shapes: &[GatherShape], input_grad: bool) -> Result<()> {
        for shape in shapes {
            let spec = self.conv_tiles(shape);
            let (decl, key) = self.conv_kernel_decl(shape, input_grad, self.limits.load_path);
            let spec_key: [u32; 8] = bytemuck::cast(spec);
            let mut cache = self.conv.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((key, spec_key)) {
                e.insert(Kernel::specialized_on(&self.shared, decl, &spec)?);
            }
        }
        Ok(())
    }

    /// The product kernel for `shape`, and its cache key: the fetch variant (see
    /// [`NN_GEMM_CONV_FETCH`]) for [`LoadPath::Fetch`], else the staged one.
    fn conv_kernel_decl(&self, shape: &GatherShape, input_grad: bool, path: LoadPath) -> (&'static KernelDecl, usize) {
        let variant = shape.map.conv_variant();
        if path == LoadPath::Fetch {
            let index = 2 * variant + usize::from(input_grad);
            (NN_GEMM_CONV_FETCH[index], NN_GEMM_CONV.len() + index)
        } else {
            (NN_GEMM_CONV[variant], variant)
        }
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
            Scale::Out(b, o) => (b, o, GEMM_FLAG_SCALE_OUT),
            Scale::In(b, o) => (b, o, GEMM_FLAG_SCALE_IN),
        };
        check_tensor(weights, weight_len, "weights");
        let p = GemmParams {
            packed_offset: as_u32(packed.offset / 4, "packed offset"),
            weight_offset: as_u32(weights.1, "weight offset"),
            scale_offset: as_u32(scale_offset, "scale offset"),
            n_blocks: packed_blocks(&spec, shape) as u32,
            count: as_u32(len, "packed weights"),
            chunks: spec.tn,
            flags: flag | (shape.map.pack_mode() << PACK_MODE_SHIFT),
            ..geometry_params(shape)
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
        let (in_len, out_len) = (shape.input_len(), shape.output_len());
        check_tensor(input, in_len, "input");
        check_tensor(out, out_len, "output");
        let mut flags = 0;
        let mut p = GemmParams {
            in_offset: as_u32(input.1, "input offset"),
            out_offset: as_u32(out.1, "output offset"),
            packed_offset: as_u32(packed.offset / 4, "packed offset"),
            n_blocks: packed_blocks(&spec, shape) as u32,
            slope: 1.0,
            ..geometry_params(shape)
        };
        let act_buf = match act {
            Some((y, slope)) => {
                check_tensor(y, in_len, "activation");
                p.act_offset = as_u32(y.1, "activation offset");
                p.slope = slope;
                flags |= GEMM_FLAG_INPUT_GRAD;
                y.0
            }
            None => input.0,
        };
        let bias_buf = match epilogue.bias {
            Bias::None => packed.buffer,
            Bias::Tied(b, o) => {
                check_tensor((b, o), shape.out_channels, "bias");
                p.bias_offset = as_u32(o, "bias offset");
                flags |= GEMM_FLAG_BIAS_TIED;
                b
            }
            Bias::Untied(b, o) => {
                check_tensor((b, o), out_len, "bias");
                p.bias_offset = as_u32(o, "bias offset");
                flags |= GEMM_FLAG_BIAS_UNTIED;
                b
            }
        };
        if let Some(slope) = epilogue.activation {
            assert!(act.is_none(), "a product pass applies an activation or reads a derivative, not both");
            p.slope = slope;
            flags |= GEMM_FLAG_ACTIVATE;
        }
        if epilogue.accumulate {
            flags |= GEMM_FLAG_ACCUMULATE;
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
        let path = self.path_for(&[(input.0, 1), (act_buf, 1), (packed.buffer, 4)]);
        let (decl, key) = self.conv_kernel_decl(shape, act.is_some(), path);
        let kernel = self.kernel(&self.conv, decl, key, &spec);
        if path == LoadPath::Fetch {
            rec.dispatch_grid(
                &kernel,
                &[
                    bind_texels("In", input.0, TexelFormat::F32),
                    bind_texels("InAct", act_buf, TexelFormat::F32),
                    bind_texels("Packed", packed.buffer, TexelFormat::F32x4),
                    bind("Params", bias_buf),
                    bind("Out", out.0),
                ],
                &p,
                grid,
            );
            return;
        }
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
    /// `dpre`: [`dpre_len`] floats of scratch at a 4-aligned offset (written and read where loads
    /// run lane by lane, untouched elsewhere).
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
        dpre: PackedAt<'_>,
    ) {
        let variant = shape.map.wgrad_variant();
        let spec = wgrad_tiles(&self.limits, shape);
        let (chunks, rows) = wgrad_chunks(shape, weight_len);
        assert!(partials.len() >= chunks * weight_len, "weight-gradient partials overflow \"{}\"", partials.name());
        let out_len = shape.output_len();
        check_tensor(x, shape.input_len(), "x");
        check_tensor(y, out_len, "y");
        check_tensor(d_y, out_len, "d_y");
        check_packed(&dpre, dpre_len(shape));
        let p = GemmParams {
            in_offset: as_u32(d_y.1, "d_y offset"),
            act_offset: as_u32(y.1, "y offset"),
            x_offset: as_u32(x.1, "x offset"),
            n_blocks: as_u32(rows, "rows per chunk"),
            count: as_u32(weight_len, "weights"),
            chunks: chunks as u32,
            slope,
            ..geometry_params(shape)
        };
        let c_blocks = shape.in_channels.div_ceil((spec.sg * spec.gc) as usize);
        let n_blocks = shape.out_channels.div_ceil((spec.tn * spec.gn) as usize);
        let grid = [as_u32(c_blocks * n_blocks, "weight-gradient blocks"), chunks as u32, 1];
        if self.path_for(&[(x.0, 1), (dpre.buffer, 4)]) == LoadPath::Fetch {
            let count = dpre_len(shape);
            let q = GemmParams { out_offset: as_u32(dpre.offset, "dpre offset"), count: as_u32(count, "dpre"), ..p };
            rec.dispatch(
                &self.dpre,
                &[bind("In", d_y.0), bind("InAct", y.0), bind("Dpre", dpre.buffer)],
                &q,
                groups_for(count, 256),
            );
            let key = NN_GEMM_WGRAD.len() + variant;
            let kernel = self.kernel(&self.wgrad, NN_GEMM_WGRAD_FETCH[variant], key, &spec);
            let fetch_params = GemmParams { out_offset: as_u32(dpre.offset / 4, "dpre offset"), ..p };
            rec.dispatch_grid(
                &kernel,
                &[
                    bind_texels("X", x.0, TexelFormat::F32),
                    bind_texels("Dpre", dpre.buffer, TexelFormat::F32x4),
                    bind("Partials", partials),
                ],
                &fetch_params,
                grid,
            );
            return;
        }
        let kernel = self.kernel(&self.wgrad, NN_GEMM_WGRAD[variant], variant, &spec);
        rec.dispatch_grid(
            &kernel,
            &[bind("In", d_y.0), bind("InAct", y.0), bind("X", x.0), bind("Partials", partials)],
            &p,
            grid,
        );
    }

    /// The path a pass over `buffers` takes: [`DeviceLimits::load_path`], except that the fetch
    /// kernels run only where every `(buffer, floats per texel)` fits one texel view (a buffer
    /// bound whole at offset 0, always aligned); the staged ones otherwise.
    fn path_for(&self, buffers: &[(&Buffer<f32>, usize)]) -> LoadPath {
        let max = self.limits.max_texel_elements;
        let fits = buffers.iter().all(|&(b, per_texel)| (b.len() / per_texel) as u64 <= max);
        if self.limits.load_path == LoadPath::Fetch && fits {
            LoadPath::Fetch
        } else {
            LoadPath::Staged
        }
    }
}

/// The push constants every GEMM pass takes from the shape alone (sizes, map, weight strides).
fn geometry_params(shape: &GatherShape) -> GemmParams {
    GemmParams {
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
        ..GemmParams::default()
    }
}

fn check_packed(packed: &PackedAt<'_>, len: usize) {
    assert!(
        packed.offset.is_multiple_of(4),
        "packed weights must start at a multiple of 4 floats, not {}",
        packed.offset
    );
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
