//! Float64 CPU reference of the EWA projection ([`super::project`]) and its adjoint, written
//! as plainly as the contract reads so the GPU kernel and the reference vectors can both be
//! checked against it. Both modes of [`super::project::ProjectMode`] in one: the compensation
//! is always computed, and its upstream gradient is 0 in the classic mode.

use super::{ProjectCamera, EPS_2D, TILE_SIZE};

/// One Gaussian's projection.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Projected {
    /// Pixel-space mean.
    pub mean2d: [f64; 2],
    /// Inverse of the dilated 2D covariance, `(a, b, c)`.
    pub conic: [f64; 3],
    /// Camera-space z.
    pub depth: f64,
    /// Per-axis radius in pixels; `[0, 0]` when culled.
    pub radius: [i32; 2],
    /// Tiles the Gaussian's rectangle covers (0 when culled).
    pub tiles_touched: u32,
    /// The antialiased mode's opacity factor `sqrt(max(0, det S / det(S + ε·I)))` (0 when
    /// culled).
    pub compensation: f64,
}

impl Projected {
    /// Whether the Gaussian survived culling.
    pub fn visible(&self) -> bool {
        self.radius[0] > 0 && self.radius[1] > 0
    }
}

/// Upstream gradients of one Gaussian's projection outputs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProjectedGrad {
    /// d loss / d mean2d.
    pub mean2d: [f64; 2],
    /// d loss / d conic `(a, b, c)`.
    pub conic: [f64; 3],
    /// d loss / d depth.
    pub depth: f64,
    /// d loss / d compensation (0: the classic mode, which has none).
    pub compensation: f64,
}

type Mat3 = [[f64; 3]; 3];

fn cov_matrix(c: &[f64; 6]) -> Mat3 {
    [[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]]
}

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn transpose(a: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in a.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            out[j][i] = *v;
        }
    }
    out
}

struct Camera64 {
    rotation: Mat3,
    translation: [f64; 3],
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: f64,
    height: f64,
}

impl Camera64 {
    fn new(camera: &ProjectCamera) -> Self {
        let v = camera.world_to_camera;
        let rotation = [0, 1, 2].map(|i| [0, 1, 2].map(|j| f64::from(v[i][j])));
        Self {
            rotation,
            translation: [0, 1, 2].map(|i| f64::from(v[i][3])),
            fx: f64::from(camera.fx),
            fy: f64::from(camera.fy),
            cx: f64::from(camera.cx),
            cy: f64::from(camera.cy),
            width: f64::from(camera.width),
            height: f64::from(camera.height),
        }
    }

    /// `x/z` limits of the Jacobian clamp, `(negative, positive)` per axis.
    fn limits(&self) -> ([f64; 2], [f64; 2]) {
        let tan_x = 0.5 * self.width / self.fx;
        let tan_y = 0.5 * self.height / self.fy;
        (
            [self.cx / self.fx + 0.3 * tan_x, (self.width - self.cx) / self.fx + 0.3 * tan_x],
            [self.cy / self.fy + 0.3 * tan_y, (self.height - self.cy) / self.fy + 0.3 * tan_y],
        )
    }
}

/// Everything the forward computes that the adjoint reuses.
struct Forward {
    mean_c: [f64; 3],
    cov_c: Mat3,
    /// Clamped `x`, `y` used by the Jacobian, and whether each was clamped.
    t_clamped: [f64; 2],
    clamped: [bool; 2],
    jacobian: [[f64; 3]; 2],
    /// Dilated 2D covariance `(a, b, c)`.
    cov2d: [f64; 3],
}

fn forward(mean: &[f64; 3], cov6: &[f64; 6], cam: &Camera64, eps2d: f64) -> Forward {
    let r = &cam.rotation;
    let mean_c = [0, 1, 2].map(|i| (0..3).map(|k| r[i][k] * mean[k]).sum::<f64>() + cam.translation[i]);
    let cov_c = mat_mul(&mat_mul(r, &cov_matrix(cov6)), &transpose(r));
    let z = mean_c[2];
    let (lim_x, lim_y) = cam.limits();
    let clamp = |t: f64, lim: [f64; 2]| {
        let ratio = t / z;
        if ratio < -lim[0] {
            (-lim[0] * z, true)
        } else if ratio > lim[1] {
            (lim[1] * z, true)
        } else {
            (t, false)
        }
    };
    let (tx, cx) = clamp(mean_c[0], lim_x);
    let (ty, cy) = clamp(mean_c[1], lim_y);
    let jacobian = [[cam.fx / z, 0.0, -cam.fx * tx / (z * z)], [0.0, cam.fy / z, -cam.fy * ty / (z * z)]];
    let mut cov2 = [[0.0; 2]; 2];
    for (i, row) in cov2.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| (0..3).map(|l| jacobian[i][k] * cov_c[k][l] * jacobian[j][l]).sum::<f64>()).sum();
        }
    }
    Forward {
        mean_c,
        cov_c,
        t_clamped: [tx, ty],
        clamped: [cx, cy],
        jacobian,
        cov2d: [cov2[0][0] + eps2d, cov2[0][1], cov2[1][1] + eps2d],
    }
}

/// Tiles covered by a rectangle `[floor((m − r)/16), ceil((m + r)/16))` per axis, clamped to
/// the grid: `(x0, x1, y0, y1)`.
pub fn tile_rect(mean2d: [f64; 2], radius: [i32; 2], tiles_x: u32, tiles_y: u32) -> (u32, u32, u32, u32) {
    let tile = f64::from(TILE_SIZE);
    let axis = |m: f64, r: i32, tiles: u32| {
        let lo = ((m - f64::from(r)) / tile).floor().clamp(0.0, f64::from(tiles));
        let hi = ((m + f64::from(r)) / tile).ceil().clamp(0.0, f64::from(tiles));
        // Both are small non-negative integers after the clamp.
        (lo as u32, hi as u32)
    };
    let (x0, x1) = axis(mean2d[0], radius[0], tiles_x);
    let (y0, y1) = axis(mean2d[1], radius[1], tiles_y);
    (x0, x1, y0, y1)
}

/// Projects one Gaussian (mean, covariance `(xx, xy, xz, yy, yz, zz)`) through `camera`.
pub fn project_cpu(mean: [f64; 3], cov6: [f64; 6], camera: &ProjectCamera) -> Projected {
    project_cpu_eps(mean, cov6, camera, f64::from(EPS_2D))
}

/// [`project_cpu`] with the dilation `Σ2D + eps2d·I`.
pub fn project_cpu_eps(mean: [f64; 3], cov6: [f64; 6], camera: &ProjectCamera, eps2d: f64) -> Projected {
    let cam = Camera64::new(camera);
    let culled = Projected::default();
    if !mean.iter().chain(cov6.iter()).all(|v| v.is_finite()) {
        return culled;
    }
    let f = forward(&mean, &cov6, &cam, eps2d);
    let z = f.mean_c[2];
    if z.is_nan() || z <= f64::from(camera.near) || z >= f64::from(camera.far) {
        return culled;
    }
    let [a, b, c] = f.cov2d;
    let det = a * c - b * b;
    // Also refuses a NaN determinant.
    if det.is_nan() || det <= 0.0 || !f.cov2d.iter().all(|v| v.is_finite()) {
        return culled;
    }
    let conic = [c / det, -b / det, a / det];
    let mean2d = [cam.fx * f.mean_c[0] / z + cam.cx, cam.fy * f.mean_c[1] / z + cam.cy];
    let radius_f = [(3.33 * a.sqrt()).ceil(), (3.33 * c.sqrt()).ceil()];
    let inside = mean2d[0] + radius_f[0] > 0.0
        && mean2d[0] - radius_f[0] < cam.width
        && mean2d[1] + radius_f[1] > 0.0
        && mean2d[1] - radius_f[1] < cam.height;
    if !inside || !mean2d.iter().all(|v| v.is_finite()) || radius_f.iter().any(|r| !(1.0..1e9).contains(r)) {
        return culled;
    }
    // Finite, in [1, 1e9): exact as i32.
    let radius = radius_f.map(|r| r as i32);
    let (tiles_x, tiles_y) = camera.tiles();
    let (x0, x1, y0, y1) = tile_rect(mean2d, radius, tiles_x, tiles_y);
    let [s_a, s_b, s_c] = undilated(f.cov2d, eps2d);
    let compensation = ((s_a * s_c - s_b * s_b) / det).max(0.0).sqrt();
    Projected { mean2d, conic, depth: z, radius, tiles_touched: (x1 - x0) * (y1 - y0), compensation }
}

/// The 2D covariance `S` before the dilation `+ ε·I`.
fn undilated([a, b, c]: [f64; 3], eps2d: f64) -> [f64; 3] {
    [a - eps2d, b, c - eps2d]
}

/// Adjoint of [`project_cpu`]: `(d_mean, d_cov6)`, zero for a culled Gaussian. `d_cov6`
/// follows the stored-six-numbers convention (an off-diagonal's gradient counts both of its
/// matrix entries).
pub fn project_backward_cpu(
    mean: [f64; 3],
    cov6: [f64; 6],
    camera: &ProjectCamera,
    grad: &ProjectedGrad,
) -> ([f64; 3], [f64; 6]) {
    project_backward_cpu_eps(mean, cov6, camera, grad, f64::from(EPS_2D))
}

/// [`project_backward_cpu`] with the dilation `Σ2D + eps2d·I`.
pub fn project_backward_cpu_eps(
    mean: [f64; 3],
    cov6: [f64; 6],
    camera: &ProjectCamera,
    grad: &ProjectedGrad,
    eps2d: f64,
) -> ([f64; 3], [f64; 6]) {
    if !project_cpu_eps(mean, cov6, camera, eps2d).visible() {
        return ([0.0; 3], [0.0; 6]);
    }
    let cam = Camera64::new(camera);
    let f = forward(&mean, &cov6, &cam, eps2d);
    let [x, y, z] = f.mean_c;
    let [a, b, c] = f.cov2d;
    let det = a * c - b * b;
    // conic = inverse(cov2d); d cov2d = −inv · d inv · inv, with d inv symmetric (the
    // conic's b is both off-diagonal entries, so each gets half of its gradient).
    let inv = [[c / det, -b / det], [-b / det, a / det]];
    let g_inv = [[grad.conic[0], 0.5 * grad.conic[1]], [0.5 * grad.conic[1], grad.conic[2]]];
    let mut g_cov2 = [[0.0; 2]; 2];
    for (i, row) in g_cov2.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = -(0..2).map(|k| (0..2).map(|l| inv[i][k] * g_inv[k][l] * inv[l][j]).sum::<f64>()).sum::<f64>();
        }
    }
    // compensation = sqrt(det S / det(S + εI)), with log-derivative ½ tr((S⁻¹ − (S + εI)⁻¹) dS);
    // zero where max(0, ·) clamps (det S ≤ 0).
    let [s_a, s_b, s_c] = undilated(f.cov2d, eps2d);
    let det_s = s_a * s_c - s_b * s_b;
    if det_s > 0.0 && grad.compensation != 0.0 {
        let scale = 0.5 * (det_s / det).sqrt() * grad.compensation;
        let inv_s = [[s_c / det_s, -s_b / det_s], [-s_b / det_s, s_a / det_s]];
        for (i, row) in g_cov2.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += scale * (inv_s[i][j] - inv[i][j]);
            }
        }
    }
    // cov2 = J Σc Jᵀ: dΣc = Jᵀ dcov2 J, dJ = 2 dcov2 J Σc (dcov2 and Σc symmetric).
    let jm = &f.jacobian;
    let mut g_cov_c = [[0.0; 3]; 3];
    for (k, row) in g_cov_c.iter_mut().enumerate() {
        for (l, v) in row.iter_mut().enumerate() {
            *v = (0..2).map(|i| (0..2).map(|j| jm[i][k] * g_cov2[i][j] * jm[j][l]).sum::<f64>()).sum();
        }
    }
    let mut g_j = [[0.0; 3]; 2];
    for (i, row) in g_j.iter_mut().enumerate() {
        for (k, v) in row.iter_mut().enumerate() {
            *v =
                2.0 * (0..2).map(|j| (0..3).map(|l| g_cov2[i][j] * jm[j][l] * f.cov_c[l][k]).sum::<f64>()).sum::<f64>();
        }
    }
    let (fx, fy) = (cam.fx, cam.fy);
    let [tx, ty] = f.t_clamped;
    let z2 = z * z;
    let z3 = z2 * z;
    // J = [[fx/z, 0, −fx·tx/z²], [0, fy/z, −fy·ty/z²]]; tx = x unless clamped, then lim·z.
    let g_tx = -fx / z2 * g_j[0][2];
    let g_ty = -fy / z2 * g_j[1][2];
    let mut g_mean_c = [0.0; 3];
    g_mean_c[2] +=
        -fx / z2 * g_j[0][0] - fy / z2 * g_j[1][1] + 2.0 * fx * tx / z3 * g_j[0][2] + 2.0 * fy * ty / z3 * g_j[1][2];
    if f.clamped[0] {
        g_mean_c[2] += g_tx * tx / z;
    } else {
        g_mean_c[0] += g_tx;
    }
    if f.clamped[1] {
        g_mean_c[2] += g_ty * ty / z;
    } else {
        g_mean_c[1] += g_ty;
    }
    // mean2d = (fx x/z + cx, fy y/z + cy); depth = z.
    g_mean_c[0] += fx / z * grad.mean2d[0];
    g_mean_c[1] += fy / z * grad.mean2d[1];
    g_mean_c[2] += -fx * x / z2 * grad.mean2d[0] - fy * y / z2 * grad.mean2d[1] + grad.depth;
    let r = &cam.rotation;
    let d_mean = [0, 1, 2].map(|k| (0..3).map(|i| r[i][k] * g_mean_c[i]).sum::<f64>());
    // Σc = R Σ Rᵀ: dΣ = Rᵀ dΣc R.
    let g_cov = mat_mul(&mat_mul(&transpose(r), &g_cov_c), r);
    let d_cov6 = [
        g_cov[0][0],
        g_cov[0][1] + g_cov[1][0],
        g_cov[0][2] + g_cov[2][0],
        g_cov[1][1],
        g_cov[1][2] + g_cov[2][1],
        g_cov[2][2],
    ];
    (d_mean, d_cov6)
}
