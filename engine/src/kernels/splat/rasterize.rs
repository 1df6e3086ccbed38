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
//! - Adjoint: from `d_image`, `d_alpha` (and `d_depth`) zeroes then accumulates
//!   `d_means2d [N][2]`, `d_conics [N][3]`, `d_colors [C][N]`, `d_opacities [N]` (and
//!   `d_depths [N]`): per-subgroup sums, then float32 atomic add — or a compare-and-swap loop
//!   where the device lacks it — so the summation order, not the value, varies between runs.

use crate::buffer::{Buffer, MemoryKind};
use crate::kernel::{Access, BindingDecl, Kernel, KernelDecl};
use crate::kernels::as_u32;
use crate::kernels::fill::Fill;
use crate::recorder::{bind, Bind, Recorder};
use crate::{include_spirv, push_constants, Context, Result};

use super::bin::Bins;
use super::project::Projection;

push_constants! {
    /// Push constants of `splat/rasterize.comp`.
    pub struct RasterizeParams { pub n: u32, pub width: u32, pub height: u32, pub tiles_x: u32 }
}

const COMMON: [BindingDecl; 7] = [
    BindingDecl { name: "TileRanges", access: Access::Read },
    BindingDecl { name: "Values", access: Access::Read },
    BindingDecl { name: "Means2d", access: Access::Read },
    BindingDecl { name: "Conics", access: Access::Read },
    BindingDecl { name: "Opacities", access: Access::Read },
    BindingDecl { name: "Colors", access: Access::Read },
    BindingDecl { name: "Background", access: Access::Read },
];
const DEPTHS: BindingDecl = BindingDecl { name: "Depths", access: Access::Read };
const FORWARD_OUT: [BindingDecl; 4] = [
    BindingDecl { name: "Image", access: Access::Write },
    BindingDecl { name: "Alpha", access: Access::Write },
    BindingDecl { name: "FinalT", access: Access::Write },
    BindingDecl { name: "LastIndex", access: Access::Write },
];
const BACKWARD_IO: [BindingDecl; 8] = [
    BindingDecl { name: "FinalT", access: Access::Read },
    BindingDecl { name: "LastIndex", access: Access::Read },
    BindingDecl { name: "ImageGrad", access: Access::Read },
    BindingDecl { name: "AlphaGrad", access: Access::Read },
    BindingDecl { name: "Means2dGrad", access: Access::ReadWrite },
    BindingDecl { name: "ConicsGrad", access: Access::ReadWrite },
    BindingDecl { name: "OpacitiesGrad", access: Access::ReadWrite },
    BindingDecl { name: "ColorsGrad", access: Access::ReadWrite },
];
const DEPTH_FORWARD: BindingDecl = BindingDecl { name: "DepthImage", access: Access::Write };
const DEPTH_BACKWARD: [BindingDecl; 2] = [
    BindingDecl { name: "DepthImageGrad", access: Access::Read },
    BindingDecl { name: "DepthsGrad", access: Access::ReadWrite },
];

macro_rules! concat_bindings {
    ($($part:expr),*) => {{
        const LEN: usize = 0 $(+ $part.len())*;
        const ALL: [BindingDecl; LEN] = {
            let mut all = [COMMON[0]; LEN];
            let mut at = 0;
            $(
                let part = $part;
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
const BACKWARD: &[BindingDecl] = concat_bindings!(COMMON, BACKWARD_IO);
const BACKWARD_DEPTH: &[BindingDecl] = concat_bindings!(COMMON, [DEPTHS], BACKWARD_IO, DEPTH_BACKWARD);

/// One compiled variant: `(channels, depth plane, [forward, adjoint with float atomics,
/// adjoint with compare-and-swap])`.
type Variant = (usize, bool, [KernelDecl; 3]);

/// Every compiled variant (`glsl/shaders.toml`); add a channel count there and here.
pub static VARIANTS: [Variant; 4] = [
    (
        3,
        false,
        [
            variant!("splat_rasterize_rgb", FORWARD),
            variant!("splat_rasterize_rgb_backward_atomic", BACKWARD),
            variant!("splat_rasterize_rgb_backward_cas", BACKWARD),
        ],
    ),
    (
        3,
        true,
        [
            variant!("splat_rasterize_rgb_depth", FORWARD_DEPTH),
            variant!("splat_rasterize_rgb_depth_backward_atomic", BACKWARD_DEPTH),
            variant!("splat_rasterize_rgb_depth_backward_cas", BACKWARD_DEPTH),
        ],
    ),
    (
        4,
        false,
        [
            variant!("splat_rasterize_c4", FORWARD),
            variant!("splat_rasterize_c4_backward_atomic", BACKWARD),
            variant!("splat_rasterize_c4_backward_cas", BACKWARD),
        ],
    ),
    (
        4,
        true,
        [
            variant!("splat_rasterize_c4_depth", FORWARD_DEPTH),
            variant!("splat_rasterize_c4_depth_backward_atomic", BACKWARD_DEPTH),
            variant!("splat_rasterize_c4_depth_backward_cas", BACKWARD_DEPTH),
        ],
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
        VARIANTS.iter().any(|(c, d, _)| *c == self.channels && *d == self.depth)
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

/// Gradient outputs, zeroed then accumulated by [`Rasterize::record_backward`].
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

/// The rasterizer's pipelines for one [`RasterFormat`].
#[derive(Debug)]
pub struct Rasterize {
    format: RasterFormat,
    forward: Kernel<RasterizeParams>,
    backward: Kernel<RasterizeParams>,
    zero: Fill,
    uses_atomic_float: bool,
}

impl Rasterize {
    /// Pipelines for `format`; the adjoint uses float atomics where the device has them.
    pub fn new(ctx: &Context, format: RasterFormat) -> Result<Self> {
        Self::with_atomics(ctx, format, ctx.caps().float32_atomic_add)
    }

    /// As [`Rasterize::new`], choosing the adjoint's accumulation (`false`: compare-and-swap).
    pub fn with_atomics(ctx: &Context, format: RasterFormat, atomic_float: bool) -> Result<Self> {
        assert!(!atomic_float || ctx.caps().float32_atomic_add, "float32 atomic add is not enabled on this device");
        let Some((_, _, [forward, atomic, cas])) =
            VARIANTS.iter().find(|(c, d, _)| *c == format.channels && *d == format.depth)
        else {
            let built: Vec<usize> = VARIANTS.iter().map(|v| v.0).collect();
            panic!("the rasterizer is built for {built:?} channels, not {}", format.channels);
        };
        let backward = if atomic_float { atomic } else { cas };
        Ok(Self {
            format,
            forward: Kernel::new(ctx, forward)?,
            backward: Kernel::new(ctx, backward)?,
            zero: Fill::new(ctx)?,
            uses_atomic_float: atomic_float,
        })
    }

    /// The format these pipelines render.
    pub fn format(&self) -> RasterFormat {
        self.format
    }

    /// Whether the adjoint accumulates with float atomic add (else compare-and-swap).
    pub fn uses_atomic_float(&self) -> bool {
        self.uses_atomic_float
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

    /// Records the adjoint of [`Rasterize::record`] (same `bins`, `inputs`, `out`).
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        bins: &Bins,
        inputs: &RasterInputs<'_>,
        out: &RasterOutputs,
        upstream: &RasterUpstream<'_>,
        grads: &RasterGrads<'_>,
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
        let depth = self.format.depth.then(|| {
            let d_depth = upstream.depth.expect("the depth plane is rendered: pass its upstream gradient");
            let d_depths = grads.depths.expect("the depth plane is rendered: pass a depths gradient buffer");
            assert!(d_depth.len() >= pixels && d_depths.len() >= n, "depth gradients are too small");
            (d_depth, d_depths)
        });
        for (buffer, len) in
            [(grads.means2d, 2 * n), (grads.conics, 3 * n), (grads.colors, c * n), (grads.opacities, n)]
        {
            self.zero.record(rec, &buffer.cast::<u32>(), 0, len, 0);
        }
        if let Some((_, d_depths)) = depth {
            self.zero.record(rec, &d_depths.cast::<u32>(), 0, n, 0);
        }
        if out.width == 0 || out.height == 0 || n == 0 {
            return;
        }
        let mut binds = self.inputs(bins, inputs);
        binds.extend([
            bind("FinalT", &out.final_t),
            bind("LastIndex", &out.last_index),
            bind("ImageGrad", upstream.image),
            bind("AlphaGrad", upstream.alpha),
            bind("Means2dGrad", grads.means2d),
            bind("ConicsGrad", grads.conics),
            bind("OpacitiesGrad", grads.opacities),
            bind("ColorsGrad", grads.colors),
        ]);
        if let Some((d_depth, d_depths)) = depth {
            binds.extend([bind("DepthImageGrad", d_depth), bind("DepthsGrad", d_depths)]);
        }
        let (tiles_x, tiles_y) = bins.tiles();
        rec.dispatch_grid(&self.backward, &binds, &Self::params(inputs, out), [tiles_x, tiles_y, 1]);
    }
}
