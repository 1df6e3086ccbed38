//! The viewer's camera: a base camera (one of the avatar's training cameras, fitted to the
//! window) moved rigidly by an orbit about a target point, a zoom towards it and a pan in the
//! image plane.
//!
//! Conventions: OpenCV cameras (x right, y down, z forward; DESIGN §6). Yaw turns about the base
//! camera's up axis through the target, pitch about its right axis (clamped to ±85°), zoom
//! scales the distance to the target, pan shifts the camera along its own right and up axes by
//! a fraction of that distance. At rest (no yaw, pitch, pan, zoom 1) the camera is the base
//! camera bit for bit, so a screenshot at rest is the runtime's render of that camera.

use data::camera::Camera;
use glam::{Mat3, Quat, Vec3};

/// Radians of yaw or pitch per pixel of mouse drag.
pub const RADIANS_PER_PIXEL: f32 = 0.01;
/// The pitch limit (radians): just short of looking straight down or up.
pub const MAX_PITCH: f32 = 85.0 * std::f32::consts::PI / 180.0;

/// The base camera `c` (of its own image size) fitted to a `width × height` image: scaled by
/// the largest factor that keeps its whole field of view, and centred. The identity when the
/// sizes agree.
pub fn fit_camera(c: &Camera, width: u32, height: u32) -> Camera {
    if (c.width, c.height) == (width, height) {
        return c.clone();
    }
    let s = (width as f32 / c.width as f32).min(height as f32 / c.height as f32);
    let mut out = c.clone();
    out.width = width;
    out.height = height;
    out.fx = c.fx * s;
    out.fy = c.fy * s;
    out.cx = c.cx * s + 0.5 * (width as f32 - c.width as f32 * s);
    out.cy = c.cy * s + 0.5 * (height as f32 - c.height as f32 * s);
    out
}

/// Orbit, zoom and pan relative to a base camera (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    /// Radians about the base camera's up axis.
    pub yaw: f32,
    /// Radians about the base camera's right axis, within ±[`MAX_PITCH`].
    pub pitch: f32,
    /// Distance to the target over the base camera's (smaller: closer).
    pub zoom: f32,
    /// Shift along the camera's right and up axes, in units of the distance to the target.
    pub pan: [f32; 2],
}

impl Default for Orbit {
    fn default() -> Self {
        Self { yaw: 0.0, pitch: 0.0, zoom: 1.0, pan: [0.0, 0.0] }
    }
}

impl Orbit {
    /// True at rest: the camera is the base camera.
    pub fn at_rest(&self) -> bool {
        *self == Self::default()
    }

    /// A mouse drag of `(dx, dy)` pixels with the orbit button: right turns the head to the
    /// viewer's left (the camera moves right), down looks from above.
    pub fn drag(&mut self, dx: f32, dy: f32) {
        self.yaw -= dx * RADIANS_PER_PIXEL;
        self.pitch = (self.pitch + dy * RADIANS_PER_PIXEL).clamp(-MAX_PITCH, MAX_PITCH);
    }

    /// A pan drag of `(dx, dy)` pixels in an image `height` pixels tall: the scene follows the
    /// mouse.
    pub fn pan_by(&mut self, dx: f32, dy: f32, height: u32) {
        let per_pixel = 1.0 / height.max(1) as f32;
        self.pan[0] -= dx * per_pixel;
        self.pan[1] += dy * per_pixel;
    }

    /// `steps` wheel notches (positive: towards the target), zoom kept within [0.05, 20].
    pub fn zoom_by(&mut self, steps: f32) {
        self.zoom = (self.zoom * 0.9f32.powf(steps)).clamp(0.05, 20.0);
    }

    /// The camera: `base` moved by this orbit about `target` (module docs).
    pub fn apply(&self, base: &Camera, target: Vec3) -> Camera {
        if self.at_rest() {
            return base.clone();
        }
        let r0 = base.rotation();
        let c0 = base.centre();
        // Rows of the rotation are the camera axes in world coordinates.
        let right0 = r0.row(0);
        let up0 = -r0.row(1);
        let q =
            Quat::from_axis_angle(up0.normalize(), self.yaw) * Quat::from_axis_angle(right0.normalize(), self.pitch);
        let rotation = r0 * Mat3::from_quat(q.inverse());
        let offset = q * (c0 - target) * self.zoom;
        let distance = offset.length();
        let (right, up) = (rotation.row(0), -rotation.row(1));
        let centre = target + offset + (right * self.pan[0] + up * self.pan[1]) * distance;
        let t: Vec3 = -(rotation * centre);
        let mut out = base.clone();
        for row in 0..3 {
            let axis = rotation.row(row);
            out.world_to_camera[row] = [axis.x, axis.y, axis.z, t[row]];
        }
        out.world_to_camera[3] = [0.0, 0.0, 0.0, 1.0];
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Camera {
        Camera::look_at("c", 64, 48, 80.0, 80.0, 32.0, 24.0, Vec3::new(0.3, -0.2, 2.0), Vec3::ZERO, Vec3::NEG_Y)
    }

    #[test]
    fn at_rest_the_camera_is_the_base_camera_exactly() {
        let b = base();
        assert_eq!(Orbit::default().apply(&b, Vec3::new(0.1, 0.0, 0.0)), b);
        assert_eq!(fit_camera(&b, 64, 48), b);
    }

    #[test]
    fn orbiting_keeps_the_distance_and_the_target_in_the_image_centre_line() {
        let b = base();
        let target = Vec3::ZERO;
        let d0 = (b.centre() - target).length();
        let mut o = Orbit::default();
        o.drag(40.0, -25.0);
        let c = o.apply(&b, target);
        assert!(((c.centre() - target).length() - d0).abs() < 1e-4);
        // The base camera looks at the target, so the orbited one does too.
        let (x, y) = c.project_camera_space(c.to_camera(target));
        assert!((x - 32.0).abs() < 1e-3 && (y - 24.0).abs() < 1e-3, "target at ({x}, {y})");
        assert!((c.centre() - b.centre()).length() > 0.1, "the camera moved");
        // The rotation stays orthonormal.
        let r = c.rotation();
        assert!((r * r.transpose() - Mat3::IDENTITY).to_cols_array().iter().all(|v| v.abs() < 1e-5));
    }

    #[test]
    fn zoom_and_pan_move_along_the_view_and_image_axes() {
        let b = base();
        let d0 = (b.centre()).length();
        let mut o = Orbit::default();
        o.zoom_by(2.0);
        let c = o.apply(&b, Vec3::ZERO);
        assert!(((c.centre()).length() - d0 * 0.81).abs() < 1e-4);
        let mut p = Orbit::default();
        p.pan_by(48.0, 0.0, 48);
        let c = p.apply(&b, Vec3::ZERO);
        // Dragging right moves the scene right: the target lands right of the centre.
        let (x, _) = c.project_camera_space(c.to_camera(Vec3::ZERO));
        assert!(x > 32.0 + 10.0, "target at x = {x}");
    }

    #[test]
    fn pitch_is_clamped_and_fitting_keeps_the_field_of_view() {
        let mut o = Orbit::default();
        o.drag(0.0, 1e6);
        assert_eq!(o.pitch, MAX_PITCH);
        let b = base();
        let f = fit_camera(&b, 128, 128);
        assert_eq!((f.width, f.height), (128, 128));
        // 64×48 into 128×128: scale 2, centred vertically.
        assert_eq!((f.fx, f.cx, f.cy), (160.0, 64.0, 64.0));
    }
}
