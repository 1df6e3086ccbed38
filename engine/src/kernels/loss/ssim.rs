//! SSIM exactly as 3DGS `ssim()` (CPU reference, float64), and its adjoint to the image.
//!
//! - Images planar `[C][H][W]`; each channel is its own plane (a depthwise convolution).
//! - Window: `g[k] = exp(−(k − 5)²/(2·1.5²))`, `k = 0..11`, normalized to sum 1; the 2-D window
//!   is `g gᵀ`, so every blur is separable. Zero padding of 5 ("same" size): window taps that
//!   fall outside the image read zeros and the window is not renormalized.
//! - Per pixel, with `μ = G∗x`, `σ² = G∗x² − μ²`, `σ_xt = G∗(x t) − μ_x μ_t`:
//!   `S = (2 μ_x μ_t + C1)(2 σ_xt + C2) / ((μ_x² + μ_t² + C1)(σ_x² + σ_t² + C2))`,
//!   `C1 = 0.01²`, `C2 = 0.03²`; `ssim = mean(S)` over channels and pixels.
//! - Adjoint: `S` depends on the image through the three maps `G∗x`, `G∗x²`, `G∗(x t)`. With
//!   `a = ∂S/∂(G∗x)`, `b = ∂S/∂(G∗x²)`, `c = ∂S/∂(G∗(x t))` per pixel, and the window symmetric
//!   (so it is its own transpose, zero padding included),
//!   `d ssim / d x = (G∗a + 2x·(G∗b) + t·(G∗c))/n`.

use super::ImageShape;

/// Window taps.
pub const WINDOW_TAPS: usize = 11;
/// Window standard deviation in pixels.
pub const WINDOW_SIGMA: f64 = 1.5;
/// `(0.01·L)²` with dynamic range `L = 1`.
pub const C1: f64 = 0.01 * 0.01;
/// `(0.03·L)²`.
pub const C2: f64 = 0.03 * 0.03;

const HALF: i64 = (WINDOW_TAPS / 2) as i64;

/// The normalized 1-D window.
pub fn gaussian_window() -> [f64; WINDOW_TAPS] {
    let mut g = [0.0; WINDOW_TAPS];
    for (k, v) in g.iter_mut().enumerate() {
        let d = k as f64 - HALF as f64;
        *v = (-(d * d) / (2.0 * WINDOW_SIGMA * WINDOW_SIGMA)).exp();
    }
    let sum: f64 = g.iter().sum();
    g.map(|v| v / sum)
}

/// Separable zero-padded blur of one `h × w` plane.
pub fn blur_plane(plane: &[f64], h: usize, w: usize) -> Vec<f64> {
    assert_eq!(plane.len(), h * w, "plane length and size disagree");
    let g = gaussian_window();
    blur_axis(&blur_axis(plane, h, w, true, g), h, w, false, g)
}

/// One zero-padded pass of the window `g` over an `h × w` plane, along x (`along_x`) or y.
fn blur_axis(src: &[f64], h: usize, w: usize, along_x: bool, g: [f64; WINDOW_TAPS]) -> Vec<f64> {
    let (len, step) = if along_x { (w, 1) } else { (h, w) };
    let mut out = vec![0.0; h * w];
    for y in 0..h {
        for x in 0..w {
            let (at, base) = if along_x { (x, y * w) } else { (y, x) };
            out[y * w + x] = (0..WINDOW_TAPS as i64)
                .map(|k| at as i64 + k - HALF)
                .zip(g)
                .filter(|&(s, _)| s >= 0 && s < len as i64)
                .map(|(s, gk)| gk * src[base + s as usize * step])
                .sum();
        }
    }
    out
}

/// Per pixel of one plane: `S` and the partials `(a, b, c)` of the module docs.
fn plane_terms(x: &[f64], t: &[f64], h: usize, w: usize) -> (Vec<f64>, [Vec<f64>; 3]) {
    let product = |f: &dyn Fn(usize) -> f64| blur_plane(&(0..h * w).map(f).collect::<Vec<_>>(), h, w);
    let mx = blur_plane(x, h, w);
    let mt = blur_plane(t, h, w);
    let xx = product(&|i| x[i] * x[i]);
    let tt = product(&|i| t[i] * t[i]);
    let xt = product(&|i| x[i] * t[i]);
    let mut s = vec![0.0; h * w];
    let mut partials = [vec![0.0; h * w], vec![0.0; h * w], vec![0.0; h * w]];
    for i in 0..h * w {
        let (vx, vt, cov) = (xx[i] - mx[i] * mx[i], tt[i] - mt[i] * mt[i], xt[i] - mx[i] * mt[i]);
        let a1 = 2.0 * mx[i] * mt[i] + C1;
        let a2 = 2.0 * cov + C2;
        let b1 = mx[i] * mx[i] + mt[i] * mt[i] + C1;
        let b2 = vx + vt + C2;
        s[i] = a1 * a2 / (b1 * b2);
        // ∂S/∂μ_x directly, plus through σ_x² (∂/∂μ_x = −2μ_x) and σ_xt (∂/∂μ_x = −μ_t).
        let ds_dvar = -s[i] / b2;
        let ds_dcov = 2.0 * a1 / (b1 * b2);
        let ds_dmu = 2.0 * mt[i] * a2 / (b1 * b2) - 2.0 * mx[i] * s[i] / b1;
        partials[0][i] = ds_dmu - 2.0 * mx[i] * ds_dvar - mt[i] * ds_dcov;
        partials[1][i] = ds_dvar;
        partials[2][i] = ds_dcov;
    }
    (s, partials)
}

fn planes<'a>(image: &'a [f64], target: &'a [f64], shape: ImageShape) -> impl Iterator<Item = (&'a [f64], &'a [f64])> {
    assert_eq!(image.len(), shape.len(), "image length and shape disagree");
    assert_eq!(target.len(), shape.len(), "target length and shape disagree");
    shape.assert_valid();
    let plane = shape.height * shape.width;
    image.chunks_exact(plane).zip(target.chunks_exact(plane))
}

/// Per-pixel SSIM map `[C][H][W]`.
pub fn ssim_map_cpu(image: &[f64], target: &[f64], shape: ImageShape) -> Vec<f64> {
    planes(image, target, shape).flat_map(|(x, t)| plane_terms(x, t, shape.height, shape.width).0).collect()
}

/// Mean SSIM.
pub fn ssim_cpu(image: &[f64], target: &[f64], shape: ImageShape) -> f64 {
    ssim_map_cpu(image, target, shape).iter().sum::<f64>() / shape.len() as f64
}

/// `d ssim / d image`, planar `[C][H][W]`.
pub fn ssim_backward_cpu(image: &[f64], target: &[f64], shape: ImageShape) -> Vec<f64> {
    let (h, w) = (shape.height, shape.width);
    let n = shape.len() as f64;
    planes(image, target, shape)
        .flat_map(|(x, t)| {
            let (_, [a, b, c]) = plane_terms(x, t, h, w);
            let (ga, gb, gc) = (blur_plane(&a, h, w), blur_plane(&b, h, w), blur_plane(&c, h, w));
            (0..h * w).map(move |i| (ga[i] + 2.0 * x[i] * gb[i] + t[i] * gc[i]) / n).collect::<Vec<_>>()
        })
        .collect()
}
