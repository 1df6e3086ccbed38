//! The template mesh ([`Template`]: topology and UV layout shared by every frame) and its
//! per-template precompute (DESIGN §5 steps 1 and 4), once per avatar on the CPU, uploaded once:
//! the UV raster (covering face + barycentrics per texel, `R × R`), the sample grid
//! (`linspace(−1, 1, G)`²) and its kept list (sampled coverage ≥ `min_coverage`), and the face
//! index buffer. Conventions are the engine's `texel::uv_raster` ones (row 0 of a texel map at
//! `v = 1`).

use engine::kernels::texel::uv_raster::{locate_points, rasterize_uv, sample_grid, SampleGrid, UvRaster, NO_FACE};
use engine::{Buffer, Context, MemoryKind};

pub use data::template::Template;

/// The fixed texel-space tables of a template, on the CPU and on the GPU.
#[derive(Debug)]
pub struct TemplateTables {
    /// The UV raster.
    pub raster: UvRaster,
    /// The kept sample points.
    pub grid: SampleGrid,
    /// Vertices per mesh.
    pub vertices: usize,
    /// `[F][3]` vertex indices.
    pub faces: Buffer<u32>,
    /// `[R²]` covering face per texel (`NO_FACE` where none).
    pub texel_faces: Buffer<u32>,
    /// `[R²][3]` barycentrics.
    pub barycentrics: Buffer<f32>,
    /// `[N][2]` kept sample points, `(x, y)` in `[−1, 1]`.
    pub points: Buffer<f32>,
    /// `[N]` the face each kept point lies in, in UV (`NO_FACE` where none is near), and
    /// `[N][3]` its barycentrics there ([`locate_points`]): the local-UV sampling ablation lifts
    /// each sample with its own face's frame.
    pub sample_faces: Buffer<u32>,
    /// See `sample_faces`.
    pub sample_barycentrics: Buffer<f32>,
    /// The sample spacing in face-frame units ([`sample_spacing_in_frame_units`]).
    pub spacing: f32,
}

/// The corner UVs of every face (`3F`), as the UV raster takes them.
pub fn corner_uvs(t: &Template) -> Vec<[f32; 2]> {
    t.face_uvs.iter().flat_map(|f| f.map(|k| t.uvs[k as usize])).collect()
}

/// Distance between neighbouring samples of a `G` grid, in the units of the face frames' first
/// two columns (a face's own edges): UV spacing `1/(G − 1)` over the median UV edge length of
/// the faces. Sizes the initial Gaussians so neighbours overlap.
pub fn sample_spacing_in_frame_units(t: &Template, g: usize) -> f32 {
    let mut edges: Vec<f32> = t
        .face_uvs
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|k| glam::Vec2::from(t.uvs[k as usize]));
            0.5 * ((b - a).length() + (c - a).length())
        })
        .filter(|e| e.is_finite() && *e > 0.0)
        .collect();
    if edges.is_empty() {
        return 1.0;
    }
    let mid = edges.len() / 2;
    let median = *edges.select_nth_unstable_by(mid, f32::total_cmp).1;
    (1.0 / (g.max(2) - 1) as f32) / median
}

/// The template's UV raster at `r` and the kept samples of the `g` grid (coverage
/// ≥ `min_coverage`), on the CPU: deterministic, so an avatar file can store the template and
/// rebuild them exactly.
pub fn uv_tables(t: &Template, r: usize, g: usize, min_coverage: f32) -> (UvRaster, SampleGrid) {
    let raster = rasterize_uv(&corner_uvs(t), r);
    let grid = sample_grid(&raster, g, min_coverage);
    (raster, grid)
}

impl TemplateTables {
    /// Rasterizes the template's UVs at `r`, keeps the samples of the `g` grid with coverage
    /// ≥ `min_coverage`, and uploads everything.
    pub fn new(ctx: &Context, t: &Template, r: usize, g: usize, min_coverage: f32) -> engine::Result<Self> {
        let (raster, grid) = uv_tables(t, r, g, min_coverage);
        Self::upload(ctx, t, raster, grid)
    }

    /// Uploads tables [`uv_tables`] already built for `t` (an avatar file rebuilds them to check
    /// itself: they are not built twice).
    pub fn upload(ctx: &Context, t: &Template, raster: UvRaster, grid: SampleGrid) -> engine::Result<Self> {
        let faces: Vec<u32> = t.faces.iter().flatten().copied().collect();
        let bary: Vec<f32> = raster.barycentric.iter().flatten().copied().collect();
        let points: Vec<f32> = grid.points.iter().flatten().copied().collect();
        let (sample_faces, sample_bary) = locate_points(&corner_uvs(t), &raster, &grid.points);
        let sample_bary: Vec<f32> = sample_bary.iter().flatten().copied().collect();
        let up_u32 = |d: &[u32], name: &str| {
            Buffer::from_slice(ctx, if d.is_empty() { &[0] } else { d }, MemoryKind::DeviceLocal, name)
        };
        let up_f32 = |d: &[f32], name: &str| {
            Buffer::from_slice(ctx, if d.is_empty() { &[0.0] } else { d }, MemoryKind::DeviceLocal, name)
        };
        Ok(Self {
            vertices: t.positions.len(),
            faces: up_u32(&faces, "template faces")?,
            texel_faces: up_u32(&raster.face, "texel faces")?,
            barycentrics: up_f32(&bary, "texel barycentrics")?,
            points: up_f32(&points, "kept sample points")?,
            // With no kept point the one placeholder face is none, so its frame is the identity.
            sample_faces: if sample_faces.is_empty() {
                Buffer::from_slice(ctx, &[NO_FACE], MemoryKind::DeviceLocal, "sample faces")?
            } else {
                up_u32(&sample_faces, "sample faces")?
            },
            sample_barycentrics: up_f32(&sample_bary, "sample barycentrics")?,
            spacing: sample_spacing_in_frame_units(t, grid.g),
            raster,
            grid,
        })
    }

    /// Texels `R²`.
    pub fn texels(&self) -> usize {
        self.raster.resolution * self.raster.resolution
    }

    /// Kept Gaussians `N`.
    pub fn gaussians(&self) -> usize {
        self.grid.points.len()
    }
}
