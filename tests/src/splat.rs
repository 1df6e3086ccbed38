//! What the rasterizer suites share about float32 2-D Gaussians as the projection leaves them
//! (means and radii interleaved `[N][2]`, conics `[N][3]`, colours planar `[C][N]`): a scene type
//! of them ([`splat_scene!`](crate::splat_scene)), their float64 copy for the CPU references, a
//! projection holding them, and the rasterizer load paths a device runs.

use engine::kernels::splat::project::Projection;
use engine::kernels::splat::rasterize_cpu::Splats2d;
use engine::{Context, LoadPath};

use crate::{f64s, Rng};

/// Defines `Scene`, float32 2-D Gaussians, in the calling suite (which depends on `engine`): a
/// macro rather than a public type here, so each suite gets its own private struct, which it may
/// extend with methods of its own.
#[macro_export]
macro_rules! splat_scene {
    () => {
        /// Float32 2D inputs, interleaved per Gaussian except colours (planar `[C][N]`).
        #[derive(Clone, Default)]
        struct Scene {
            means2d: Vec<f32>,
            conics: Vec<f32>,
            colors: Vec<f32>,
            opacities: Vec<f32>,
            depths: Vec<f32>,
            radii: Vec<i32>,
        }

        #[allow(dead_code)] // Not every suite asks for every view.
        impl Scene {
            /// Room for `n` Gaussians of three colours.
            fn with_colors_for(n: usize) -> Self {
                Self { colors: vec![0.0; 3 * n], ..Self::default() }
            }

            fn n(&self) -> usize {
                self.opacities.len()
            }

            fn footprints(&self) -> engine::kernels::splat::bin::Footprints2d<'_> {
                engine::kernels::splat::bin::Footprints2d {
                    means2d: &self.means2d,
                    conics: &self.conics,
                    opacities: &self.opacities,
                    radii: &self.radii,
                }
            }

            fn to_cpu(&self) -> engine::kernels::splat::rasterize_cpu::Splats2d {
                $crate::splat::splats2d_cpu(
                    &self.means2d,
                    &self.conics,
                    &self.colors,
                    &self.opacities,
                    &self.depths,
                    &self.radii,
                )
            }

            /// A projection's outputs holding the scene, as if the projection had written it.
            fn projection(&self, ctx: &engine::Context) -> engine::kernels::splat::project::Projection {
                $crate::splat::projection_holding(ctx, &self.means2d, &self.conics, &self.depths, &self.radii)
            }
        }
    };
}

/// The projection's 3.33σ radii of a covariance whose diagonal is `(a, c)`.
pub fn radii(a: f32, c: f32) -> [i32; 2] {
    [(3.33 * a.sqrt()).ceil() as i32, (3.33 * c.sqrt()).ceil() as i32]
}

/// Draws Gaussian `i`'s three colours into `colors` (planar `[3][N]`).
pub fn draw_colors(colors: &mut [f32], i: usize, rng: &mut Rng) {
    let n = colors.len() / 3;
    for k in 0..3 {
        colors[k * n + i] = rng.unit();
    }
}

/// The float64 copy, colours interleaved per Gaussian as the CPU reference takes them.
pub fn splats2d_cpu(
    means2d: &[f32],
    conics: &[f32],
    colors: &[f32],
    opacities: &[f32],
    depths: &[f32],
    radii: &[i32],
) -> Splats2d {
    let n = opacities.len();
    let ch = colors.len().checked_div(n).unwrap_or(3);
    Splats2d {
        means2d: means2d.chunks(2).map(|c| [c[0], c[1]].map(f64::from)).collect(),
        conics: conics.chunks(3).map(|c| [c[0], c[1], c[2]].map(f64::from)).collect(),
        colors: (0..n).flat_map(|i| (0..ch).map(move |k| (i, k))).map(|(i, k)| f64::from(colors[k * n + i])).collect(),
        opacities: f64s(opacities),
        depths: f64s(depths),
        radii: radii.chunks(2).map(|c| [c[0], c[1]]).collect(),
    }
}

/// A projection's outputs holding these Gaussians, as if the projection had written them.
pub fn projection_holding(ctx: &Context, means2d: &[f32], conics: &[f32], depths: &[f32], radii: &[i32]) -> Projection {
    let projection = Projection::new(ctx, depths.len()).unwrap();
    ctx.upload(&projection.means2d, 0, means2d).unwrap();
    ctx.upload(&projection.conics, 0, conics).unwrap();
    ctx.upload(&projection.depths, 0, depths).unwrap();
    ctx.upload(&projection.radii, 0, radii).unwrap();
    projection
}

/// The rasterizer kernels to test on this device, as (rows per invocation, loads): the staged
/// kernels a device picks (2 pixels per invocation on GPUs, 8 on CPU drivers) and the fetch
/// kernels where this device fetches (with the 8-row staged fallback).
pub fn raster_paths(ctx: &Context) -> Vec<(u32, LoadPath)> {
    let mut paths = vec![(2, LoadPath::Staged), (8, LoadPath::Staged)];
    if ctx.caps().load_path() == LoadPath::Fetch {
        paths.push((8, LoadPath::Fetch));
    }
    paths
}
