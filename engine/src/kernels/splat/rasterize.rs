//! Front-to-back tile rasterization of binned 2D Gaussians, and its adjoint (DESIGN §6; the
//! CPU reference is [`super::rasterize_cpu`]).
//!
//! - Inputs: [`Bins`] (tile ranges, sorted ids), the [`Projection`]'s `means2d`, `conics`
//!   (and `depths` for the depth plane), `colors` planar `[C][N]`, `opacities [N]`, a
//!   background of `C` floats. C ∈ {3, 4} ([`VARIANTS`], a `CHANNELS` define each); an
//!   optional accumulated-depth plane.
//! - Outputs ([`RasterOutputs`]): `image` planar `[C][H][W]` `= Σ wᵢcᵢ + T·bg`, `alpha [H][W]
//!   = 1 − T`, `depth [H][W] = Σ wᵢzᵢ` (when rendered; divide by alpha for the expected
//!   depth), and for the adjoint `final_t [H][W]` and `last_index [H][W]`.
//! - Adjoint, two passes and no atomics: from `d_image`, `d_alpha` (and `d_depth`), each tile
//!   sums its pixels' gradients of every entry of its list (per subgroup, then across subgroups
//!   in a fixed order) into one partial per intersection, written at the intersection's
//!   emission slot in [`RasterPartials`] (caller-sized scratch, one plane per gradient
//!   component); then one invocation per Gaussian adds its partials in emission order
//!   ([`Bins`]' module docs) and *writes* `d_means2d [N][2]`, `d_conics [N][3]`,
//!   `d_colors [C][N]`, `d_opacities [N]` (and `d_depths [N]`). The same inputs give the same
//!   bytes on every run.

use crate::buffer::{Buffer, MemoryKind};
use crate::kernel::{binding as b, Access, BindingDecl, Kernel, KernelDecl};
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Bind, Recorder};
use crate::{include_spirv, push_constants, Context, Result};

use super::bin::Bins;
use super::project::Projection;

push_constants! {
    /// Push constants of `splat/rasterize.comp`.
    pub struct RasterizeParams { pub n: u32, pub width: u32, pub height: u32, pub tiles_x: u32 }
}

push_constants! {
    /// Push constants of `splat/rasterize_reduce.comp`.
    pub struct RasterReduceParams { pub n: u32, pub capacity: u32 }
}

const COMMON: [BindingDecl; 7] = [
    b("TileRanges", Access::Read),
    b("Values", Access::Read),
    b("Means2d", Access::Read),
    b("Conics", Access::Read),
    b("Opacities", Access::Read),
    b("Colors", Access::Read),
    b("Background", Access::Read),
];
const DEPTHS: BindingDecl = b("Depths", Access::Read);
const FORWARD_OUT: [BindingDecl; 4] =
    [b("Image", Access::Write), b("Alpha", Access::Write), b("FinalT", Access::Write), b("LastIndex", Access::Write)];
const BACKWARD_IN: [BindingDecl; 5] = [
    b("FinalT", Access::Read),
    b("LastIndex", Access::Read),
    b("ImageGrad", Access::Read),
    b("AlphaGrad", Access::Read),
    b("SortedSlots", Access::Read),
];
const DEPTH_FORWARD: BindingDecl = b("DepthImage", Access::Write);
const DEPTH_BACKWARD: BindingDecl = b("DepthImageGrad", Access::Read);

/// The partial planes' binding names, in plane order: mean x, y, conic a, b, c, opacity, then
/// one per value plane (colours, then depth).
pub const PARTIAL_NAMES: [&str; 11] = [
    "PartialMeanX",
    "PartialMeanY",
    "PartialConicA",
    "PartialConicB",
    "PartialConicC",
    "PartialOpacity",
    "PartialValue0",
    "PartialValue1",
    "PartialValue2",
    "PartialValue3",
    "PartialValue4",
];
/// The first `M` partial planes with `access`.
const fn partials<const M: usize>(access: Access) -> [BindingDecl; M] {
    let mut all = [b("", access); M];
    let mut i = 0;
    while i < M {
        all[i] = b(PARTIAL_NAMES[i], access);
        i += 1;
    }
    all
}
const REDUCE_IN: [BindingDecl; 3] =
    [b("Order", Access::Read), b("Offsets", Access::Read), b("TouchedSorted", Access::Read)];
const REDUCE_OUT: [BindingDecl; 4] = [
    b("Means2dGrad", Access::Write),
    b("ConicsGrad", Access::Write),
    b("OpacitiesGrad", Access::Write),
    b("ColorsGrad", Access::Write),
];
const DEPTHS_GRAD: BindingDecl = b("DepthsGrad", Access::Write);

macro_rules! concat_bindings {
    ($($part:expr),*) => {{
        const LEN: usize = 0 $(+ $part.len())*;
        const ALL: [BindingDecl; LEN] = {
            let mut all = [COMMON[0]; LEN];
            let mut at = 0;
            $(
                let part: &[BindingDecl] = &$part;
                let mut i = 0;
                while i < part.len() {
                    all[at] = part[i];
                    at += 1;
                    i += 1;
                }
            )*
            all
        };
        &ALL
    }};
}

macro_rules! variant {
    ($name:literal, $bindings:expr) => {
        KernelDecl { name: $name, spirv: include_spirv!($name), bindings: $bindings }
    };
}

const FORWARD: &[BindingDecl] = concat_bindings!(COMMON, FORWARD_OUT);
const FORWARD_DEPTH: &[BindingDecl] = concat_bindings!(COMMON, [DEPTHS], FORWARD_OUT, [DEPTH_FORWARD]);
const BACKWARD_C3: &[BindingDecl] = concat_bindings!(COMMON, BACKWARD_IN, partials::<9>(Access::Write));
const BACKWARD_C3_DEPTH: &[BindingDecl] =
    concat_bindings!(COMMON, [DEPTHS], BACKWARD_IN, [DEPTH_BACKWARD], partials::<10>(Access::Write));
const BACKWARD_C4: &[BindingDecl] = concat_bindings!(COMMON, BACKWARD_IN, partials::<10>(Access::Write));
const BACKWARD_C4_DEPTH: &[BindingDecl] =
    concat_bindings!(COMMON, [DEPTHS], BACKWARD_IN, [DEPTH_BACKWARD], partials::<11>(Access::Write));
const REDUCE_C3: &[BindingDecl] = concat_bindings!(REDUCE_IN, partials::<9>(Access::Read), REDUCE_OUT);
const REDUCE_C3_DEPTH: &[BindingDecl] =
    concat_bindings!(REDUCE_IN, partials::<10>(Access::Read), REDUCE_OUT, [DEPTHS_GRAD]);
const REDUCE_C4: &[BindingDecl] = concat_bindings!(REDUCE_IN, partials::<10>(Access::Read), REDUCE_OUT);
const REDUCE_C4_DEPTH: &[BindingDecl] =
    concat_bindings!(REDUCE_IN, partials::<11>(Access::Read), REDUCE_OUT, [DEPTHS_GRAD]);

/// One compiled format: `(channels, depth plane, [forward, adjoint partials] per
/// [`ROW_VARIANTS`] entry, adjoint reduce)`.
type Variant = (usize, bool, [[KernelDecl; 2]; 2], KernelDecl);

/// Pixels per invocation of the compiled rasterizer variants (`ROWS` in `rasterize.comp`).
pub const ROW_VARIANTS: [u32; 2] = [2, 8];

/// Every compiled variant (`glsl/shaders.toml`); add a channel count there and here.
pub static VARIANTS: [Variant; 4] = [
    (
        3,
        false,
        [
            [variant!("splat_rasterize_rgb_r2", FORWARD), variant!("splat_rasterize_rgb_r2_backward", BACKWARD_C3)],
            [variant!("splat_rasterize_rgb_r8", FORWARD), variant!("splat_rasterize_rgb_r8_backward", BACKWARD_C3)],
        ],
        variant!("splat_rasterize_rgb_reduce", REDUCE_C3),
    ),
    (
        3,
        true,
        [
            [
                variant!("splat_rasterize_rgb_depth_r2", FORWARD_DEPTH),
                variant!("splat_rasterize_rgb_depth_r2_backward", BACKWARD_C3_DEPTH),
            ],
            [
                variant!("splat_rasterize_rgb_depth_r8", FORWARD_DEPTH),
                variant!("splat_rasterize_rgb_depth_r8_backward", BACKWARD_C3_DEPTH),
            ],
        ],
        variant!("splat_rasterize_rgb_depth_reduce", REDUCE_C3_DEPTH),
    ),
    (
        4,
        false,
        [
            [variant!("splat_rasterize_c4_r2", FORWARD), variant!("splat_rasterize_c4_r2_backward", BACKWARD_C4)],
            [variant!("splat_rasterize_c4_r8", FORWARD), variant!("splat_rasterize_c4_r8_backward", BACKWARD_C4)],
        ],
        variant!("splat_rasterize_c4_reduce", REDUCE_C4),
    ),
    (
        4,
        true,
        [
            [
                variant!("splat_rasterize_c4_depth_r2", FORWARD_DEPTH),
                variant!("splat_rasterize_c4_depth_r2_backward", BACKWARD_C4_DEPTH),
            ],
            [
                variant!("splat_rasterize_c4_depth_r8", FORWARD_DEPTH),
                variant!("splat_rasterize_c4_depth_r8_backward", BACKWARD_C4_DEPTH),
            ],
        ],
        variant!("splat_rasterize_c4_depth_reduce", REDUCE_C4_DEPTH),
    ),
];

/// What the rasterizer renders.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RasterFormat {
    /// Colour channels (3).
    pub channels: usize,
    /// Also render the accumulated-depth plane.
    pub depth: bool,
}

impl RasterFormat {
    /// RGB, no depth.
    pub const RGB: Self = Self { channels: 3, depth: false };
    /// RGB and accumulated depth.
    pub const RGB_DEPTH: Self = Self { channels: 3, depth: true };

    /// Whether a variant for this format is compiled.
    pub fn is_built(&self) -> bool {
        VARIANTS.iter().any(|(c, d, _, _)| *c == self.channels && *d == self.depth)
    }
}

/// Forward outputs for one image size.
#[derive(Debug)]
pub struct RasterOutputs {
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Planar `[C][H][W]`.
    pub image: Buffer<f32>,
    /// `[H][W]`.
    pub alpha: Buffer<f32>,
    /// `[H][W]` accumulated depth (one float when depth is not rendered).
    pub depth: Buffer<f32>,
    /// `[H][W]` final transmittance.
    pub final_t: Buffer<f32>,
    /// `[H][W]` one past the last contributing entry of the sorted ids.
    pub last_index: Buffer<u32>,
}

impl RasterOutputs {
    /// Device-local outputs of a `width × height` image in `format`.
    pub fn new(ctx: &Context, format: RasterFormat, width: u32, height: u32) -> Result<Self> {
        let pixels = (width as usize * height as usize).max(1);
        Ok(Self {
            width,
            height,
            image: Buffer::new(ctx, format.channels * pixels, MemoryKind::DeviceLocal, "raster image")?,
            alpha: Buffer::new(ctx, pixels, MemoryKind::DeviceLocal, "raster alpha")?,
            depth: Buffer::new(ctx, if format.depth { pixels } else { 1 }, MemoryKind::DeviceLocal, "raster depth")?,
            final_t: Buffer::new(ctx, pixels, MemoryKind::DeviceLocal, "raster final transmittance")?,
            last_index: Buffer::new(ctx, pixels, MemoryKind::DeviceLocal, "raster last index")?,
        })
    }
}

/// Per-Gaussian attributes the rasterizer composites.
#[derive(Debug)]
pub struct RasterInputs<'a> {
    /// Projected means, conics, depths.
    pub projection: &'a Projection,
    /// Planar `[C][N]`.
    pub colors: &'a Buffer<f32>,
    /// `[N]`.
    pub opacities: &'a Buffer<f32>,
    /// `C` floats.
    pub background: &'a Buffer<f32>,
    /// Gaussians (the colours' plane stride).
    pub n: usize,
}

/// Upstream gradients of the rendered planes.
#[derive(Debug)]
pub struct RasterUpstream<'a> {
    /// Planar `[C][H][W]`.
    pub image: &'a Buffer<f32>,
    /// `[H][W]`.
    pub alpha: &'a Buffer<f32>,
    /// `[H][W]`, read when depth is rendered.
    pub depth: Option<&'a Buffer<f32>>,
}

/// Gradient outputs, written by [`Rasterize::record_backward`].
#[derive(Debug)]
pub struct RasterGrads<'a> {
    /// `[N][2]`.
    pub means2d: &'a Buffer<f32>,
    /// `[N][3]`.
    pub conics: &'a Buffer<f32>,
    /// Planar `[C][N]`.
    pub colors: &'a Buffer<f32>,
    /// `[N]`.
    pub opacities: &'a Buffer<f32>,
    /// `[N]`, written when depth is rendered.
    pub depths: Option<&'a Buffer<f32>>,
}

/// Per-intersection partial gradients of the adjoint: `6 + planes` float planes of `capacity`
/// entries each (mean x, y, conic a, b, c, opacity, then colours and depth), indexed by
/// emission slot. Sized with the [`Bins`] they serve (grow both together).
#[derive(Debug)]
pub struct RasterPartials {
    planes: Vec<Buffer<f32>>,
    capacity: usize,
}

impl RasterPartials {
    /// Device-local partials for `capacity` intersections of `format`.
    pub fn new(ctx: &Context, format: RasterFormat, capacity: usize) -> Result<Self> {
        let count = 6 + format.channels + usize::from(format.depth);
        let planes = PARTIAL_NAMES[..count]
            .iter()
            .map(|name| Buffer::new(ctx, capacity.max(1), MemoryKind::DeviceLocal, name))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { planes, capacity })
    }

    /// Intersections the partials hold.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn binds(&self) -> impl Iterator<Item = Bind<'_>> {
        PARTIAL_NAMES.iter().zip(&self.planes).map(|(&name, plane)| bind(name, plane))
    }
}

/// The rasterizer's pipelines for one [`RasterFormat`].
#[derive(Debug)]
pub struct Rasterize {
    format: RasterFormat,
    rows: u32,
    forward: Kernel<RasterizeParams>,
    backward: Kernel<RasterizeParams>,
    reduce: Kernel<RasterReduceParams>,
}

impl Rasterize {
    /// Pipelines for `format`, with the pixels per invocation [`Rasterize::rows_for`] picks for
    /// this device.
    pub fn new(ctx: &Context, format: RasterFormat) -> Result<Self> {
        Self::with_rows(ctx, format, Self::rows_for(ctx))
    }

    /// Pixels per invocation for this device: 8 on a CPU driver, whose subgroup reductions and
    /// shared-memory loads are lane loops, so each one should cover as many pixels as possible
    /// (16 ran 1.15–1.3× faster forward + backward on lavapipe, but GPU-assisted validation's
    /// compile of its variants took over 15 minutes, so it is not built); 2 on a GPU, where they
    /// are a few shuffles and more invocations per tile hide latency. (Chosen without a GPU to
    /// measure on: `benches/benches/splat.rs` times both with `SPLAT_BENCH_ROWS`.)
    pub fn rows_for(ctx: &Context) -> u32 {
        if ctx.caps().is_cpu() {
            8
        } else {
            2
        }
    }

    /// Pipelines for `format` with `rows` pixels per invocation (one of [`ROW_VARIANTS`]).
    pub fn with_rows(ctx: &Context, format: RasterFormat, rows: u32) -> Result<Self> {
        let Some((_, _, per_rows, reduce)) =
            VARIANTS.iter().find(|(c, d, _, _)| *c == format.channels && *d == format.depth)
        else {
            let built: Vec<usize> = VARIANTS.iter().map(|v| v.0).collect();
            panic!("the rasterizer is built for {built:?} channels, not {}", format.channels);
        };
        let Some(at) = ROW_VARIANTS.iter().position(|&r| r == rows) else {
            panic!("the rasterizer is built for {ROW_VARIANTS:?} pixels per invocation, not {rows}");
        };
        let [forward, backward] = &per_rows[at];
        Ok(Self {
            format,
            rows,
            forward: Kernel::new(ctx, forward)?,
            backward: Kernel::new(ctx, backward)?,
            reduce: Kernel::new(ctx, reduce)?,
        })
    }

    /// Pixels per invocation of these pipelines.
    pub fn rows(&self) -> u32 {
        self.rows
    }

    /// The format these pipelines render.
    pub fn format(&self) -> RasterFormat {
        self.format
    }

    fn check(&self, bins: &Bins, inputs: &RasterInputs<'_>, out: &RasterOutputs) {
        let n = inputs.n;
        let c = self.format.channels;
        assert_eq!(
            bins.tiles(),
            super::tile_grid(out.width, out.height),
            "bins were sized for another image size than {}×{}",
            out.width,
            out.height
        );
        assert!(inputs.projection.capacity() >= n, "projection holds fewer than {n} Gaussians");
        assert!(
            inputs.colors.len() >= c * n,
            "colors \"{}\" holds {} floats; {n} Gaussians × {c} need {}",
            inputs.colors.name(),
            inputs.colors.len(),
            c * n
        );
        assert!(
            inputs.opacities.len() >= n,
            "opacities \"{}\" holds {} floats, not {n}",
            inputs.opacities.name(),
            inputs.opacities.len()
        );
        assert!(inputs.background.len() >= c, "background holds {} floats, not {c}", inputs.background.len());
        let pixels = out.width as usize * out.height as usize;
        assert!(
            out.image.len() >= c * pixels
                && out.alpha.len() >= pixels
                && (!self.format.depth || out.depth.len() >= pixels),
            "raster outputs are smaller than {}×{}",
            out.width,
            out.height
        );
    }

    fn params(inputs: &RasterInputs<'_>, out: &RasterOutputs) -> RasterizeParams {
        RasterizeParams {
            n: as_u32(inputs.n.max(1), "Gaussians"),
            width: out.width,
            height: out.height,
            tiles_x: out.width.div_ceil(super::TILE_SIZE),
        }
    }

    fn inputs<'a>(&self, bins: &'a Bins, inputs: &RasterInputs<'a>) -> Vec<Bind<'a>> {
        let mut binds = vec![
            bind("TileRanges", &bins.tile_ranges),
            bind("Values", &bins.sorted_ids),
            bind("Means2d", &inputs.projection.means2d),
            bind("Conics", &inputs.projection.conics),
            bind("Opacities", inputs.opacities),
            bind("Colors", inputs.colors),
            bind("Background", inputs.background),
        ];
        if self.format.depth {
            binds.push(bind("Depths", &inputs.projection.depths));
        }
        binds
    }

    /// Records the forward render of `bins` into `out`.
    pub fn record(&self, rec: &mut Recorder, bins: &Bins, inputs: &RasterInputs<'_>, out: &RasterOutputs) {
        self.check(bins, inputs, out);
        if out.width == 0 || out.height == 0 {
            return;
        }
        let mut binds = self.inputs(bins, inputs);
        binds.extend([
            bind("Image", &out.image),
            bind("Alpha", &out.alpha),
            bind("FinalT", &out.final_t),
            bind("LastIndex", &out.last_index),
        ]);
        if self.format.depth {
            binds.push(bind("DepthImage", &out.depth));
        }
        let (tiles_x, tiles_y) = bins.tiles();
        rec.dispatch_grid(&self.forward, &binds, &Self::params(inputs, out), [tiles_x, tiles_y, 1]);
    }

    /// Records the adjoint of [`Rasterize::record`] (same `bins`, `inputs` — whose `n` is the
    /// binning's — and `out`): partials into `partials`, then the gradients, written.
    #[allow(clippy::too_many_arguments)]
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        bins: &Bins,
        inputs: &RasterInputs<'_>,
        out: &RasterOutputs,
        upstream: &RasterUpstream<'_>,
        grads: &RasterGrads<'_>,
        partials: &RasterPartials,
    ) {
        self.check(bins, inputs, out);
        let (n, c) = (inputs.n, self.format.channels);
        let pixels = out.width as usize * out.height as usize;
        assert!(
            upstream.image.len() >= c * pixels && upstream.alpha.len() >= pixels,
            "upstream image gradients are smaller than {}×{}",
            out.width,
            out.height
        );
        assert!(
            grads.means2d.len() >= 2 * n
                && grads.conics.len() >= 3 * n
                && grads.colors.len() >= c * n
                && grads.opacities.len() >= n,
            "rasterizer gradient outputs are smaller than {n} Gaussians"
        );
        assert!(
            partials.capacity >= bins.capacity() && partials.planes.len() == 6 + c + usize::from(self.format.depth),
            "the partials hold {} intersections of {} planes; the bins {} of this format",
            partials.capacity,
            partials.planes.len(),
            bins.capacity()
        );
        let depth = self.format.depth.then(|| {
            let d_depth = upstream.depth.expect("the depth plane is rendered: pass its upstream gradient");
            let d_depths = grads.depths.expect("the depth plane is rendered: pass a depths gradient buffer");
            assert!(d_depth.len() >= pixels && d_depths.len() >= n, "depth gradients are too small");
            (d_depth, d_depths)
        });
        if n == 0 {
            return;
        }
        if pixels > 0 {
            let mut binds = self.inputs(bins, inputs);
            binds.extend([
                bind("FinalT", &out.final_t),
                bind("LastIndex", &out.last_index),
                bind("ImageGrad", upstream.image),
                bind("AlphaGrad", upstream.alpha),
                bind("SortedSlots", &bins.sorted_slots),
            ]);
            if let Some((d_depth, _)) = depth {
                binds.push(bind("DepthImageGrad", d_depth));
            }
            binds.extend(partials.binds());
            let (tiles_x, tiles_y) = bins.tiles();
            rec.dispatch_grid(&self.backward, &binds, &Self::params(inputs, out), [tiles_x, tiles_y, 1]);
        }
        let mut binds = vec![
            bind("Order", &bins.order),
            bind("Offsets", &bins.offsets),
            bind("TouchedSorted", &bins.touched_sorted),
            bind("Means2dGrad", grads.means2d),
            bind("ConicsGrad", grads.conics),
            bind("OpacitiesGrad", grads.opacities),
            bind("ColorsGrad", grads.colors),
        ];
        binds.extend(partials.binds());
        if let Some((_, d_depths)) = depth {
            binds.push(bind("DepthsGrad", d_depths));
        }
        let params = RasterReduceParams {
            n: as_u32(n, "Gaussians"),
            capacity: as_u32(bins.capacity(), "intersection capacity"),
        };
        rec.dispatch(&self.reduce, &binds, &params, groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }
}
