//! The rasterizer's inputs, outputs and scratch ([`super::rasterize`] records into them): the
//! format it renders, the planes of one image size, the per-Gaussian attributes it composites,
//! the upstream and written gradients, and the adjoint's per-intersection partials.

use crate::buffer::{Buffer, MemoryKind, TexelFormat};
use crate::recorder::{bind, bind_texels, Bind};
use crate::{Context, Result};

use super::project::Projection;
use super::raster_kernels::{Variant, PARTIAL_NAMES};
use super::rasterize::Rasterize;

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
        Variant::find(self.channels, self.depth).is_some()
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
/// emission slot. Sized with the [`super::bin::Bins`] they serve (grow both together).
#[derive(Debug)]
pub struct RasterPartials {
    pub(super) planes: Vec<Buffer<f32>>,
    pub(super) capacity: usize,
    /// Partials per intersection (`capacity` × this floats per plane).
    pub(super) per_slot: usize,
}

impl RasterPartials {
    /// Device-local partials for `capacity` intersections of `format`, as many per intersection
    /// as this device's rasterizer writes ([`Rasterize::partials_per_slot`]).
    pub fn new(ctx: &Context, format: RasterFormat, capacity: usize) -> Result<Self> {
        let count = 6 + format.channels + usize::from(format.depth);
        // Past one binding's range, the fetch adjoint falls back to the staged one (one per slot).
        let per_slot = Some(Rasterize::partials_per_slot(ctx, ctx.caps().load_path()))
            .filter(|&k| (capacity * k * 4) as u64 <= ctx.caps().max_storage_buffer_range)
            .unwrap_or(1);
        let planes = PARTIAL_NAMES[..count]
            .iter()
            .map(|name| Buffer::new(ctx, (capacity * per_slot).max(1), MemoryKind::DeviceLocal, name))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { planes, capacity, per_slot })
    }

    /// Intersections the partials hold.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub(super) fn binds(&self) -> impl Iterator<Item = Bind<'_>> {
        PARTIAL_NAMES.iter().zip(&self.planes).map(|(&name, plane)| bind(name, plane))
    }

    /// The planes as R32F texels (each within `maxTexelBufferElements`, the caller checks).
    pub(super) fn fetch_binds(&self) -> impl Iterator<Item = Bind<'_>> {
        PARTIAL_NAMES.iter().zip(&self.planes).map(|(&name, plane)| bind_texels(name, plane, TexelFormat::F32))
    }
}
