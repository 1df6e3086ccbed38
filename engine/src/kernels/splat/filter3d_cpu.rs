//! Float64 CPU reference of the 3D smoothing filter ([`super::filter3d`]) and its adjoint,
//! written as plainly as the contract reads.

use super::filter3d::FILTER3D_MARGIN;
use super::ProjectCamera;

/// The sampling rate of a mean `p` over `cameras` (the module contract of [`super::filter3d`]).
pub fn rate_cpu(p: [f64; 3], cameras: &[ProjectCamera]) -> f64 {
    let (mut seen, mut in_front) = (0.0f64, 0.0f64);
    for c in cameras {
        let v = c.world_to_camera;
        let q = [0, 1, 2].map(|i| (0..3).map(|k| f64::from(v[i][k]) * p[k]).sum::<f64>() + f64::from(v[i][3]));
        if q[2].is_nan() || q[2] <= f64::from(c.near) {
            continue;
        }
        let (fx, fy) = (f64::from(c.fx), f64::from(c.fy));
        let rate = fx.max(fy) / q[2];
        in_front = in_front.max(rate);
        let (u, w) = (fx * q[0] / q[2] + f64::from(c.cx), f64::from(c.width));
        let (y, h) = (fy * q[1] / q[2] + f64::from(c.cy), f64::from(c.height));
        let m = f64::from(FILTER3D_MARGIN);
        if u >= -m * w && u <= (1.0 + m) * w && y >= -m * h && y <= (1.0 + m) * h {
            seen = seen.max(rate);
        }
    }
    if seen > 0.0 {
        seen
    } else {
        in_front
    }
}

fn matrix(c: &[f64; 6]) -> [[f64; 3]; 3] {
    [[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]]
}

fn det(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

fn inverse(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let d = det(m);
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    // The inverse is the transposed cofactor matrix over the determinant.
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| c(j, i) / d))
}

/// The filter's variance `s / ν²` (0 where `ν` is 0).
fn variance(rate: f64, variance_scale: f64) -> f64 {
    if rate > 0.0 {
        variance_scale / (rate * rate)
    } else {
        0.0
    }
}

/// `(filtered covariance, filtered opacity)` of one Gaussian.
pub fn filter_cpu(cov6: [f64; 6], opacity: f64, rate: f64, variance_scale: f64) -> ([f64; 6], f64) {
    let v = variance(rate, variance_scale);
    if v == 0.0 {
        return (cov6, opacity);
    }
    let filtered = [cov6[0] + v, cov6[1], cov6[2], cov6[3] + v, cov6[4], cov6[5] + v];
    let compensation = (det(&matrix(&cov6)) / det(&matrix(&filtered))).max(0.0).sqrt();
    (filtered, opacity * compensation)
}

/// Adjoint of [`filter_cpu`] at a constant rate: `(d_cov6, d_opacity)` from the filtered
/// outputs' gradients (stored-six-numbers convention).
pub fn filter_backward_cpu(
    cov6: [f64; 6],
    opacity: f64,
    rate: f64,
    variance_scale: f64,
    (d_filtered_cov6, d_filtered_opacity): ([f64; 6], f64),
) -> ([f64; 6], f64) {
    let v = variance(rate, variance_scale);
    if v == 0.0 {
        return (d_filtered_cov6, d_filtered_opacity);
    }
    let s = matrix(&cov6);
    let sf = matrix(&[cov6[0] + v, cov6[1], cov6[2], cov6[3] + v, cov6[4], cov6[5] + v]);
    let (det_s, det_f) = (det(&s), det(&sf));
    let compensation = (det_s / det_f).max(0.0).sqrt();
    let mut d = d_filtered_cov6;
    if det_s > 0.0 && det_f > 0.0 {
        // d comp = comp / 2 · tr((Σ⁻¹ − Σ'⁻¹) dΣ): each stored off-diagonal is two entries.
        let (a, b) = (inverse(&s), inverse(&sf));
        let k = 0.5 * compensation * opacity * d_filtered_opacity;
        let m = |i: usize, j: usize| k * (a[i][j] - b[i][j]);
        let extra = [m(0, 0), 2.0 * m(0, 1), 2.0 * m(0, 2), m(1, 1), 2.0 * m(1, 2), m(2, 2)];
        d.iter_mut().zip(extra).for_each(|(d, e)| *d += e);
    }
    (d, d_filtered_opacity * compensation)
}
