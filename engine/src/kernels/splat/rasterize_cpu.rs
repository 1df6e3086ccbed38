//! Float64 CPU reference of tile binning and front-to-back compositing
//! ([`super::rasterize`]) and of its adjoint, pixel by pixel, in the same (tile, depth, index)
//! order the GPU sorts into, so the two agree at tile edges.

use super::project_cpu::tile_rect;
use super::{MAX_ALPHA, MIN_ALPHA, MIN_TRANSMITTANCE, TILE_SIZE};

/// The 2D Gaussians to composite (per-Gaussian rows; `colors[g]` has `channels` values).
#[derive(Debug, Clone, Default)]
pub struct Splats2d {
    /// Pixel-space means.
    pub means2d: Vec<[f64; 2]>,
    /// Conics `(a, b, c)`.
    pub conics: Vec<[f64; 3]>,
    /// Colours, `channels` per Gaussian, row-major `[N][C]`.
    pub colors: Vec<f64>,
    /// Opacities in `[0, 1]`.
    pub opacities: Vec<f64>,
    /// Depths (sort key; also the depth channel's value).
    pub depths: Vec<f64>,
    /// Per-axis radii; `[0, 0]` (either zero) means culled.
    pub radii: Vec<[i32; 2]>,
}

/// Image size, channel count, background and whether a depth plane is rendered.
#[derive(Debug, Clone)]
pub struct RasterSetup {
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Colour channels.
    pub channels: usize,
    /// Background colour, `channels` values.
    pub background: Vec<f64>,
    /// Also composite depth (background 0) into an accumulated-depth plane.
    pub depth: bool,
}

/// Rendered planes.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterImage {
    /// Planar `[C][H][W]`.
    pub image: Vec<f64>,
    /// `1 − T` per pixel, `[H][W]`.
    pub alpha: Vec<f64>,
    /// `Σ wᵢ zᵢ` per pixel when depth is rendered (else empty).
    pub depth: Vec<f64>,
}

/// Gradients of the 2D inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterGrad {
    /// d / d means2d.
    pub means2d: Vec<[f64; 2]>,
    /// d / d conics.
    pub conics: Vec<[f64; 3]>,
    /// d / d colours, `[N][C]`.
    pub colors: Vec<f64>,
    /// d / d opacities.
    pub opacities: Vec<f64>,
    /// d / d depths (only from the depth plane).
    pub depths: Vec<f64>,
}

fn finite_splat(s: &Splats2d, g: usize, channels: usize) -> bool {
    s.means2d[g].iter().chain(&s.conics[g]).chain(&s.colors[g * channels..(g + 1) * channels]).all(|v| v.is_finite())
        && s.opacities[g].is_finite()
        && s.depths[g].is_finite()
}

/// Per tile, the Gaussians binned to it in compositing order: depth (as float32, the GPU's
/// key), ties by index.
pub fn tile_lists(splats: &Splats2d, width: u32, height: u32) -> Vec<Vec<usize>> {
    let tiles_x = width.div_ceil(TILE_SIZE);
    let tiles_y = height.div_ceil(TILE_SIZE);
    let mut lists = vec![Vec::new(); (tiles_x * tiles_y) as usize];
    for (g, radius) in splats.radii.iter().enumerate() {
        if radius[0] <= 0 || radius[1] <= 0 {
            continue;
        }
        let (x0, x1, y0, y1) = tile_rect(splats.means2d[g], *radius, tiles_x, tiles_y);
        for ty in y0..y1 {
            for tx in x0..x1 {
                lists[(ty * tiles_x + tx) as usize].push(g);
            }
        }
    }
    for list in &mut lists {
        // Stable, so equal depths keep index order.
        list.sort_by(|&a, &b| (splats.depths[a] as f32).total_cmp(&(splats.depths[b] as f32)));
    }
    lists
}

/// One Gaussian at one pixel: `(alpha, sigma, dx, dy, unclamped)` or `None` when it is
/// skipped (σ < 0, α < 1/255, or non-finite inputs).
fn evaluate(s: &Splats2d, g: usize, px: f64, py: f64, channels: usize) -> Option<(f64, f64, f64, f64, bool)> {
    if !finite_splat(s, g, channels) {
        return None;
    }
    let [mx, my] = s.means2d[g];
    let [a, b, c] = s.conics[g];
    let (dx, dy) = (mx - px, my - py);
    let sigma = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy;
    let raw = s.opacities[g] * (-sigma).exp();
    let alpha = raw.min(MAX_ALPHA);
    if sigma < 0.0 || alpha < MIN_ALPHA {
        return None;
    }
    Some((alpha, sigma, dx, dy, raw <= MAX_ALPHA))
}

fn pixel_lists(lists: &[Vec<usize>], width: u32, x: u32, y: u32) -> &[usize] {
    &lists[((y / TILE_SIZE) * width.div_ceil(TILE_SIZE) + x / TILE_SIZE) as usize]
}

/// Value of channel `k` of Gaussian `g` (the depth channel is `k == channels`).
fn channel_value(s: &Splats2d, g: usize, k: usize, channels: usize) -> f64 {
    if k == channels {
        s.depths[g]
    } else {
        s.colors[g * channels + k]
    }
}

/// Composites every pixel front to back.
pub fn rasterize_cpu(splats: &Splats2d, setup: &RasterSetup) -> RasterImage {
    composite_pixels(splats, setup, None)
}

/// [`rasterize_cpu`] behind a host's surface: `host_view_depth [H][W]` (view depth per pixel,
/// [`super::host_depth`]); a Gaussian whose depth exceeds it at a pixel is skipped there (a NaN
/// hides nothing).
pub fn rasterize_occluded_cpu(splats: &Splats2d, setup: &RasterSetup, host_view_depth: &[f64]) -> RasterImage {
    assert_eq!(host_view_depth.len(), (setup.width * setup.height) as usize, "one host depth per pixel");
    composite_pixels(splats, setup, Some(host_view_depth))
}

fn composite_pixels(splats: &Splats2d, setup: &RasterSetup, host_view_depth: Option<&[f64]>) -> RasterImage {
    let (w, h, ch) = (setup.width, setup.height, setup.channels);
    let lists = tile_lists(splats, w, h);
    let planes = ch + usize::from(setup.depth);
    let pixels = (w * h) as usize;
    let mut out = vec![0.0; planes * pixels];
    let mut alpha_out = vec![0.0; pixels];
    for y in 0..h {
        for x in 0..w {
            let (px, py) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            let mut t = 1.0;
            let mut acc = vec![0.0; planes];
            let limit = host_view_depth.map_or(f64::INFINITY, |d| d[(y * w + x) as usize]);
            for &g in pixel_lists(&lists, w, x, y) {
                // Depths as the GPU holds them (float32), so the test agrees at the surface.
                if f64::from(splats.depths[g] as f32) > limit {
                    continue;
                }
                let Some((alpha, ..)) = evaluate(splats, g, px, py, ch) else { continue };
                let t_next = t * (1.0 - alpha);
                if t_next <= MIN_TRANSMITTANCE {
                    break;
                }
                for (k, a) in acc.iter_mut().enumerate() {
                    *a += alpha * t * channel_value(splats, g, k, ch);
                }
                t = t_next;
            }
            let p = (y * w + x) as usize;
            for k in 0..planes {
                let bg = if k < ch { setup.background[k] } else { 0.0 };
                out[k * pixels + p] = acc[k] + t * bg;
            }
            alpha_out[p] = 1.0 - t;
        }
    }
    let depth = if setup.depth { out.split_off(ch * pixels) } else { Vec::new() };
    RasterImage { image: out, alpha: alpha_out, depth }
}

/// Adjoint of [`rasterize_cpu`] for upstream `d_image` (`[C][H][W]`), `d_alpha` (`[H][W]`)
/// and `d_depth` (`[H][W]`, used when depth is rendered).
pub fn rasterize_backward_cpu(
    splats: &Splats2d,
    setup: &RasterSetup,
    d_image: &[f64],
    d_alpha: &[f64],
    d_depth: &[f64],
) -> RasterGrad {
    let (w, h, ch) = (setup.width, setup.height, setup.channels);
    let n = splats.radii.len();
    let planes = ch + usize::from(setup.depth);
    let pixels = (w * h) as usize;
    let lists = tile_lists(splats, w, h);
    let mut grad = RasterGrad {
        means2d: vec![[0.0; 2]; n],
        conics: vec![[0.0; 3]; n],
        colors: vec![0.0; n * ch],
        opacities: vec![0.0; n],
        depths: vec![0.0; n],
    };
    for y in 0..h {
        for x in 0..w {
            let (px, py) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            let p = (y * w + x) as usize;
            // Forward pass for this pixel: the contributing Gaussians and T before each.
            let mut t = 1.0;
            let mut used = Vec::new();
            for &g in pixel_lists(&lists, w, x, y) {
                let Some(eval) = evaluate(splats, g, px, py, ch) else { continue };
                let t_next = t * (1.0 - eval.0);
                if t_next <= MIN_TRANSMITTANCE {
                    break;
                }
                used.push((g, t, eval));
                t = t_next;
            }
            let t_final = t;
            let upstream: Vec<f64> =
                (0..planes).map(|k| if k < ch { d_image[k * pixels + p] } else { d_depth[p] }).collect();
            let bg_term: f64 = (0..ch).map(|k| setup.background[k] * upstream[k]).sum();
            // Colour of everything behind the current Gaussian (excluding background).
            let mut behind = vec![0.0; planes];
            for &(g, t_before, (alpha, sigma, dx, dy, unclamped)) in used.iter().rev() {
                let weight = alpha * t_before;
                let mut d_alpha_g = 0.0;
                for k in 0..planes {
                    let value = channel_value(splats, g, k, ch);
                    if k < ch {
                        grad.colors[g * ch + k] += weight * upstream[k];
                    } else {
                        grad.depths[g] += weight * upstream[k];
                    }
                    // d/dα of [α T c + (1 − α) · (behind / (1 − α) stays) …]: the pixel is
                    // T_before·(α c + (1 − α)·B) with B the normalized colour behind.
                    d_alpha_g += (value * t_before - behind[k] / (1.0 - alpha)) * upstream[k];
                    behind[k] += weight * value;
                }
                // Background and alpha output both scale with T_final = Π(1 − α).
                d_alpha_g += -t_final / (1.0 - alpha) * bg_term;
                d_alpha_g += t_final / (1.0 - alpha) * d_alpha[p];
                if unclamped {
                    let vis = (-sigma).exp();
                    let d_sigma = -splats.opacities[g] * vis * d_alpha_g;
                    let [a, b, c] = splats.conics[g];
                    grad.conics[g][0] += 0.5 * d_sigma * dx * dx;
                    grad.conics[g][1] += d_sigma * dx * dy;
                    grad.conics[g][2] += 0.5 * d_sigma * dy * dy;
                    grad.means2d[g][0] += d_sigma * (a * dx + b * dy);
                    grad.means2d[g][1] += d_sigma * (b * dx + c * dy);
                    grad.opacities[g] += vis * d_alpha_g;
                }
            }
        }
    }
    grad
}
