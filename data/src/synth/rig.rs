//! The camera rig: 16 cameras on a frontal arc around the head, NeRSemble-like.
//!
//! Cameras `cam00`…`cam15` sweep the azimuth from the subject's right (−67.5°) to the left
//! (+67.5°) in 9° steps, alternating between two heights (+10° and −4° elevation, as
//! NeRSemble's staggered rows), about 1 m from a point just below the head centre, looking
//! at it with world +y up in the image. Focal length scales with the image so the head and
//! neck fill it (≈ 0.28 m × 0.38 m of the subject at 1 m); principal points are offset by
//! up to 1 % so code that assumes a centred principal point shows its error.

use crate::camera::Camera;
use glam::Vec3;

pub const NUM_CAMERAS: usize = 16;
/// The camera held out for novel-view evaluation (between its neighbours, near frontal).
pub const HELD_OUT_CAMERA: usize = 8;

pub fn camera_id(i: usize) -> String {
    format!("cam{i:02}")
}

pub fn cameras(width: u32, height: u32) -> Vec<Camera> {
    let target = Vec3::new(0.0, -0.03, 0.0);
    let f = (width as f32 / 0.28).min(height as f32 / 0.38);
    (0..NUM_CAMERAS)
        .map(|i| {
            let az = (-67.5 + 9.0 * i as f32).to_radians();
            let el = if i % 2 == 0 { 10.0f32 } else { -4.0 }.to_radians();
            let dist = 1.0 + 0.03 * (1.7 * i as f32).sin();
            let eye = target + dist * Vec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
            let fi = f * dist;
            let cx = 0.5 * width as f32 + 0.01 * width as f32 * (2.3 * i as f32).sin();
            let cy = 0.5 * height as f32 + 0.01 * height as f32 * (1.9 * i as f32).cos();
            Camera::look_at(&camera_id(i), width, height, fi, fi, cx, cy, eye, target, Vec3::Y)
        })
        .collect()
}
