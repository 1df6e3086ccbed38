//! Reference renderer: textured triangle rasterization on the CPU.
//!
//! Independent of any splatting code, so it can produce ground-truth images for the
//! synthetic dataset and check the GPU renderer's geometry conventions.
//!
//! * Input: a triangle mesh (world positions, faces, per-corner UVs), a texture, a
//!   [`Camera`] (DESIGN §6 conventions) and [`Settings`].
//! * Visibility: a z-buffer over `ssaa × ssaa` stratified samples per pixel (sample
//!   `(a, b)` of pixel `(i, j)` at `(j + (b + ½)/s, i + (a + ½)/s)`), perspective-correct
//!   interpolation, nearest surface wins (ties: the earlier face). Shared edges follow a
//!   tie-breaking rule that covers each sample exactly once. Faces with a vertex closer than
//!   `near` are skipped, not clipped (the synthetic head always sits well in front).
//! * Shading: `albedo(uv) · (ambient + diffuse · max(0, n·l))` with `n` the interpolated
//!   area-weighted vertex normal and `l` a world-space direction towards the light.
//! * Texture: bilinear, clamp to edge; texel row 0 is at `v = 1` (image convention, OBJ
//!   `v` up), texel `(r, c)` has its centre at `((c + ½)/W, 1 − (r + ½)/H)`.
//! * Output: linear RGB per pixel, the box-filtered average of its samples; uncovered
//!   samples take the background colour. Work is split into bands of rows across threads.

mod raster;

pub use crate::camera::Camera;
use glam::Vec3;

/// An RGB texture, row 0 at the top (v = 1).
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub width: usize,
    pub height: usize,
    pub texels: Vec<[f32; 3]>,
}

impl Texture {
    pub fn new(width: usize, height: usize, texels: Vec<[f32; 3]>) -> Texture {
        assert_eq!(texels.len(), width * height, "texture size mismatch");
        Texture { width, height, texels }
    }

    pub fn constant(colour: [f32; 3]) -> Texture {
        Texture::new(1, 1, vec![colour])
    }

    /// Bilinear sample at UV (v up), clamped to the edge texels.
    pub fn sample(&self, u: f32, v: f32) -> [f32; 3] {
        let x = (u * self.width as f32 - 0.5).clamp(0.0, (self.width - 1) as f32);
        let y = ((1.0 - v) * self.height as f32 - 0.5).clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (tx, ty) = (x - x0 as f32, y - y0 as f32);
        let t = |xx: usize, yy: usize| self.texels[yy * self.width + xx];
        let (a, b, c, d) = (t(x0, y0), t(x1, y0), t(x0, y1), t(x1, y1));
        let mut out = [0.0; 3];
        for k in 0..3 {
            let top = a[k] + (b[k] - a[k]) * tx;
            let bottom = c[k] + (d[k] - c[k]) * tx;
            out[k] = top + (bottom - top) * ty;
        }
        out
    }
}

/// A triangle mesh with per-corner UVs (`face_uvs[f][c]` indexes `uvs`).
#[derive(Clone, Copy, Debug)]
pub struct Mesh<'a> {
    pub positions: &'a [Vec3],
    pub faces: &'a [[u32; 3]],
    pub uvs: &'a [[f32; 2]],
    pub face_uvs: &'a [[u32; 3]],
}

#[derive(Clone, Debug)]
pub struct Settings {
    /// Samples per pixel along each axis (≥ 1).
    pub ssaa: u32,
    pub background: [f32; 3],
    /// World-space direction towards the light (normalized internally).
    pub light_dir: Vec3,
    pub ambient: f32,
    pub diffuse: f32,
    /// Skip faces seen from behind (valid for closed, outward-oriented meshes).
    pub cull_backfaces: bool,
    pub near: f32,
    /// Worker threads; 0 means one per available core.
    pub threads: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            ssaa: 3,
            background: [1.0, 1.0, 1.0],
            light_dir: Vec3::new(-0.35, 0.45, 0.82),
            ambient: 0.5,
            diffuse: 0.55,
            cull_backfaces: true,
            near: 0.01,
            threads: 0,
        }
    }
}

/// A linear RGB image, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<[f32; 3]>,
}

impl Image {
    pub fn at(&self, row: usize, col: usize) -> [f32; 3] {
        self.pixels[row * self.width + col]
    }

    /// 8-bit RGB, values clamped to [0, 1] and rounded (no gamma: code value = value·255).
    pub fn to_rgb8(&self) -> Vec<u8> {
        self.pixels.iter().flat_map(|p| p.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)).collect()
    }
}

/// Renders `mesh` seen by `camera` (see the module comment for the exact semantics).
pub fn render(mesh: &Mesh, texture: &Texture, camera: &Camera, settings: &Settings) -> Image {
    raster::render(mesh, texture, camera, settings)
}

/// Area-weighted vertex normals of a triangle mesh.
pub fn vertex_normals(positions: &[Vec3], faces: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; positions.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| positions[i as usize]);
        let fnorm = (b - a).cross(c - a);
        for &i in f {
            n[i as usize] += fnorm;
        }
    }
    n.into_iter().map(|v| v.normalize_or_zero()).collect()
}
