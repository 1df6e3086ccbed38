//! The procedural head's rest surface: an analytic, seeded shape evaluated at a
//! parameter `(θ, RowParam)`.
//!
//! * World frame (metres): x to the subject's left, y up, z forward (out of the face);
//!   the head centre is near the origin, the neck goes down to `Y_BOT`, the crown is at
//!   `Y_DOME + H_DOME`.
//! * `θ ∈ [-π, π]` is the angle around the vertical axis, 0 at the front (nose), ±π at the
//!   back (the UV seam). Face features are placed in "face coordinates"
//!   `X = θ·FACE_ARC` (≈ metres across the face) and `y`.
//! * A row is a horizontal ring: its height `y`, a ring scale `k` (0 at the two poles) and,
//!   for the mouth band, the band position `b ∈ [0,1]` from the upper lip (0) to the lower
//!   lip (1). Inside the mouth the band rows share one rest height (the lip line, so the
//!   closed lips touch) and fold inward into a groove; opening the jaw stretches them into
//!   the visible mouth interior. Beyond the mouth corners they spread into ordinary rows
//!   ([`Shape::row_y`]), so no face there has zero area.
//! * The surface is a stack of horizontal ellipse-like rings (half-width W, front depth F,
//!   back depth B, centre offset zc, all functions of y) displaced along the ring normal by
//!   a sum of smooth bumps: nose, eye sockets and eyeballs, brow ridge, cheekbones, lips,
//!   chin, ears, hair volume.

use super::noise::{gauss, smoothstep, Rng};
use glam::Vec3;
use std::f32::consts::{FRAC_PI_2, PI};

pub const Y_BOT: f32 = -0.20;
pub const Y_DOME: f32 = 0.055;
pub const H_DOME: f32 = 0.075;
pub const Y_MOUTH: f32 = -0.046;
pub const FACE_ARC: f32 = 0.095;
/// Half-size of the eye opening (metres, face coordinates).
pub const EYE_W: f32 = 0.0135;
pub const EYE_H: f32 = 0.0058;
pub const IRIS_R: f32 = 0.0056;
/// Depth of the closed-mouth groove and extra depth of the fully open mouth cavity.
pub const MOUTH_REST_DEPTH: f32 = 0.003;
pub const MOUTH_OPEN_DEPTH: f32 = 0.022;

/// Rings: y, half-width W, front depth F, back depth B, centre offset zc.
const RINGS: [[f32; 5]; 9] = [
    [-0.200, 0.054, 0.056, 0.056, -0.025],
    [-0.140, 0.054, 0.056, 0.056, -0.025],
    [-0.110, 0.058, 0.062, 0.060, -0.020],
    [-0.085, 0.064, 0.078, 0.070, -0.010],
    [-0.060, 0.069, 0.089, 0.082, -0.004],
    [-0.030, 0.073, 0.095, 0.092, 0.000],
    [0.000, 0.077, 0.098, 0.098, 0.000],
    [0.030, 0.078, 0.097, 0.101, 0.000],
    [0.055, 0.077, 0.093, 0.102, 0.000],
];

/// One horizontal ring of the surface (see the module comment).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowParam {
    pub y: f32,
    pub k: f32,
    pub band: Option<f32>,
    /// Weight of the jaw's "sharp" skinning across the lip line: 0 above the mouth band,
    /// `b` inside it, 1 below it.
    pub below: f32,
}

/// Seeded identity: proportions that vary from one seed to the next.
#[derive(Clone, Debug)]
pub struct Shape {
    pub width: f32,
    pub nose_h: f32,
    pub nose_w: f32,
    pub lip_full: f32,
    pub lip_w: f32,
    pub chin: f32,
    pub brow: f32,
    pub ear: f32,
    pub eye_x: f32,
    pub eye_y: f32,
}

/// Monotone-ish cubic Hermite through the ring table (C1, no overshoot at the neck).
fn ring(y: f32) -> [f32; 4] {
    let n = RINGS.len();
    let y = y.clamp(RINGS[0][0], RINGS[n - 1][0]);
    let mut i = 0;
    while i + 2 < n && y > RINGS[i + 1][0] {
        i += 1;
    }
    let (y0, y1) = (RINGS[i][0], RINGS[i + 1][0]);
    let h = y1 - y0;
    let t = (y - y0) / h;
    let slope = |j: usize, c: usize| -> f32 {
        let a = RINGS[j.saturating_sub(1)];
        let b = RINGS[(j + 1).min(n - 1)];
        (b[c] - a[c]) / (b[0] - a[0])
    };
    let mut out = [0.0; 4];
    for (c, o) in out.iter_mut().enumerate() {
        let (p0, p1) = (RINGS[i][c + 1], RINGS[i + 1][c + 1]);
        let (m0, m1) = (slope(i, c + 1) * h, slope(i + 1, c + 1) * h);
        let (t2, t3) = (t * t, t * t * t);
        *o = (2.0 * t3 - 3.0 * t2 + 1.0) * p0 + (t3 - 2.0 * t2 + t) * m0 + (-2.0 * t3 + 3.0 * t2) * p1 + (t3 - t2) * m1;
    }
    out
}

impl Shape {
    pub fn from_seed(seed: u64) -> Shape {
        let mut r = Rng::new(seed.wrapping_mul(31).wrapping_add(7));
        Shape {
            width: r.range(0.96, 1.04),
            nose_h: r.range(0.018, 0.024),
            nose_w: r.range(0.9, 1.15),
            lip_full: r.range(0.85, 1.2),
            lip_w: r.range(0.93, 1.08),
            chin: r.range(0.8, 1.2),
            brow: r.range(0.8, 1.3),
            ear: r.range(0.9, 1.1),
            eye_x: r.range(0.0305, 0.0335),
            eye_y: r.range(0.010, 0.014),
        }
    }

    /// 1 inside the mouth opening's width, 0 beyond the corners.
    pub fn mouth_mask(&self, x: f32) -> f32 {
        smoothstep(0.027 * self.lip_w, 0.019 * self.lip_w, x.abs())
    }

    /// Outward signed distance of the eye corner along the face: `ex` for the eye on the
    /// side of `x` (positive towards the ear), and `ey` from the eye centre.
    pub fn eye_local(&self, x: f32, y: f32) -> (f32, f32) {
        (x.abs() - self.eye_x, y - self.eye_y)
    }

    /// Half-height and centre-line offset of the eye opening at `ex` (0 outside it).
    pub fn eye_opening(&self, ex: f32) -> (f32, f32) {
        let q = (ex / EYE_W).abs();
        let h = if q < 1.0 { EYE_H * (1.0 - q * q).powf(0.7) } else { 0.0 };
        (h, 0.0009 * (ex / EYE_W).clamp(-1.0, 1.0))
    }

    /// Hairline height at angle θ: the forehead at the front, down to the nape at the back.
    pub fn hairline(&self, theta: f32) -> f32 {
        let a = theta.abs();
        let base = 0.066 + (-0.075 - 0.066) * smoothstep(0.55, 2.7, a);
        // Temples recede a little and sideburns reach down in front of the ears.
        base + 0.006 * gauss(a - 0.6, 0.15) - 0.035 * gauss(a - 1.42, 0.09)
    }

    pub fn hair_mask(&self, theta: f32, y: f32) -> f32 {
        smoothstep(-0.002, 0.004, y - self.hairline(theta))
    }

    fn ring_at(&self, y: f32) -> [f32; 4] {
        let [w, f, b, zc] = ring(y.min(Y_DOME));
        [w * self.width, f, b, zc]
    }

    /// Outward horizontal normal of the ring at θ.
    pub fn ring_normal(&self, theta: f32, y: f32) -> Vec3 {
        let [w, f, b, _] = self.ring_at(y);
        let (s, c) = theta.sin_cos();
        let d = if c >= 0.0 { f } else { b };
        Vec3::new(s / w, 0.0, c / d).normalize_or(Vec3::Z)
    }

    /// Radial relief (metres, along the ring normal) of the face and ears at (θ, y).
    pub fn relief(&self, theta: f32, y: f32) -> f32 {
        let x = theta * FACE_ARC;
        let ax = x.abs();
        let mut r = 0.0;
        // Brow ridge and temples.
        r += 0.004 * self.brow * gauss(y - 0.031, 0.006) * smoothstep(0.062, 0.035, ax);
        r -= 0.003 * gauss(ax - 0.075, 0.012) * gauss(y - 0.03, 0.015);
        // Eye sockets with the eyeball cap inside.
        let (ex, ey) = self.eye_local(x, y);
        r -= 0.010 * gauss(ex, 0.013) * gauss(ey, 0.010);
        let q = (ex / 0.0155).powi(2) + (ey / 0.0115).powi(2);
        if q < 1.0 {
            r += 0.0075 * (1.0 - q).powf(0.6);
        }
        // Nose: dorsum from the bridge to the tip, a drop under the tip, bulb, wings.
        let y_tip = -0.010;
        let t = ((0.032 - y) / (0.032 - y_tip)).clamp(0.0, 1.0);
        let amp = if y >= y_tip {
            self.nose_h * (0.25 + 0.75 * t) * smoothstep(0.046, 0.028, y)
        } else {
            self.nose_h * gauss(y - y_tip, 0.0062)
        };
        r += amp * gauss(x, self.nose_w * (0.0055 + 0.0040 * t));
        r += 0.003 * gauss(x, 0.0065 * self.nose_w) * gauss(y - y_tip, 0.005);
        r += 0.0055 * gauss(ax - 0.0135 * self.nose_w, 0.0045) * gauss(y + 0.019, 0.0045);
        // Cheekbones and the hollow below them.
        r += 0.006 * gauss(ax - 0.047, 0.012) * gauss(y + 0.006, 0.011);
        r -= 0.0025 * gauss(ax - 0.045, 0.010) * gauss(y + 0.045, 0.010);
        // Muzzle, lips, philtrum, the fold above the chin, chin.
        let lw = gauss(x, 0.016 * self.lip_w);
        r += 0.004 * gauss(x, 0.02) * gauss(y - (Y_MOUTH + 0.012), 0.008);
        r += 0.0050 * self.lip_full * lw * gauss(y - (Y_MOUTH + 0.0065), 0.0038);
        r += 0.0058 * self.lip_full * lw * gauss(y - (Y_MOUTH - 0.0075), 0.0045);
        r -= 0.0012 * gauss(x, 0.0028) * gauss(y - (Y_MOUTH + 0.014), 0.005);
        r -= 0.0025 * gauss(x, 0.02) * gauss(y - (Y_MOUTH - 0.018), 0.004);
        r += 0.011 * self.chin * gauss(x, 0.02) * gauss(y + 0.080, 0.012);
        r *= smoothstep(1.35, 0.95, theta.abs());
        // Ears: a rounded shelf with a hollow (concha), just behind the sides.
        let ea = (theta.abs() - (FRAC_PI_2 + 0.10)) * 0.077;
        let qe = ((ea / (0.014 * self.ear)).powi(2) + ((y - 0.004) / (0.029 * self.ear)).powi(2)).sqrt();
        r += self.ear * (0.016 * smoothstep(1.0, 0.7, qe) - 0.006 * smoothstep(0.55, 0.2, qe));
        // A little hair volume.
        r += 0.004 * self.hair_mask(theta, y);
        r
    }

    /// Rest height of the row at angle θ: `row.y` inside the mouth opening; beyond it the
    /// mouth band opens up into ordinary skin rows `BAND_SPREAD` tall and the rows within
    /// `BAND_REACH` of the lip line move apart to make room (see [`band_offset`]).
    pub fn row_y(&self, theta: f32, row: &RowParam) -> f32 {
        let off = band_offset(row);
        if off == 0.0 {
            return row.y;
        }
        row.y + (1.0 - self.mouth_mask(theta * FACE_ARC)) * off
    }

    /// The rest surface point at (θ, row).
    pub fn point(&self, theta: f32, row: &RowParam) -> Vec3 {
        self.surface(theta, self.row_y(theta, row), row)
    }

    /// The surface point at angle θ and height `y` (the row gives `k` and the band).
    fn surface(&self, theta: f32, y: f32, row: &RowParam) -> Vec3 {
        let [w, f, b, zc] = self.ring_at(y);
        let (s, c) = theta.sin_cos();
        let d = if c >= 0.0 { f } else { b };
        let n = self.ring_normal(theta, y);
        // Features fade out towards the poles, where the ring shrinks to a point.
        let mut relief = self.relief(theta, y) * smoothstep(0.0, 0.35, row.k);
        if let Some(bb) = row.band {
            relief -= MOUTH_REST_DEPTH * self.mouth_mask(theta * FACE_ARC) * (PI * bb).sin();
        }
        Vec3::new(row.k * w * s, y, zc + row.k * d * c) + n * relief
    }
}

/// Height (metres) the mouth band spans beyond the mouth corners.
pub const BAND_SPREAD: f32 = 0.010;
/// Rows closer than this to the lip line (metres) make room for the spread band.
pub const BAND_REACH: f32 = 0.016;

/// Height offset of a row beyond the mouth corners (0 far from the lip line).
///
/// Inside the mouth the band rows all sit on the lip line and fold inward (the closed
/// lips touch); beyond the corners that would stack five rows at one height, a ring of
/// zero-area faces. There the band instead spreads evenly over `BAND_SPREAD` about the lip
/// line, upper lip (b = 0) on top, and the rows within `BAND_REACH` of it are squeezed
/// linearly into the rest of that reach — a monotone remap of the heights, so rows never
/// cross, and the identity beyond `BAND_REACH` (eyes, nose, chin are untouched).
pub fn band_offset(row: &RowParam) -> f32 {
    let half = 0.5 * BAND_SPREAD;
    if let Some(b) = row.band {
        return half * (1.0 - 2.0 * b) + (Y_MOUTH - row.y);
    }
    let t = row.y - Y_MOUTH;
    if t.abs() >= BAND_REACH {
        return 0.0;
    }
    let squeezed = half + t.abs() * (1.0 - half / BAND_REACH);
    t.signum() * squeezed - t
}

/// Rows of the grid and their UV `v`, bottom pole first, top pole last.
#[derive(Clone, Debug)]
pub struct Rows {
    pub rows: Vec<RowParam>,
    pub v: Vec<f32>,
    /// Dense (normalized arc length, row) table used to map a texel's v back to a row.
    dense: Vec<(f32, RowParam)>,
}

/// How much UV and mesh resolution a height deserves: the face most, the neck least.
fn importance(y: f32) -> f32 {
    0.6 + 1.4 * smoothstep(-0.13, -0.095, y) * smoothstep(0.085, 0.065, y) + 0.4 * smoothstep(0.065, 0.085, y)
}

const BAND_ROWS: usize = 5;

impl Rows {
    /// Builds `n` rows (≥ 16, poles included) spaced by importance-weighted arc length.
    pub fn new(shape: &Shape, n: usize, margin: f32) -> Rows {
        let n = n.max(16);
        const M: usize = 400;
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        // Segments: cap, lower body, band, upper body, dome.
        let mut segs: Vec<Vec<RowParam>> = Vec::new();
        let sample = |f: &dyn Fn(f32) -> RowParam| (0..=M).map(|i| f(i as f32 / M as f32)).collect::<Vec<_>>();
        segs.push(sample(&|t| RowParam { y: Y_BOT, k: t, band: None, below: 1.0 }));
        segs.push(sample(&|t| RowParam { y: lerp(Y_BOT, Y_MOUTH, t), k: 1.0, band: None, below: 1.0 }));
        // The band runs bottom to top like every segment: from the lower lip (b = 1, moves
        // with the jaw) to the upper lip (b = 0).
        segs.push(sample(&|t| RowParam { y: Y_MOUTH, k: 1.0, band: Some(1.0 - t), below: 1.0 - t }));
        segs.push(sample(&|t| RowParam { y: lerp(Y_MOUTH, Y_DOME, t), k: 1.0, band: None, below: 0.0 }));
        segs.push(sample(&|t| {
            let a = t * FRAC_PI_2;
            RowParam { y: Y_DOME + H_DOME * a.sin(), k: a.cos(), band: None, below: 0.0 }
        }));
        let probe = [0.0, FRAC_PI_2, -FRAC_PI_2, PI];
        let mut dense: Vec<(f32, RowParam)> = Vec::new();
        let mut seg_len = Vec::new();
        let mut s = 0.0f32;
        for (si, seg) in segs.iter().enumerate() {
            let start = s;
            for (i, row) in seg.iter().enumerate() {
                if i > 0 {
                    let prev = &seg[i - 1];
                    let step = if si == 2 {
                        // The band has no rest height; give it a fixed share of UV space.
                        0.010 / M as f32
                    } else {
                        probe
                            .iter()
                            .map(|&th| (shape.surface(th, row.y, row) - shape.surface(th, prev.y, prev)).length())
                            .sum::<f32>()
                            / probe.len() as f32
                    };
                    s += step * importance(0.5 * (row.y + prev.y));
                }
                dense.push((s, *row));
            }
            seg_len.push((start, s));
        }
        let total = s;
        // Row counts per non-band segment, proportional to their weighted length.
        let free = n - 2 - BAND_ROWS;
        let non_band: f32 = seg_len.iter().enumerate().filter(|(i, _)| *i != 2).map(|(_, (a, b))| b - a).sum();
        let mut counts: Vec<usize> =
            seg_len.iter().map(|(a, b)| (((b - a) / non_band) * free as f32).round().max(2.0) as usize).collect();
        counts[2] = BAND_ROWS;
        let assigned: usize = counts.iter().enumerate().filter(|(i, _)| *i != 2).map(|(_, c)| c).sum();
        counts[3] = (counts[3] + free).saturating_sub(assigned).max(2);
        let at = |target: f32| -> RowParam { lookup(&dense, target) };
        let mut rows = vec![RowParam { y: Y_BOT, k: 0.0, band: None, below: 1.0 }];
        let mut svals = vec![0.0];
        for (si, &(a, b)) in seg_len.iter().enumerate() {
            let c = counts[si];
            for i in 0..c {
                let target = match si {
                    // Half-open (a, b]: the cap ends on the first full ring.
                    0 | 3 => a + (b - a) * (i + 1) as f32 / c as f32,
                    // Open (a, b): the band and the top pole own the end points.
                    1 | 4 => a + (b - a) * (i + 1) as f32 / (c + 1) as f32,
                    _ => a + (b - a) * i as f32 / (c - 1) as f32,
                };
                let row = if si == 2 {
                    let t = 1.0 - i as f32 / (c - 1) as f32;
                    RowParam { y: Y_MOUTH, k: 1.0, band: Some(t), below: t }
                } else {
                    at(target)
                };
                rows.push(row);
                svals.push(target);
            }
        }
        rows.push(RowParam { y: Y_DOME + H_DOME, k: 0.0, band: None, below: 0.0 });
        svals.push(total);
        let v = svals.iter().map(|s| margin + (1.0 - 2.0 * margin) * s / total).collect();
        let dense = dense.into_iter().map(|(s, r)| (s / total, r)).collect();
        Rows { rows, v, dense }
    }

    /// The row parameter under a UV `v` (inverse of the row layout, for texture painting).
    pub fn at_v(&self, v: f32, margin: f32) -> RowParam {
        lookup(&self.dense, ((v - margin) / (1.0 - 2.0 * margin)).clamp(0.0, 1.0))
    }
}

fn lookup(dense: &[(f32, RowParam)], s: f32) -> RowParam {
    let i = dense.partition_point(|(d, _)| *d < s).clamp(1, dense.len() - 1);
    let (s0, r0) = dense[i - 1];
    let (s1, r1) = dense[i];
    let t = if s1 > s0 { ((s - s0) / (s1 - s0)).clamp(0.0, 1.0) } else { 1.0 };
    // Never blend across the band edges: the lip rows and band rows differ in kind.
    if r0.band.is_some() != r1.band.is_some() {
        return if t < 0.5 { r0 } else { r1 };
    }
    RowParam {
        y: r0.y + (r1.y - r0.y) * t,
        k: r0.k + (r1.k - r0.k) * t,
        band: r0.band.map(|b0| b0 + (r1.band.unwrap_or(b0) - b0) * t),
        below: r0.below + (r1.below - r0.below) * t,
    }
}

/// Column angle for a UV `u`: the front gets about twice the average texel density.
pub fn theta_of_u(u: f32, margin: f32) -> f32 {
    theta_at(u, 1.0, margin)
}

/// Column angle for a UV `u` on a ring of scale `k`: [`theta_of_u`] on the head, easing to
/// evenly spaced angles towards the poles (k → 0), where the dense front columns would
/// make needle-thin fan and cap triangles.
pub fn theta_at(u: f32, k: f32, margin: f32) -> f32 {
    let x = ((u - margin) / (1.0 - 2.0 * margin)) * 2.0 - 1.0;
    const A: f32 = 0.45;
    let even = smoothstep(POLE_EVEN_K.1, POLE_EVEN_K.0, k);
    PI * x * (A + (1.0 - A) * x * x + even * (1.0 - A) * (1.0 - x * x))
}

/// Ring scales between which the columns ease from face density to even spacing.
const POLE_EVEN_K: (f32, f32) = (0.55, 0.9);
