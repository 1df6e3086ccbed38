//! The photometric training loss on the GPU, `L = λ_L1·L1 + λ_SSIM·(1 − SSIM)` (see the
//! [`super`] contract for L1 and SSIM), its adjoint to the rendered image, and the combined
//! float64 CPU reference.
//!
//! - Inputs: `image` and `target`, planar `[C][H][W]` float32 ([`ImageShape`]); weights
//!   [`LossWeights`]. Outputs: `values` (≥ [`LOSS_VALUES`] floats) = `[loss, l1, ssim, mse]`,
//!   and `grad` (planar, same shape) `= grad_scale · dL/d image` — overwritten or added to
//!   ([`GradMode`]).
//! - Passes, all recorded into the caller's recorder:
//!   1. `loss_tiles` — one workgroup per 16×16 tile of one channel: separable blur of
//!      `x, d = x − t, x², t², d²` in shared memory (26×26 span with a 5-pixel zero halo),
//!      per-pixel SSIM, its partials with respect to the blurred maps that depend on `x`
//!      (written to scratch for the adjoint), and the tile's sums of `1 − S`, `|d|`, `d²`.
//!      Blurring `d` rather than `x t` is the float32 accuracy measure: the differences that
//!      decide S where the images are flat and nearly equal (`B1 − A1 = μ_d²`,
//!      `B2 − A2 = σ_d²`) never come from cancelling blurs of `x` and `t`, the adjoint is free
//!      of terms ~1/C2 that cancel, and identical images give `S = 1` and a zero gradient
//!      exactly. (The float64 CPU reference keeps the textbook `x t` form.)
//!   2. `loss_reduce` — one workgroup sums the tile partials in a fixed order and writes
//!      `values`; the adjoint does not need it ([`PhotometricLoss::record_tiles`] suffices).
//!      No float atomics anywhere: two runs give bit-identical values and gradients.
//!   3. `loss_tiles_backward` — blurs the three partial maps (the window is symmetric, so the
//!      transposed blur is the same blur) and combines them with `x`, `t` and the L1 sign term.
//! - Scratch: one float buffer of [`PhotometricLoss::scratch_requirements`] words: three
//!   partial maps of `C·H·W` floats, then one `vec4` per tile; each region at the device's
//!   storage-buffer offset alignment. The adjoint reads what the forward left there, so
//!   [`PhotometricLoss::record_backward`] must follow [`PhotometricLoss::record`] (or
//!   [`PhotometricLoss::record_tiles`]) on the same images and scratch, or use
//!   [`PhotometricLoss::record_loss_and_grad`].
//! - Dispatches: `C·⌈H/16⌉·⌈W/16⌉` workgroups per tile pass (tiled past 65,535 by the
//!   recorder) and one for the reduction. `grad`, `values` and `scratch` must not alias the
//!   images or each other (checked per buffer: distinct buffers, not ranges, are required).

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::as_u32;
use crate::kernels::generated::PHOTOMETRIC_FLAG_ACCUMULATE;
use crate::recorder::{bind, Bind, Recorder};
use crate::{Context, Result};

use super::l1::{l1_backward_cpu, l1_cpu, mse_cpu};
use super::ssim::{ssim_backward_cpu, ssim_cpu};
use super::{ImageShape, LossValues, LossWeights, LOSS_VALUES};

/// Tile edge in pixels (one workgroup per tile and channel).
pub const LOSS_TILE: usize = 16;
/// Floats of one tile partial (a `vec4`).
const PARTIAL_FLOATS: usize = 4;

pub use crate::kernels::generated::{LossReduceParams, LossTileParams, LOSS_REDUCE, LOSS_TILES, LOSS_TILES_BACKWARD};

/// Whether the adjoint overwrites the gradient buffer or adds to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GradMode {
    /// `grad = grad_scale · dL/dx` (the buffer's old contents are ignored).
    #[default]
    Overwrite,
    /// `grad += grad_scale · dL/dx`, for fusing with other terms on the same image.
    Accumulate,
}

/// The rendered image and its target.
#[derive(Debug, Clone, Copy)]
pub struct LossImages<'a> {
    /// Rendered image, planar `[C][H][W]`.
    pub image: &'a Buffer<f32>,
    /// Target (constant: no gradient), same shape.
    pub target: &'a Buffer<f32>,
    /// Their shape.
    pub shape: ImageShape,
}

impl<'a> LossImages<'a> {
    /// These images with the weights and the scratch of one loss evaluation.
    pub fn pass(self, weights: LossWeights, scratch: &'a Buffer<f32>) -> LossPass<'a> {
        LossPass { images: self, weights, scratch }
    }
}

/// What the forward pass and its adjoint both take: the images, the weights, and the scratch the
/// forward fills and the adjoint reads ([`LossImages::pass`] makes one).
#[derive(Debug, Clone, Copy)]
pub struct LossPass<'a> {
    /// The rendered image and its target.
    pub images: LossImages<'a>,
    /// `λ_L1`, `λ_SSIM`.
    pub weights: LossWeights,
    /// At least [`PhotometricLoss::scratch_requirements`] floats.
    pub scratch: &'a Buffer<f32>,
}

/// Where the adjoint goes.
#[derive(Debug, Clone, Copy)]
pub struct GradOutput<'a> {
    /// Planar `[C][H][W]` gradient buffer.
    pub grad: &'a Buffer<f32>,
    /// Multiplies the gradient (e.g. a loss weight of an outer sum, or `n` to undo the mean).
    pub scale: f32,
    /// Overwrite or accumulate.
    pub mode: GradMode,
}

impl<'a> GradOutput<'a> {
    /// `grad = dL/dx`.
    pub fn overwrite(grad: &'a Buffer<f32>) -> Self {
        Self { grad, scale: 1.0, mode: GradMode::Overwrite }
    }
}

/// Where each region of the scratch buffer lives, in floats.
#[derive(Debug, Clone, Copy)]
struct ScratchLayout {
    n: usize,
    maps: [usize; 3],
    partials: usize,
    tiles: usize,
    total: usize,
}

/// The photometric-loss kernels.
#[derive(Debug, Clone)]
pub struct PhotometricLoss {
    tiles: Kernel<LossTileParams>,
    tiles_backward: Kernel<LossTileParams>,
    reduce: Kernel<LossReduceParams>,
    align_words: usize,
    max_binding_bytes: u64,
}

impl PhotometricLoss {
    /// Creates the three pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        let caps = ctx.caps();
        Ok(Self {
            tiles: Kernel::new(ctx, &LOSS_TILES)?,
            tiles_backward: Kernel::new(ctx, &LOSS_TILES_BACKWARD)?,
            reduce: Kernel::new(ctx, &LOSS_REDUCE)?,
            // Partials are vec4s: their offset must also be 16-byte aligned.
            align_words: (caps.storage_buffer_offset_alignment as usize).div_ceil(4).max(PARTIAL_FLOATS),
            max_binding_bytes: caps.max_storage_buffer_range,
        })
    }

    /// Tiles (= workgroups of each tile pass) for `shape`.
    pub fn tile_count(shape: ImageShape) -> usize {
        shape.channels * shape.height.div_ceil(LOSS_TILE) * shape.width.div_ceil(LOSS_TILE)
    }

    fn layout(&self, shape: ImageShape) -> ScratchLayout {
        let n = shape.len();
        let stride = n.next_multiple_of(self.align_words);
        let tiles = Self::tile_count(shape);
        let partials = 3 * stride;
        ScratchLayout { n, maps: [0, stride, 2 * stride], partials, tiles, total: partials + PARTIAL_FLOATS * tiles }
    }

    /// Scratch floats for images of `shape`: three partial maps of `C·H·W` floats and one
    /// `vec4` per tile, each region aligned. Allocate once and reuse; every call checks that
    /// the scratch it is given covers its own shape.
    pub fn scratch_requirements(&self, shape: ImageShape) -> usize {
        shape.assert_valid();
        self.layout(shape).total
    }

    /// The layout of `shape`'s scratch, once `scratch` is known to hold it.
    fn scratch_layout(&self, shape: ImageShape, scratch: &Buffer<f32>) -> ScratchLayout {
        shape.assert_valid();
        let layout = self.layout(shape);
        assert!(
            scratch.len() >= layout.total,
            "loss scratch \"{}\" holds {} floats; {shape:?} needs {} (scratch_requirements)",
            scratch.name(),
            scratch.len(),
            layout.total
        );
        layout
    }

    fn check(&self, images: &LossImages<'_>, scratch: &Buffer<f32>) -> ScratchLayout {
        let shape = images.shape;
        shape.assert_valid();
        let n = shape.len();
        for (what, b) in [("image", images.image), ("target", images.target)] {
            assert!(b.len() >= n, "{what} \"{}\" holds {} floats; {shape:?} needs {n}", b.name(), b.len());
        }
        assert!(
            4 * n as u64 <= self.max_binding_bytes,
            "an image of {n} floats exceeds one binding (maxStorageBufferRange {} bytes)",
            self.max_binding_bytes
        );
        let layout = self.scratch_layout(shape, scratch);
        let same = |a: &Buffer<f32>| a.raw().handle() == scratch.raw().handle();
        assert!(
            !same(images.image) && !same(images.target),
            "the loss scratch \"{}\" must not alias the image or the target",
            scratch.name()
        );
        layout
    }

    fn params(shape: ImageShape, layout: &ScratchLayout) -> LossTileParams {
        LossTileParams {
            height: as_u32(shape.height, "height"),
            width: as_u32(shape.width, "width"),
            tiles_x: as_u32(shape.width.div_ceil(LOSS_TILE), "tiles across"),
            tiles_y: as_u32(shape.height.div_ceil(LOSS_TILE), "tiles down"),
            tiles: as_u32(layout.tiles, "tiles"),
            ..LossTileParams::default()
        }
    }

    /// The bindings the forward tiles and their adjoint share (the images and the partial
    /// maps), then `last`: the forward's per-tile sums or the adjoint's gradient.
    fn tile_binds<'a>(
        images: &LossImages<'a>,
        scratch: &'a Buffer<f32>,
        layout: &ScratchLayout,
        last: Bind<'a>,
    ) -> [Bind<'a>; 6] {
        let map = |k: usize| scratch.range(layout.maps[k], layout.n);
        [
            bind("Image", images.image.range(0, layout.n)),
            bind("Target", images.target.range(0, layout.n)),
            bind("DMu", map(0)),
            bind("DVar", map(1)),
            bind("DDiff", map(2)),
            last,
        ]
    }

    /// Records the forward pass: the loss values into `values[0..4]` (`[loss, l1, ssim, mse]`)
    /// and, in `scratch`, what [`PhotometricLoss::record_backward`] needs. Equals
    /// [`PhotometricLoss::record_tiles`] then [`PhotometricLoss::record_reduce`].
    pub fn record(&self, rec: &mut Recorder, pass: LossPass<'_>, values: &Buffer<f32>) {
        let LossPass { images, weights, scratch } = pass;
        assert!(
            ![images.image, images.target].iter().any(|b| b.raw().handle() == values.raw().handle()),
            "the loss values \"{}\" must not alias the image or the target",
            values.name()
        );
        self.record_tiles(rec, images, scratch);
        self.record_reduce(rec, images.shape, weights, scratch, values);
    }

    /// Records the forward tiles alone: the SSIM partial maps and per-tile sums in `scratch`.
    /// Enough for the adjoint; an iteration that does not log its loss can skip the reduction.
    pub fn record_tiles(&self, rec: &mut Recorder, images: LossImages<'_>, scratch: &Buffer<f32>) {
        let layout = self.check(&images, scratch);
        let partials = bind("Partials", scratch.range(layout.partials, PARTIAL_FLOATS * layout.tiles));
        let binds = Self::tile_binds(&images, scratch, &layout, partials);
        rec.dispatch(&self.tiles, &binds, &Self::params(images.shape, &layout), as_u32(layout.tiles, "tiles"));
    }

    /// Records the reduction of the per-tile sums that [`PhotometricLoss::record_tiles`] left
    /// in `scratch` into `values[0..4]`.
    pub fn record_reduce(
        &self,
        rec: &mut Recorder,
        shape: ImageShape,
        weights: LossWeights,
        scratch: &Buffer<f32>,
        values: &Buffer<f32>,
    ) {
        let layout = self.scratch_layout(shape, scratch);
        assert!(
            values.len() >= LOSS_VALUES,
            "loss values \"{}\" holds {} floats; it needs {LOSS_VALUES}",
            values.name(),
            values.len()
        );
        assert!(
            values.raw().handle() != scratch.raw().handle(),
            "the loss values \"{}\" must not alias the loss scratch",
            values.name()
        );
        let partials = scratch.range(layout.partials, PARTIAL_FLOATS * layout.tiles);
        let reduce = LossReduceParams {
            tiles: as_u32(layout.tiles, "tiles"),
            count: as_u32(layout.n, "pixels"),
            l1_weight: weights.l1,
            ssim_weight: weights.ssim,
        };
        rec.dispatch(
            &self.reduce,
            &[bind("Partials", partials), bind("Values", values.range(0, LOSS_VALUES))],
            &reduce,
            1,
        );
    }

    /// Records the adjoint `grad (=|+=) scale · dL/d image`. `scratch` must hold what
    /// [`PhotometricLoss::record`] wrote for the same images earlier in this or a previous
    /// submission.
    pub fn record_backward(&self, rec: &mut Recorder, pass: LossPass<'_>, out: GradOutput<'_>) {
        let LossPass { images, weights, scratch } = pass;
        let layout = self.check(&images, scratch);
        let grad = out.grad;
        assert!(
            grad.len() >= layout.n,
            "gradient \"{}\" holds {} floats; {:?} needs {}",
            grad.name(),
            grad.len(),
            images.shape,
            layout.n
        );
        assert!(
            ![images.image, images.target, scratch].iter().any(|b| b.raw().handle() == grad.raw().handle()),
            "the loss gradient \"{}\" must not alias the image, the target or the scratch",
            grad.name()
        );
        let n = layout.n as f64;
        let scale = f64::from(out.scale);
        let params = LossTileParams {
            flags: if out.mode == GradMode::Accumulate { PHOTOMETRIC_FLAG_ACCUMULATE } else { 0 },
            l1_scale: (scale * f64::from(weights.l1) / n) as f32,
            // L contains λ_SSIM·(1 − mean S): each pixel's S enters with −λ_SSIM/n.
            ssim_scale: (-scale * f64::from(weights.ssim) / n) as f32,
            ..Self::params(images.shape, &layout)
        };
        let binds = Self::tile_binds(&images, scratch, &layout, bind("Grad", grad.range(0, layout.n)));
        rec.dispatch(&self.tiles_backward, &binds, &params, as_u32(layout.tiles, "tiles"));
    }

    /// [`PhotometricLoss::record`] then [`PhotometricLoss::record_backward`].
    pub fn record_loss_and_grad(
        &self,
        rec: &mut Recorder,
        pass: LossPass<'_>,
        values: &Buffer<f32>,
        out: GradOutput<'_>,
    ) {
        self.record(rec, pass, values);
        self.record_backward(rec, pass, out);
    }
}

/// CPU reference (float64) of the loss values.
pub fn photometric_cpu(image: &[f64], target: &[f64], shape: ImageShape, weights: LossWeights) -> LossValues<f64> {
    let l1 = l1_cpu(image, target);
    let ssim = ssim_cpu(image, target, shape);
    LossValues {
        loss: f64::from(weights.l1) * l1 + f64::from(weights.ssim) * (1.0 - ssim),
        l1,
        ssim,
        mse: mse_cpu(image, target),
    }
}

/// CPU reference (float64) of `dL/d image`, planar `[C][H][W]`.
pub fn photometric_backward_cpu(image: &[f64], target: &[f64], shape: ImageShape, weights: LossWeights) -> Vec<f64> {
    let d_l1 = l1_backward_cpu(image, target);
    let d_ssim = ssim_backward_cpu(image, target, shape);
    d_l1.iter().zip(&d_ssim).map(|(a, b)| f64::from(weights.l1) * a - f64::from(weights.ssim) * b).collect()
}
