//! Pinhole cameras in the project's convention (DESIGN §6).
//!
//! OpenCV axes: x right, y down, z forward. `world_to_camera` is a row-major 4×4 rigid
//! transform (`p_cam = R p_world + t`); intrinsics `fx, fy, cx, cy` are in pixels and pixel
//! `(i, j)` (row, column) has its centre at `(j + 0.5, i + 0.5)`.

use glam::{Mat3, Vec3};

/// Also the `cameras[]` entry of `dataset.json`, field for field.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Camera {
    pub id: String,
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub world_to_camera: [[f32; 4]; 4],
}

impl Camera {
    /// A camera at `eye` looking at `target`, with world `up` pointing up in the image.
    #[allow(clippy::too_many_arguments)]
    pub fn look_at(
        id: &str,
        width: u32,
        height: u32,
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        eye: Vec3,
        target: Vec3,
        up: Vec3,
    ) -> Camera {
        let forward = (target - eye).normalize();
        let right = forward.cross(up).normalize();
        let down = forward.cross(right);
        let r = [right, down, forward];
        let mut m = [[0.0; 4]; 4];
        for (row, axis) in r.iter().enumerate() {
            m[row] = [axis.x, axis.y, axis.z, -axis.dot(eye)];
        }
        m[3] = [0.0, 0.0, 0.0, 1.0];
        Camera { id: id.to_string(), width, height, fx, fy, cx, cy, world_to_camera: m }
    }

    /// Rotation part (rows are the camera axes in world coordinates).
    pub fn rotation(&self) -> Mat3 {
        let m = &self.world_to_camera;
        Mat3::from_cols(
            Vec3::new(m[0][0], m[1][0], m[2][0]),
            Vec3::new(m[0][1], m[1][1], m[2][1]),
            Vec3::new(m[0][2], m[1][2], m[2][2]),
        )
    }

    pub fn translation(&self) -> Vec3 {
        let m = &self.world_to_camera;
        Vec3::new(m[0][3], m[1][3], m[2][3])
    }

    pub fn to_camera(&self, p: Vec3) -> Vec3 {
        self.rotation() * p + self.translation()
    }

    /// Camera centre in world coordinates.
    pub fn centre(&self) -> Vec3 {
        -(self.rotation().transpose() * self.translation())
    }

    /// Pixel coordinates (x = column, y = row, continuous) of a camera-space point.
    pub fn project_camera_space(&self, pc: Vec3) -> (f32, f32) {
        (self.fx * pc.x / pc.z + self.cx, self.fy * pc.y / pc.z + self.cy)
    }
}
