//! Expression blendshapes and pose skinning of the procedural head.
//!
//! Takes the rest mesh's per-vertex surface parameters and returns a [`Rig`] that maps a
//! code to deformed vertex positions (same order as the rest mesh):
//!
//! * `expression` ψ: linear blendshapes, component `k` named by [`EXPRESSION_NAMES`]
//!   (missing components are 0; components past those are ignored, as the zero padding of
//!   the dataset format implies). Blinks close the eye by sliding the lid down the eyeball
//!   (a monotone warp of the surface parameter, so lids never fold through the eye).
//! * `pose` θ (15, axis-angle, radians): global rotation about the neck base, neck, jaw,
//!   left eye, right eye, applied after the blendshapes in that nesting
//!   (eyes/jaw ⊂ neck ⊂ global). A positive jaw x rotation opens the mouth and, like the
//!   pose correctives of FLAME, also deepens the mouth cavity.
//!
//! "Left" is the subject's left: +x in the head frame.

use super::mesh::VertexParam;
use super::noise::{gauss, smoothstep};
use super::shape::{RowParam, Shape, FACE_ARC, MOUTH_OPEN_DEPTH, Y_MOUTH};
use glam::{Mat3, Quat, Vec3};
use std::f32::consts::PI;

/// Meaning of the expression components the generator drives (the rest of ψ is zero).
pub const EXPRESSION_NAMES: [&str; 11] = [
    "jaw_open",
    "smile",
    "brow_raise",
    "blink_left",
    "blink_right",
    "sneer_left",
    "sneer_right",
    "brow_furrow",
    "pucker",
    "cheek_puff",
    "mouth_left",
];
pub const N_EXPR: usize = EXPRESSION_NAMES.len();
/// Jaw rotation (radians) equivalent to ψ_jaw_open = 1.
pub const JAW_OPEN_ANGLE: f32 = 0.30;

const ROOT: Vec3 = Vec3::new(0.0, -0.17, -0.02);
const NECK: Vec3 = Vec3::new(0.0, -0.10, -0.015);
const JAW: Vec3 = Vec3::new(0.0, -0.008, 0.0);

/// Blendshapes, corrective and skinning weights of the head.
#[derive(Clone, Debug)]
pub struct Rig {
    rest: Vec<Vec3>,
    shapes: Vec<Vec<Vec3>>,
    jaw_push: Vec<Vec3>,
    w_neck: Vec<f32>,
    w_jaw: Vec<f32>,
    w_eye: [Vec<f32>; 2],
    eye_centre: [Vec3; 2],
}

fn rotation(axis_angle: Vec3) -> Mat3 {
    Mat3::from_quat(Quat::from_scaled_axis(axis_angle))
}

fn rotate_about(p: Vec3, r: &Mat3, c: Vec3) -> Vec3 {
    *r * (p - c) + c
}

/// Where the blink warp sends height `y` at face coordinate `x` on the eye's side.
fn blink_warp(shape: &Shape, x: f32, y: f32) -> f32 {
    let (ex, _) = shape.eye_local(x, y);
    let (h, off) = shape.eye_opening(ex);
    if h <= 0.0 {
        return y;
    }
    let yc = shape.eye_y + off;
    let (bottom, top) = (yc - h, yc + h);
    let close = yc - 0.95 * h;
    let lid = 0.010;
    if y <= bottom || y >= top + lid {
        y
    } else if y <= top {
        bottom + (y - bottom) * (close - bottom) / (2.0 * h)
    } else {
        close + (y - top) * (top + lid - close) / lid
    }
}

impl Rig {
    pub fn new(shape: &Shape, params: &[VertexParam], rest: &[Vec3]) -> Rig {
        let n = rest.len();
        let mut shapes = vec![vec![Vec3::ZERO; n]; N_EXPR];
        let mut jaw_push = vec![Vec3::ZERO; n];
        let mut w_neck = vec![0.0; n];
        let mut w_jaw = vec![0.0; n];
        let mut w_eye = [vec![0.0; n], vec![0.0; n]];
        let open = rotation(Vec3::new(JAW_OPEN_ANGLE, 0.0, 0.0));
        for v in 0..n {
            let VertexParam { theta, row } = params[v];
            let p = rest[v];
            // Actual rest height (the mouth band spreads out beyond the corners).
            let y = shape.row_y(theta, &row);
            let x = theta * FACE_ARC;
            let ax = x.abs();
            let side = if x >= 0.0 { 1.0 } else { -1.0 };
            let front = smoothstep(1.35, 0.95, theta.abs()) * smoothstep(0.0, 0.6, row.k);
            let er = shape.ring_normal(theta, y);
            let ey = Vec3::Y;
            let et = ey.cross(er).normalize_or(Vec3::X);

            // Skinning weights.
            w_neck[v] = smoothstep(-0.155, -0.095, y);
            let m = shape.mouth_mask(x);
            let smooth = smoothstep(Y_MOUTH + 0.004, Y_MOUTH - 0.03, y);
            w_jaw[v] = smoothstep(1.55, 1.0, theta.abs())
                * smoothstep(-0.135, -0.095, y)
                * (m * row.below + (1.0 - m) * smooth)
                * if row.k < 0.999 && y < -0.1 { 0.0 } else { 1.0 };
            let (exl, eyl) = shape.eye_local(x, y);
            let r_eye = ((exl / (EYE_WEIGHT_W)).powi(2) + (eyl / EYE_WEIGHT_H).powi(2)).sqrt();
            let we = (1.0 - smoothstep(0.55, 1.0, r_eye)) * front;
            w_eye[if x >= 0.0 { 0 } else { 1 }][v] = we;

            // Mouth cavity: band rows sink in as the jaw opens.
            if let Some(b) = row.band {
                jaw_push[v] = -er * MOUTH_OPEN_DEPTH * m * (PI * b).sin();
            }
            shapes[0][v] = w_jaw[v] * (rotate_about(p, &open, JAW) - p) + jaw_push[v];

            // Smile: corners up and back, cheeks up and out, lower lids up.
            let corner = gauss(ax - 0.025 * shape.lip_w, 0.009) * gauss(y - Y_MOUTH, 0.010);
            let cheek = gauss(ax - 0.04, 0.013) * gauss(y + 0.012, 0.012);
            let lower_lid = gauss(exl, 0.012) * gauss(y - (shape.eye_y - 0.009), 0.004);
            shapes[1][v] = front
                * (corner * (0.0065 * ey + 0.004 * side * et - 0.003 * er)
                    + cheek * (0.004 * er + 0.003 * ey)
                    + lower_lid * 0.0015 * ey);

            // Brow raise: the brows and forehead slide up, stretching the upper lids.
            let lift = smoothstep(shape.eye_y + 0.005, shape.eye_y + 0.02, y) * (1.0 - smoothstep(0.05, 0.095, y));
            shapes[2][v] = front * 0.0065 * lift * smoothstep(0.075, 0.035, ax) * ey;

            // Blinks: the lid slides down the eyeball.
            if row.band.is_none() && row.k > 0.999 && exl.abs() < 0.02 && eyl.abs() < 0.03 {
                let yw = blink_warp(shape, x, y);
                if yw != y {
                    let closed = shape.point(theta, &RowParam { y: yw, ..row });
                    shapes[if x >= 0.0 { 3 } else { 4 }][v] = closed - p;
                }
            }

            // Sneers: one side of the upper lip and nose wing lift.
            let lip_side = gauss(ax - 0.013, 0.008) * gauss(y + 0.028, 0.009);
            let wing = gauss(ax - 0.014, 0.006) * gauss(y + 0.019, 0.006);
            let sneer = front * (lip_side * (0.005 * ey + 0.0015 * er) + wing * (0.003 * ey + 0.002 * er));
            shapes[if x >= 0.0 { 5 } else { 6 }][v] = sneer;

            // Furrow: inner brows down and together.
            let inner = gauss(ax - 0.018, 0.012) * gauss(y - 0.028, 0.008);
            shapes[7][v] = front * inner * (-0.004 * ey - 0.003 * side * et);

            // Pucker: lips forward, corners in.
            let lips = gauss(x, 0.02) * gauss(y - Y_MOUTH, 0.01);
            let corners = gauss(ax - 0.024, 0.01) * gauss(y - Y_MOUTH, 0.009);
            shapes[8][v] = front * (0.008 * lips * er - 0.006 * side * corners * et);

            // Cheek puff.
            shapes[9][v] = front * 0.010 * gauss(ax - 0.042, 0.016) * gauss(y + 0.04, 0.016) * er;

            // Mouth to the subject's left (negative: right).
            shapes[10][v] = front * 0.007 * gauss(x, 0.025) * gauss(y - Y_MOUTH, 0.013) * Vec3::X;
        }
        let eye_centre = [1.0f32, -1.0].map(|s| {
            let theta = s * shape.eye_x / FACE_ARC;
            let row = RowParam { y: shape.eye_y, k: 1.0, band: None, below: 0.0 };
            shape.point(theta, &row) - 0.0125 * shape.ring_normal(theta, shape.eye_y)
        });
        Rig { rest: rest.to_vec(), shapes, jaw_push, w_neck, w_jaw, w_eye, eye_centre }
    }

    /// Deformed vertex positions for a code (see the module comment for the layout).
    pub fn deform(&self, expression: &[f32], pose: &[f32]) -> Vec<Vec3> {
        let th = |i: usize| {
            Vec3::new(
                pose.get(3 * i).copied().unwrap_or(0.0),
                pose.get(3 * i + 1).copied().unwrap_or(0.0),
                pose.get(3 * i + 2).copied().unwrap_or(0.0),
            )
        };
        let (global, neck, jaw) = (rotation(th(0)), rotation(th(1)), rotation(th(2)));
        let eyes = [rotation(th(3)), rotation(th(4))];
        let open = (th(2).x / JAW_OPEN_ANGLE).max(0.0);
        let active: Vec<(usize, f32)> =
            (0..N_EXPR).filter_map(|k| expression.get(k).filter(|w| **w != 0.0).map(|w| (k, *w))).collect();
        (0..self.rest.len())
            .map(|v| {
                let mut p = self.rest[v];
                for &(k, w) in &active {
                    p += w * self.shapes[k][v];
                }
                p += open * self.jaw_push[v];
                for ((rot, centre), w) in eyes.iter().zip(&self.eye_centre).zip(&self.w_eye) {
                    if w[v] > 0.0 {
                        p = p.lerp(rotate_about(p, rot, *centre), w[v]);
                    }
                }
                p = p.lerp(rotate_about(p, &jaw, JAW), self.w_jaw[v]);
                p = p.lerp(rotate_about(p, &neck, NECK), self.w_neck[v]);
                rotate_about(p, &global, ROOT)
            })
            .collect()
    }

    /// The blendshape displacement of component `k` (for tests and tools).
    pub fn blendshape(&self, k: usize) -> &[Vec3] {
        &self.shapes[k]
    }
}

const EYE_WEIGHT_W: f32 = super::shape::EYE_W * 1.05;
const EYE_WEIGHT_H: f32 = super::shape::EYE_H * 1.4;
