//! Differentiable 3D Gaussian splatting (DESIGN §5 step 5, §6): EWA projection, tile binning
//! with a stable sort, front-to-back rasterization, and the adjoints of all three.
//!
//! Data flow of one render ([`render::Splatter`] records it all):
//! 1. [`project::Project`]: means planar `[3][N]`, covariances planar `[6][N]` (the sample
//!    payload's layout, used in place) → per Gaussian `means2d [N][2]`, `conics [N][3]`,
//!    `depths [N]`, `radii [N][2]` (i32, `(0, 0)` = culled).
//! 2. [`bin::TileBinning`]: stable depth sort of the N Gaussians, exclusive scan of their tile
//!    counts in that order, emission of `(tile, Gaussian)` pairs in depth order, a stable sort
//!    by tile alone (so each tile's list is in depth order, ties by index), and per-tile
//!    ranges. Counts stay on the GPU; intersections past the capacity are dropped — always
//!    the farthest ones, since emission follows depth — and the total is reported so the
//!    caller can grow the capacity before the next iteration.
//! 3. [`rasterize::Rasterize`]: per 16×16 tile, front to back, `C` colour planes (plus an
//!    optional accumulated-depth plane), alpha, and what the adjoint needs (final
//!    transmittance, last contributor per pixel).
//!
//! Per-Gaussian outputs of the projection are interleaved (`[N][k]`) because the rasterizer
//! gathers them by sorted index; attributes coming from the texel pipeline (colours,
//! opacities) are planar (`[C][N]`). Images are planar `[C][H][W]`.
//!
//! Conventions (DESIGN §6, pinned by `tests/reference/{projection,rasterize}.safetensors`):
//! OpenCV camera axes, pixel `(i, j)` centred at `(j + 0.5, i + 0.5)`; the Jacobian's `x/z`
//! clamp at `±(… + 0.3·tan_fov)`; `+0.3` on the 2D covariance diagonal; cull at `z ≤ near`;
//! radius `ceil(3.33·√Σᵢᵢ)` per axis; `α = min(0.99, o·e^{−σ})`, skipped below 1/255 or for
//! `σ < 0`; a pixel stops before the Gaussian that would take `T` to `≤ 1e-4`. A Gaussian with
//! any non-finite input is culled: it never reaches the image or the gradients.

pub mod bin;
pub mod compensate;
pub mod composite;
pub mod filter3d;
pub mod filter3d_cpu;
pub mod host_depth;
pub mod pack_rgba;
pub mod project;
pub mod project_cpu;
pub mod random_box;
mod raster_buffers;
mod raster_kernels;
pub mod rasterize;
pub mod rasterize_cpu;
pub mod render;

/// Tile edge in pixels.
pub const TILE_SIZE: u32 = 16;
/// Opacity clamp of one Gaussian at one pixel.
pub const MAX_ALPHA: f64 = 0.99;
/// Contributions below this alpha are skipped.
pub const MIN_ALPHA: f64 = 1.0 / 255.0;
/// A pixel stops before the Gaussian that would take its transmittance to this or below.
pub const MIN_TRANSMITTANCE: f64 = 1e-4;
/// Dilation added to the 2D covariance's diagonal (3DGS's, gsplat's `eps2d`).
pub const EPS_2D: f32 = 0.3;
/// Mip-Splatting's 2D Mip filter: the dilation it uses instead of [`EPS_2D`] beside its 3D
/// filter (its `kernel_size`), a variance that approximates a one-pixel box filter. With the 3D
/// filter's floor of 0.2 training pixels² the smallest footprint is 0.3 px², 3DGS's dilation.
pub const EPS_2D_MIP: f32 = 0.1;

/// A pinhole camera as the projection sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectCamera {
    /// World to camera, row-major 4×4 (OpenCV axes: x right, y down, z forward).
    pub world_to_camera: [[f32; 4]; 4],
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Gaussians at `z ≤ near` are culled.
    pub near: f32,
    /// Gaussians at `z ≥ far` are culled.
    pub far: f32,
}

impl ProjectCamera {
    /// A camera with the reference's near (0.01) and far (1e10) planes.
    pub fn new(world_to_camera: [[f32; 4]; 4], fx: f32, fy: f32, cx: f32, cy: f32, width: u32, height: u32) -> Self {
        Self { world_to_camera, fx, fy, cx, cy, width, height, near: 0.01, far: 1e10 }
    }

    /// Tiles per row and per column.
    pub fn tiles(&self) -> (u32, u32) {
        (self.width.div_ceil(TILE_SIZE), self.height.div_ceil(TILE_SIZE))
    }
}

/// Tiles per row and column of a `width × height` image.
pub fn tile_grid(width: u32, height: u32) -> (u32, u32) {
    (width.div_ceil(TILE_SIZE), height.div_ceil(TILE_SIZE))
}
