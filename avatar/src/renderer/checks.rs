//! What a [`Renderer`] refuses, before anything is recorded: meshes of another topology,
//! non-finite vertices and codes, codes longer than the model's, cameras of another size or with
//! non-positive or non-finite intrinsics, image sizes past the device's buffer limits.

use engine::Context;

use super::{Avatar, FrameInput, Renderer, MAX_IMAGE_SIDE};
use crate::camera::Camera;
use crate::error::{AvatarError, Result};
use crate::model::{EMOTION_LEN, EXPRESSION_LEN, POSE_LEN};

impl Renderer {
    /// Refuses an input this renderer cannot take, naming what is wrong.
    pub fn check(&self, avatar: &Avatar, input: &FrameInput<'_>) -> Result<()> {
        self.check_pose(avatar, input.vertices, [input.expression, input.pose, input.emotion])?;
        self.check_camera(input.camera)
    }

    /// The mesh and the `[expression, pose, emotion]` codes of [`Renderer::check`].
    pub fn check_pose(&self, avatar: &Avatar, vertices: &[[f32; 3]], codes: [&[f32]; 3]) -> Result<()> {
        let bad = |m: String| Err(AvatarError::Input(m));
        if vertices.len() != avatar.vertices() {
            return bad(format!(
                "the mesh has {} vertices; the avatar's template has {}",
                vertices.len(),
                avatar.vertices()
            ));
        }
        if let Some(k) = vertices.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
            return bad(format!("vertex {k} is not finite: {:?}", vertices[k]));
        }
        self.check_codes(codes)
    }

    /// The `[expression, pose, emotion]` codes: at most the model's lengths, finite.
    pub fn check_codes(&self, codes: [&[f32]; 3]) -> Result<()> {
        let bad = |m: String| Err(AvatarError::Input(m));
        for ((name, len), part) in
            [("expression", EXPRESSION_LEN), ("pose", POSE_LEN), ("emotion", EMOTION_LEN)].into_iter().zip(codes)
        {
            if part.len() > len {
                return bad(format!("the {name} code has {} values; the model takes at most {len}", part.len()));
            }
            if let Some(k) = part.iter().position(|x| !x.is_finite()) {
                return bad(format!("{name}[{k}] is not finite ({})", part[k]));
            }
        }
        Ok(())
    }

    /// The camera of [`Renderer::check`]: this renderer's size, positive finite focal lengths,
    /// a finite principal point and pose.
    pub fn check_camera(&self, c: &Camera) -> Result<()> {
        let bad = |m: String| Err(AvatarError::Input(m));
        if (c.width, c.height) != self.size {
            return bad(format!(
                "camera {} is {}×{}; this renderer renders {}×{}",
                c.id, c.width, c.height, self.size.0, self.size.1
            ));
        }
        if !(c.fx.is_finite() && c.fy.is_finite() && c.fx > 0.0 && c.fy > 0.0) {
            return bad(format!(
                "camera {}: focal lengths fx = {}, fy = {} must be finite and positive",
                c.id, c.fx, c.fy
            ));
        }
        if !(c.cx.is_finite() && c.cy.is_finite()) || c.world_to_camera.iter().flatten().any(|x| !x.is_finite()) {
            return bad(format!("camera {}: the principal point and world-to-camera matrix must be finite", c.id));
        }
        Ok(())
    }
}

/// Refuses a `what` of `width × height` with a side outside `1..=MAX_IMAGE_SIDE`, or whose colour
/// planes (one binding of the rasterizer) pass this device's `maxStorageBufferRange`.
pub(crate) fn check_image_size(ctx: &Context, width: u32, height: u32, what: &str) -> Result<()> {
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(AvatarError::Input(format!(
            "{what} size {width}×{height}: each side must lie in 1..={MAX_IMAGE_SIDE}"
        )));
    }
    let bytes = 3 * 4 * u64::from(width) * u64::from(height);
    let limit = ctx.caps().max_storage_buffer_range;
    if bytes > limit {
        return Err(AvatarError::Input(format!(
            "{what} size {width}×{height}: its colour planes take {bytes} bytes, past this device's \
             maxStorageBufferRange of {limit}"
        )));
    }
    Ok(())
}
