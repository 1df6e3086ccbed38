//! The head's albedo texture and its expression-dependent layers.
//!
//! Painted texel by texel in UV space (row 0 at v = 1, texel centres at `(c+½)/R`,
//! `1 − (r+½)/R`): each texel is mapped back to its surface parameter (θ from u, the row
//! from v) and rest position, and coloured by analytic features (skin tone and mottling,
//! pores and freckles from 3-D noise on the rest surface so the UV seam does not show,
//! eyebrows and hair with strand noise, eyes with iris fibres, lips with lines, nostrils,
//! mouth interior with teeth in the mouth band).
//!
//! Layers make appearance depend on expression: each is a mask with a tint, faded in by
//! one ψ component (clamped to [0, 2]): forehead wrinkles (brow raise), frown lines (brow
//! furrow), smile folds and cheek flush (smile), nose wrinkles (sneers), lip lines (pucker).

use super::mesh::UV_MARGIN;
use super::noise::{fbm, gauss, smoothstep, spots, value3, Rng};
use super::shape::{theta_at, RowParam, Rows, Shape, FACE_ARC, IRIS_R, Y_MOUTH};
use crate::render_ref::Texture;
use glam::Vec3;

#[derive(Clone, Debug)]
pub struct Layer {
    pub component: usize,
    pub tint: [f32; 3],
    pub mask: Vec<f32>,
}

/// Neutral albedo plus expression layers.
#[derive(Clone, Debug)]
pub struct TextureModel {
    pub base: Texture,
    pub layers: Vec<Layer>,
}

#[derive(Clone, Debug)]
struct Palette {
    skin: Vec3,
    hair: Vec3,
    iris: Vec3,
    lip: Vec3,
    seed: u32,
}

fn mix(a: Vec3, b: Vec3, t: f32) -> Vec3 {
    a + (b - a) * t.clamp(0.0, 1.0)
}

const N_LAYERS: usize = 7;
const LAYER_SPEC: [(usize, [f32; 3]); N_LAYERS] = [
    (2, [0.55, 0.45, 0.42]),
    (7, [0.50, 0.42, 0.40]),
    (1, [0.55, 0.45, 0.42]),
    (1, [1.00, 0.80, 0.80]),
    (5, [0.55, 0.45, 0.42]),
    (6, [0.55, 0.45, 0.42]),
    (8, [0.70, 0.55, 0.55]),
];

/// Distance from `p` to the segment a–b (2-D).
fn seg_dist(p: (f32, f32), a: (f32, f32), b: (f32, f32)) -> f32 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let t = (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    ((p.0 - a.0 - t * dx).powi(2) + (p.1 - a.1 - t * dy).powi(2)).sqrt()
}

/// Colour and layer masks of one texel at surface parameter (θ, row), rest point `p`.
fn paint(shape: &Shape, pal: &Palette, theta: f32, row: &RowParam, p: Vec3) -> (Vec3, [f32; N_LAYERS]) {
    let sd = pal.seed;
    let x = theta * FACE_ARC;
    let ax = x.abs();
    // The height of the surface here (the band spreads beyond the mouth corners).
    let y = shape.row_y(theta, row);
    let front = smoothstep(1.35, 0.95, theta.abs());
    let mut masks = [0.0; N_LAYERS];

    // Skin: tone, blotches, redness, pores, freckles, moles.
    let mut c = pal.skin * (1.0 + 0.10 * fbm(sd, p * 60.0, 3));
    let red = 0.7 * gauss(ax - 0.045, 0.015) * gauss(y + 0.012, 0.014)
        + 0.5 * gauss(x, 0.008) * gauss(y + 0.012, 0.008)
        + 0.4 * gauss(theta.abs() - 1.67, 0.12) * gauss(y - 0.004, 0.03);
    c = mix(c, c * Vec3::new(1.08, 0.84, 0.84), red * front.max(0.4));
    c *= 1.0 + 0.08 * fbm(sd ^ 1, p * 700.0, 2);
    c *= 1.0 - 0.18 * front * spots(sd ^ 2, p * 320.0, 0.06, 0.35);
    c = mix(c, Vec3::new(0.35, 0.22, 0.16), 0.8 * spots(sd ^ 3, p * 45.0, 0.035, 0.06));
    // Baked occlusion in creases: socket corners, under the nose, under the jaw, ears.
    let (ex, ey) = shape.eye_local(x, y);
    let mut ao = 0.22 * gauss(ex + 0.014, 0.004) * gauss(ey, 0.005)
        + 0.2 * gauss(x, 0.012) * gauss(y + 0.027, 0.003)
        + 0.18 * smoothstep(-0.085, -0.112, y) * front
        + 0.25 * smoothstep(0.5, 0.15, ((theta.abs() - 1.67) * 0.077 / 0.014).hypot((y - 0.004) / 0.029));
    ao *= if row.band.is_some() { 0.0 } else { 1.0 };
    c *= 1.0 - ao;

    // Eyebrows: strands run along the brow.
    let bt = ((ex + 0.02) / 0.042).clamp(0.0, 1.0);
    let brow_y = shape.eye_y + 0.0165 + 0.004 * (1.0 - ((ex + 0.002) / 0.02).powi(2)).max(0.0);
    let thick = 0.0045 + (0.002 - 0.0045) * bt;
    let in_brow =
        smoothstep(1.0, 0.6, (y - brow_y).abs() / thick) * smoothstep(-0.024, -0.019, ex) * smoothstep(0.025, 0.02, ex);
    let strands = value3(sd ^ 4, Vec3::new(ex * 160.0, y * 1500.0, x.signum() * 9.0));
    let brow = in_brow * smoothstep(0.35, 0.6, strands) * front;
    c = mix(c, pal.hair * (0.6 + 0.6 * strands), brow);

    // Eyes: sclera, iris with fibres and limbus, pupil, catchlight, lash lines, crease.
    let (h, off) = shape.eye_opening(ex);
    let dy = y - (shape.eye_y + off);
    if h > 0.0 && row.band.is_none() {
        let open = smoothstep(1.0, 0.9, dy.abs() / h);
        let r = ex.hypot(ey);
        let angle = ey.atan2(ex);
        let fibres = value3(sd ^ 5, Vec3::new(angle.cos() * 14.0, angle.sin() * 14.0, r * 900.0));
        let mut eye = Vec3::new(0.92, 0.90, 0.87) * (0.78 + 0.22 * (1.0 - (dy / h).powi(2)));
        eye = mix(
            eye,
            Vec3::new(0.8, 0.45, 0.45),
            0.5 * smoothstep(0.3, 0.5, fbm(sd ^ 6, p * 900.0, 2)) * smoothstep(0.004, 0.012, ex.abs()),
        );
        let iris = pal.iris * (0.55 + 0.8 * fibres) * (1.0 - 0.6 * smoothstep(0.8, 1.0, r / IRIS_R));
        eye = mix(eye, iris, smoothstep(1.0, 0.95, r / IRIS_R));
        eye = mix(eye, Vec3::splat(0.03), smoothstep(0.0026, 0.0022, r));
        eye = mix(eye, Vec3::splat(1.0), smoothstep(0.0008, 0.0005, (ex - 0.0015).hypot(ey - 0.0017)));
        c = mix(c, eye, open);
        let upper = gauss(dy - h, 0.0006);
        let lower = gauss(dy + h, 0.0004);
        c = mix(c, pal.hair * 0.4, upper.max(0.6 * lower));
    }
    let crease = gauss(y - (shape.eye_y + h + 0.005), 0.0006) * gauss(ex, 0.009);
    c *= 1.0 - 0.2 * crease;

    // Nostrils.
    let nos = (((ax - 0.0075 * shape.nose_w) / 0.0032).powi(2) + ((y + 0.0225) / 0.0018).powi(2)).sqrt();
    c = mix(c, Vec3::new(0.25, 0.12, 0.10), smoothstep(1.0, 0.6, nos) * front);

    // Lips: cupid's bow above, fuller lower lip, lip lines, the dark line where they meet.
    // Band rows get lip colour too: beyond the mouth corners they are the skin (and lip
    // corners) between the lips, inside the mouth the interior below paints over it.
    let lw = 0.0255 * shape.lip_w;
    let interior = if row.band.is_some() { smoothstep(0.8, 1.0, shape.mouth_mask(x)) } else { 0.0 };
    if ax < lw {
        let q = 1.0 - (x / lw).powi(2);
        let top = Y_MOUTH
            + 0.0095 * shape.lip_full * q.sqrt() * (1.0 - 0.25 * gauss(x, 0.003) + 0.1 * gauss(ax - 0.006, 0.004));
        let bottom = Y_MOUTH - 0.0115 * shape.lip_full * q.powf(0.6);
        let inside = smoothstep(-0.0006, 0.0006, y - bottom) * smoothstep(0.0006, -0.0006, y - top);
        let lines = 0.5 + 0.5 * (x * 2.0 * std::f32::consts::PI / 0.0013 + 3.0 * fbm(sd ^ 7, p * 300.0, 2)).sin();
        let lip = pal.lip * (1.0 - 0.12 * lines) * (1.0 + 0.06 * fbm(sd ^ 8, p * 500.0, 2));
        c = mix(c, lip, inside);
        c = mix(c, Vec3::new(0.35, 0.12, 0.12), gauss(y - Y_MOUTH, 0.0005) * smoothstep(1.0, 0.9, ax / lw));
        masks[6] = inside * lines * (1.0 - interior);
    }

    // Mouth interior: gums, upper teeth, cavity, tongue, lower teeth.
    if let Some(b) = row.band {
        let tooth = ((x / 0.0045).fract() + 1.0).fract();
        let gap = smoothstep(0.06, 0.12, tooth) * smoothstep(0.94, 0.88, tooth);
        let teeth = Vec3::new(0.9, 0.88, 0.8) * (0.55 + 0.45 * gap);
        let mut mouth = Vec3::new(0.22, 0.06, 0.07);
        mouth = mix(mouth, Vec3::new(0.55, 0.22, 0.24), smoothstep(0.45, 0.55, b) * smoothstep(0.82, 0.75, b));
        mouth = mix(mouth, teeth, smoothstep(0.25, 0.18, b) + smoothstep(0.8, 0.87, b));
        mouth = mix(mouth, Vec3::new(0.7, 0.35, 0.38), smoothstep(0.05, 0.02, b) + smoothstep(0.95, 0.98, b));
        // Only where the band is (nearly) folded into the lip line: at the corners, where
        // it spreads out into the surface, it shows as lips and skin.
        c = mix(c, mouth, interior);
    }

    // Hair: fine strands that converge at the crown.
    let hm = shape.hair_mask(theta, y + 0.003 * (value3(sd ^ 9, p * 900.0) - 0.5));
    if hm > 0.0 {
        let rr = 130.0;
        let strand = value3(sd ^ 10, Vec3::new(theta.cos() * rr, theta.sin() * rr, y * 30.0));
        let clump = fbm(sd ^ 11, p * 90.0, 2);
        let hair = pal.hair * (0.55 + 0.7 * strand + 0.5 * clump);
        c = mix(c, hair, hm);
    }

    // Expression layers.
    let fy = (y - 0.043) / 0.0065;
    let wiggle = 0.25 * (x * 110.0).sin();
    let line = (fy + wiggle - (fy + wiggle).round()).abs();
    masks[0] = front
        * smoothstep(0.12, 0.0, line)
        * (0.0..3.6).contains(&(fy + 0.3)) as i32 as f32
        * smoothstep(0.052, 0.03, ax)
        * (0.7 + 0.6 * value3(sd ^ 12, p * 200.0));
    masks[1] = front
        * (gauss(ax - 0.005, 0.0006) * smoothstep(0.018, 0.024, y) * smoothstep(0.044, 0.038, y)
            + 0.6 * gauss(y - 0.026, 0.0006) * smoothstep(0.009, 0.004, ax));
    let fold = gauss(seg_dist((ax, y), (0.017, -0.016), (0.031, -0.052)), 0.0011);
    let feet = (0..3)
        .map(|i| {
            let a = (i as f32 - 1.0) * 0.45;
            let start = (shape.eye_x + 0.016, shape.eye_y);
            gauss(seg_dist((ax, y), start, (start.0 + 0.011 * a.cos(), start.1 + 0.011 * a.sin())), 0.0005)
        })
        .fold(0.0f32, f32::max);
    masks[2] = front * fold.max(0.8 * feet);
    masks[3] = front * gauss(ax - 0.045, 0.013) * gauss(y + 0.015, 0.012);
    let bunny = {
        let t = y + 0.6 * (ax - 0.008);
        let l = ((t - 0.004) / 0.0032 - ((t - 0.004) / 0.0032).round()).abs();
        smoothstep(0.15, 0.0, l) * gauss(ax - 0.009, 0.003) * smoothstep(-0.002, 0.004, y) * smoothstep(0.022, 0.016, y)
    };
    masks[if x >= 0.0 { 4 } else { 5 }] = front * bunny;
    (c, masks)
}

impl TextureModel {
    pub fn new(shape: &Shape, rows: &Rows, seed: u64, size: usize, threads: usize) -> TextureModel {
        let mut rng = Rng::new(seed ^ 0x5EED_7E47);
        let tone = rng.unit();
        let skin = mix(Vec3::new(0.88, 0.70, 0.60), Vec3::new(0.55, 0.38, 0.28), tone);
        let hair_tone = rng.unit();
        let hair = mix(Vec3::new(0.42, 0.30, 0.18), Vec3::new(0.08, 0.06, 0.05), hair_tone);
        let irises = [Vec3::new(0.25, 0.40, 0.62), Vec3::new(0.30, 0.45, 0.25), Vec3::new(0.40, 0.25, 0.12)];
        let iris = irises[(rng.unit() * 3.0) as usize % 3];
        let lip = mix(Vec3::new(0.78, 0.42, 0.42), Vec3::new(0.55, 0.28, 0.28), tone);
        let pal = Palette { skin, hair, iris, lip, seed: (seed as u32) ^ ((seed >> 32) as u32).wrapping_mul(0x9E37) };

        let n = size * size;
        let mut texels = vec![[0.0f32; 3]; n];
        let mut masks = vec![vec![0.0f32; n]; N_LAYERS];
        let threads = threads.clamp(1, size);
        let chunk = size.div_ceil(threads);
        std::thread::scope(|scope| {
            let mut tex_rest: &mut [[f32; 3]] = &mut texels;
            let mut mask_rest: Vec<&mut [f32]> = masks.iter_mut().map(|m| m.as_mut_slice()).collect();
            let mut r0 = 0;
            while r0 < size {
                let rows_here = chunk.min(size - r0);
                let (tex_now, tex_next) = tex_rest.split_at_mut(rows_here * size);
                tex_rest = tex_next;
                let mut mask_now = Vec::new();
                let mut mask_next = Vec::new();
                for m in mask_rest {
                    let (a, b) = m.split_at_mut(rows_here * size);
                    mask_now.push(a);
                    mask_next.push(b);
                }
                mask_rest = mask_next;
                let pal = &pal;
                let start = r0;
                scope.spawn(move || {
                    for rr in 0..rows_here {
                        let r = start + rr;
                        let v = 1.0 - (r as f32 + 0.5) / size as f32;
                        let row = rows.at_v(v, UV_MARGIN);
                        for col in 0..size {
                            let u = (col as f32 + 0.5) / size as f32;
                            let theta = theta_at(u, row.k, UV_MARGIN);
                            let p = shape.point(theta, &row);
                            let (c, m) = paint(shape, pal, theta, &row, p);
                            let i = rr * size + col;
                            tex_now[i] = [c.x, c.y, c.z].map(|v| v.clamp(0.0, 1.0));
                            for (l, mv) in m.iter().enumerate() {
                                mask_now[l][i] = mv.clamp(0.0, 1.0);
                            }
                        }
                    }
                });
                r0 += rows_here;
            }
        });
        let layers = masks
            .into_iter()
            .zip(LAYER_SPEC)
            .map(|(mask, (component, tint))| Layer { component, tint, mask })
            .collect();
        TextureModel { base: Texture::new(size, size, texels), layers }
    }

    /// The albedo for an expression: each layer multiplies towards its tint.
    pub fn compose(&self, expression: &[f32]) -> Texture {
        let mut out = self.base.clone();
        for layer in &self.layers {
            let a = expression.get(layer.component).copied().unwrap_or(0.0).clamp(0.0, 2.0);
            if a == 0.0 {
                continue;
            }
            for (t, m) in out.texels.iter_mut().zip(&layer.mask) {
                let w = (a * m).min(1.0);
                for (c, tint) in t.iter_mut().zip(layer.tint) {
                    *c *= 1.0 - w * (1.0 - tint);
                }
            }
        }
        out
    }
}
