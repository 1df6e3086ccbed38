//! Where a host puts an avatar in its world: a similarity `x ↦ s·R·x + t` (rotation, uniform
//! scale, translation) applied to the avatar's sampled Gaussians (means moved, covariances
//! turned with `R` and scaled by `s²`: [`engine::kernels::model::place`], which says why not to
//! the mesh), and the view input of the appearance decoder is the camera's rays seen from the
//! avatar's own frame (its view-dependent colour is that of the same relative view).

use glam::{Mat3, Vec3};

use crate::camera::Camera;
use crate::error::{AvatarError, Result};

/// How far `RᵀR` may be from the identity (and `det R` from 1) for `R` to count as a rotation:
/// float32 matrices from a host's quaternion or Euler angles are within about 1e-6.
pub const ROTATION_TOLERANCE: f32 = 1e-4;

/// A similarity placing the avatar in the host's world (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Row-major rotation matrix.
    pub rotation: [[f32; 3]; 3],
    /// Translation, world units.
    pub translation: [f32; 3],
    /// Uniform scale, > 0.
    pub scale: f32,
}

impl Default for Placement {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Placement {
    /// The avatar where its dataset put it.
    pub const IDENTITY: Self =
        Self { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3], scale: 1.0 };

    /// Refuses a non-finite value, a scale that is not positive, and a rotation that is not
    /// orthonormal with determinant 1 (within [`ROTATION_TOLERANCE`]).
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(AvatarError::Input(format!("placement: {m}")));
        if self.rotation.iter().flatten().chain(&self.translation).any(|x| !x.is_finite()) {
            return bad(format!(
                "the rotation {:?} and translation {:?} must be finite",
                self.rotation, self.translation
            ));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return bad(format!("the scale {} must be finite and positive", self.scale));
        }
        let r = self.rotation_matrix();
        let off = (r.transpose() * r - Mat3::IDENTITY).to_cols_array().iter().fold(0.0f32, |m, x| m.max(x.abs()));
        let det = r.determinant();
        if off > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
            return bad(format!(
                "{:?} is not a rotation (|RᵀR − I| = {off:e}, det = {det}); pass the scale separately",
                self.rotation
            ));
        }
        Ok(())
    }

    /// Whether this is [`Placement::IDENTITY`] exactly (the mesh is used as it is).
    pub fn is_identity(&self) -> bool {
        *self == Self::IDENTITY
    }

    fn rotation_matrix(&self) -> Mat3 {
        let r = &self.rotation;
        Mat3::from_cols(
            Vec3::new(r[0][0], r[1][0], r[2][0]),
            Vec3::new(r[0][1], r[1][1], r[2][1]),
            Vec3::new(r[0][2], r[1][2], r[2][2]),
        )
    }

    /// `[s·R | t]`, 3×4 row-major (the place kernel's push constants).
    pub fn matrix(&self) -> [f32; 12] {
        let mut m = [0.0; 12];
        for row in 0..3 {
            for col in 0..3 {
                m[4 * row + col] = self.scale * self.rotation[row][col];
            }
            m[4 * row + 3] = self.translation[row];
        }
        m
    }

    /// A world point in the avatar's frame: `Rᵀ(x − t) / s`.
    pub fn to_avatar(&self, x: Vec3) -> Vec3 {
        self.rotation_matrix().transpose() * (x - Vec3::from(self.translation)) / self.scale
    }

    /// A world direction in the avatar's frame, unit length: `normalize(Rᵀ d)`.
    pub fn direction_to_avatar(&self, d: Vec3) -> Vec3 {
        (self.rotation_matrix().transpose() * d).normalize()
    }

    /// The camera that sees the avatar at this placement as `camera` sees it at the identity
    /// placement, rescaled to a rigid pose: world-to-camera `s·W·M⁻¹` (so `M = [sR | t]` and a
    /// render through it of the placed avatar is the same image).
    pub fn follow(&self, camera: &Camera) -> Camera {
        let w = &camera.world_to_camera;
        let (r, s) = (self.rotation, f64::from(self.scale));
        let t = self.translation.map(f64::from);
        let mut out = camera.clone();
        // W·M⁻¹ with M⁻¹(x) = Rᵀ(x − t)/s; times s: rows of W's rotation times Rᵀ, and
        // translation s·t_W − W_R·Rᵀ·t.
        for (row, w_row) in out.world_to_camera.iter_mut().zip(w).take(3) {
            let turned: [f64; 3] =
                std::array::from_fn(|j| (0..3).map(|k| f64::from(w_row[k]) * f64::from(r[j][k])).sum());
            for (o, v) in row.iter_mut().zip(turned) {
                *o = v as f32;
            }
            let moved: f64 = turned.iter().zip(t).map(|(a, b)| a * b).sum();
            row[3] = (s * f64::from(w_row[3]) - moved) as f32;
        }
        out
    }
}
