//! A renderer of one avatar: its pose (a tracked mesh or FLAME parameters), camera and
//! placement, and its frames recorded into the host's command buffers.

use std::ffi::c_void;
use std::sync::Arc;

use avatar::camera::Camera;
use avatar::model::EXPRESSION_LEN;
use avatar::{Avatar, DrivenInput, FlameDrive, FrameInput, Placement, Pose, Renderer};
use data::flame::FlameFrame;
use engine::ash::vk::{self, Handle};
use engine::HostRecording;

use crate::avatar::{Loaded, TxavAvatar};
use crate::io::FrameIo;
use crate::status::{array, floats, guard, invalid, non_null, object, object_mut, put, quiet, set_error, Failure};
use crate::targets::set_camera;
use crate::TxavStatus;

/// What poses a renderer's next frame.
#[derive(Debug)]
pub(crate) enum Posed {
    /// A tracked mesh and its codes `[expression, pose, emotion]`.
    Tracked { vertices: Vec<[f32; 3]>, codes: [Vec<f32>; 3] },
    /// FLAME parameters through the avatar's drive, and the emotion code.
    Driven { drive: Arc<FlameDrive>, flame: FlameFrame, emotion: Vec<f32> },
}

impl Posed {
    /// The pose as a scene member takes it.
    pub fn pose(&self) -> Pose<'_> {
        match self {
            Posed::Tracked { vertices, codes: [expression, pose, emotion] } => {
                Pose::Tracked { vertices, expression, pose, emotion }
            }
            Posed::Driven { drive, flame, emotion } => Pose::Driven { drive, flame, emotion },
        }
    }

    /// Refuses what `renderer` would refuse of this pose seen by `camera`, before anything is
    /// recorded (the record checks again, but after the host depth's copy).
    pub fn check(&self, renderer: &Renderer, avatar: &Avatar, camera: &Camera) -> Result<(), Failure> {
        match self {
            Posed::Tracked { vertices, codes: [expression, pose, emotion] } => {
                renderer.check(avatar, &FrameInput { vertices, expression, pose, emotion, camera })?
            }
            Posed::Driven { drive, flame, emotion } => {
                drive.pack(flame)?;
                renderer.check_codes([&driven_expression(flame), &flame.pose_code(), emotion])?;
                renderer.check_camera(camera)?;
            }
        }
        Ok(())
    }
}

/// The expression code a FLAME frame gives the decoders (its first 100 coefficients).
fn driven_expression(flame: &FlameFrame) -> Vec<f32> {
    flame.expr.iter().take(EXPRESSION_LEN).map(|&x| x as f32).collect()
}

/// A renderer of one avatar at one image size, with the frame inputs last set.
#[derive(Debug)]
pub struct TxavRenderer {
    pub(crate) loaded: Arc<Loaded>,
    pub(crate) renderer: Renderer,
    pub(crate) posed: Option<Posed>,
    pub(crate) camera: Option<Camera>,
    pub(crate) io: FrameIo,
    pending: Option<HostRecording>,
    /// The scene frame this renderer's Gaussians were last recorded into, until its completion.
    pub(crate) in_scene: Option<u64>,
}

impl TxavRenderer {
    /// Refuses a record while a frame of this renderer is pending.
    pub(crate) fn ready(&self) -> Result<(), Failure> {
        if self.pending.is_some() {
            return Err(invalid("the previous frame was not completed: call txav_renderer_completed after its fence"));
        }
        if self.in_scene.is_some() {
            return Err(invalid(
                "the renderer is in a scene frame not yet completed: call txav_scene_completed after its fence",
            ));
        }
        Ok(())
    }
}

/// Allocates a renderer of `avatar` at `width × height` and uploads its decoder parameters
/// (the host's queue).
///
/// # Safety
/// `avatar` must be a live avatar and `out` writable.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_create(
    avatar: *const TxavAvatar,
    width: u32,
    height: u32,
    out: *mut *mut TxavRenderer,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live avatar.
        let a = unsafe { object(avatar, "avatar")? };
        non_null(out, "out")?;
        let renderer = Renderer::new(&a.loaded.shared.ctx, &a.loaded.avatar, width, height)?;
        let boxed = Box::new(TxavRenderer {
            loaded: Arc::clone(&a.loaded),
            renderer,
            posed: None,
            camera: None,
            io: FrameIo::default(),
            pending: None,
            in_scene: None,
        });
        // SAFETY: `out` is non-null and writable.
        unsafe { put(out, Box::into_raw(boxed)) };
        Ok(())
    })
}

/// Destroys a renderer. A frame recorded but not yet completed must have finished on the GPU
/// (the host waited for its fence) or never have been submitted: its resources are released
/// here as [`txav_renderer_completed`] would, without reading the frame. A renderer of a scene
/// frame not yet completed may be destroyed too: the scene's recording keeps what it uses.
///
/// # Safety
/// `renderer` must be null or a renderer from [`txav_renderer_create`] not yet destroyed; the
/// submission of a frame recorded but not completed must have completed, or not be made.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_destroy(renderer: *mut TxavRenderer) {
    // SAFETY: made by Box::into_raw in txav_renderer_create, as the caller guarantees.
    unsafe { destroy(renderer, "txav_renderer_destroy", |r| r.pending.take()) }
}

/// Drops the object at `p` (made by `Box::into_raw`; null: nothing) after releasing the frame
/// `pending` takes out of it, if any, a failure of which is left as `call`'s message. Dropped
/// instead, a recording would leak its frame (command pool, query pool, descriptors) and keep
/// the device's allocator alive: the host's vkDestroyDevice would then find live objects.
///
/// # Safety
/// `p` must be null or such an object not yet destroyed; the submission of a pending frame must
/// have completed, or not be made.
pub(crate) unsafe fn destroy<T>(p: *mut T, call: &str, pending: impl FnOnce(&mut T) -> Option<HostRecording>) {
    if p.is_null() {
        return;
    }
    // SAFETY: made by Box::into_raw and destroyed once, as the caller guarantees.
    let mut object = unsafe { Box::from_raw(p) };
    quiet((), move || {
        if let Some(recording) = pending(&mut object) {
            // SAFETY: the caller guarantees the submission completed or will not be made.
            if let Err(e) = unsafe { recording.completed() } {
                set_error(&format!("{call}: releasing the pending frame: {e}"));
            }
        }
        drop(object);
    });
}

/// Sets the next frame's tracked mesh (`vertex_count × 3` floats, the template's vertex order)
/// and codes: FLAME expression (≤ 100), pose (≤ 15) and emotion (≤ 128), zero-padded
/// (`txav_avatar_code_sizes`). Checked here; a refused pose leaves the previous one.
/// Replaces a pose set by [`txav_renderer_set_flame`].
///
/// # Safety
/// `renderer` must be live; each array must hold its count of floats (null with count 0).
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn txav_renderer_set_pose(
    renderer: *mut TxavRenderer,
    vertices: *const f32,
    vertex_count: u32,
    expression: *const f32,
    expression_len: u32,
    pose: *const f32,
    pose_len: u32,
    emotion: *const f32,
    emotion_len: u32,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live renderer used by no other call.
        let r = unsafe { object_mut(renderer, "renderer")? };
        let floats3 = vertex_count.checked_mul(3).ok_or_else(|| invalid("vertex_count overflows"))?;
        // SAFETY: the caller guarantees each count of readable floats.
        let (flat, codes) = unsafe {
            (
                floats(vertices, floats3, "vertices")?,
                [
                    floats(expression, expression_len, "expression")?,
                    floats(pose, pose_len, "pose")?,
                    floats(emotion, emotion_len, "emotion")?,
                ],
            )
        };
        let mesh: Vec<[f32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        r.renderer.check_pose(&r.loaded.avatar, &mesh, codes)?;
        r.posed = Some(Posed::Tracked { vertices: mesh, codes: codes.map(<[f32]>::to_vec) });
        Ok(())
    })
}

/// Sets the next frame's pose by FLAME parameters (axis-angle radians, translation in the
/// model's units; float32, taken as the FLAME file's float64 values): `expression` (at most the
/// FLAME model's expression count; zero-padded), the global `rotation`, `neck` and `jaw`
/// rotations (3 each), `eyes` (6: left then right), `translation` (3), and the emotion code
/// (≤ 128). The avatar keeps its own FLAME identity (shape, static offset); the mesh is skinned
/// on the GPU inside the frame's recording; the decoders see the first 100 expression
/// coefficients and the 15 rotations as their expression and pose codes.
///
/// Needs the context's FLAME model (`txav_context_load_flame`) and an avatar with a
/// FLAME identity (`txav_avatar_has_flame_identity`); a model of another topology than
/// the avatar's template (vertex count, faces) is refused naming both. The first call for an
/// avatar (and the first after another model was loaded) bakes the avatar's identity into the
/// model and uploads it: one submission on the host's queue, shared by every renderer of the
/// avatar. Checked here; a refused call leaves the previous pose. Replaces a pose set by
/// [`txav_renderer_set_pose`].
///
/// # Safety
/// `renderer` must be live; `expression` and `emotion` must hold their counts of floats (null
/// with count 0); `rotation`, `neck`, `jaw` and `translation` 3 floats each, `eyes` 6.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn txav_renderer_set_flame(
    renderer: *mut TxavRenderer,
    expression: *const f32,
    expression_len: u32,
    rotation: *const f32,
    neck: *const f32,
    jaw: *const f32,
    eyes: *const f32,
    translation: *const f32,
    emotion: *const f32,
    emotion_len: u32,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live renderer used by no other call.
        let r = unsafe { object_mut(renderer, "renderer")? };
        let wide = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        let three = |v: [f32; 3]| v.map(f64::from);
        // SAFETY: the caller guarantees each count of readable floats.
        let (flame, emotion) = unsafe {
            (
                FlameFrame {
                    expr: wide(floats(expression, expression_len, "expression")?),
                    rotation: three(array(rotation, "rotation")?),
                    neck: three(array(neck, "neck")?),
                    jaw: three(array(jaw, "jaw")?),
                    eyes: array::<6>(eyes, "eyes")?.map(f64::from),
                    translation: three(array(translation, "translation")?),
                },
                floats(emotion, emotion_len, "emotion")?.to_vec(),
            )
        };
        let drive = r.loaded.drive()?;
        drive.pack(&flame)?;
        r.renderer.check_codes([&driven_expression(&flame), &flame.pose_code(), &emotion])?;
        r.posed = Some(Posed::Driven { drive, flame, emotion });
        Ok(())
    })
}

/// Sets the camera: OpenCV intrinsics `k` (row-major 3×3, `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`,
/// pixels of the renderer's image, pixel centres at `j + ½`) and `world_to_camera` (row-major
/// 4×4, x right, y down, z forward; finite, last row exactly `[0, 0, 0, 1]`).
/// `txav_avatar_camera` gives the training cameras in this form.
///
/// # Safety
/// `renderer` must be live; `k` must hold 9 floats and `world_to_camera` 16.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_camera(
    renderer: *mut TxavRenderer,
    k: *const f32,
    world_to_camera: *const f32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_camera(renderer, k, world_to_camera) }
}

/// Places the avatar in the host's world for the next frames (alone or in a scene): the
/// similarity `x ↦ scale·R·x + translation` with `rotation` R row-major 3×3 (orthonormal with
/// determinant 1 within 1e-4), `translation` 3 floats and `scale` > 0, all finite. The avatar's
/// view-dependent colour is that of the camera seen from the avatar's own frame. Refused (NaN,
/// a scale that is not positive, a matrix that is not a rotation: pass the scale separately)
/// with the message; a refused placement leaves the previous one. The default is the identity.
///
/// # Safety
/// `renderer` must be live; `rotation` must hold 9 floats and `translation` 3.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_placement(
    renderer: *mut TxavRenderer,
    rotation: *const f32,
    translation: *const f32,
    scale: f32,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live renderer used by no other call.
        let r = unsafe { object_mut(renderer, "renderer")? };
        // SAFETY: the caller guarantees 9 and 3 readable floats.
        let (m, translation) = unsafe { (array::<9>(rotation, "rotation")?, array::<3>(translation, "translation")?) };
        let rotation = [[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]];
        r.renderer.set_placement(Placement { rotation, translation, scale })?;
        Ok(())
    })
}

/// Records the frame (the pose, camera and placement last set) into the host's command buffer,
/// which must be recording: first the host depth's upload or copy when one is set
/// (`txav_renderer_set_depth_*`), then the frame, then the copies into the host's images
/// (`txav_renderer_set_*_target`). The outputs are in the renderer's buffers
/// (`txav_renderer_image_buffer` and the others) and images once the host's submission
/// completed.
///
/// Barriers: the recorded commands begin with a global memory barrier (all commands: memory
/// writes → memory reads and writes), so host commands recorded before them in the same
/// command buffer (say, a copy into `txav_renderer_host_depth_buffer` or an image's
/// layout transition) need no barrier of their own against the frame; commands after them
/// need the host's barrier (compute-shader and transfer writes → its reads) and its image
/// layout transitions.
///
/// Refused (nothing recorded) without a pose or camera, or with a frame of this renderer still
/// pending (its own or a scene's). A `TXAV_GPU` failure (out of memory for an upload) may leave
/// part of the frame in the command buffer: reset it rather than submit it.
///
/// # Safety
/// `renderer` must be live; `command_buffer` a `VkCommandBuffer` of the context's device and
/// queue family in the recording state, used by no other thread during the call; images set
/// as the host depth or as targets must be what their setters require.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_record(renderer: *mut TxavRenderer, command_buffer: *mut c_void) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live renderer used by no other call.
        let r = unsafe { object_mut(renderer, "renderer")? };
        non_null(command_buffer, "command_buffer")?;
        r.ready()?;
        let TxavRenderer { loaded, renderer, posed, camera, io, pending, .. } = r;
        let camera = camera.as_ref().ok_or_else(|| invalid("no camera: call txav_renderer_set_camera first"))?;
        let posed = posed
            .as_ref()
            .ok_or_else(|| invalid("no pose: call txav_renderer_set_pose or txav_renderer_set_flame first"))?;
        // Checked before the recorder touches the host's command buffer.
        posed.check(renderer, &loaded.avatar, camera)?;
        let cmd = vk::CommandBuffer::from_raw(command_buffer as u64);
        // SAFETY: the caller guarantees a recording command buffer of this device and family.
        let mut rec = unsafe { loaded.shared.ctx.recorder_for_host(cmd)? };
        io.record_inputs(renderer, &mut rec)?;
        let avatar = &loaded.avatar;
        match posed {
            Posed::Tracked { vertices, codes: [expression, pose, emotion] } => {
                renderer.record(&mut rec, avatar, &FrameInput { vertices, expression, pose, emotion, camera })?
            }
            Posed::Driven { drive, flame, emotion } => {
                renderer.record_driven(&mut rec, avatar, drive, &DrivenInput { flame, emotion, camera })?
            }
        }
        io.record_outputs(renderer, &mut rec)?;
        *pending = Some(rec.finish_external());
        io.recorded();
        Ok(())
    })
}

/// After the host's fence of the submission holding the recorded frame signalled: releases the
/// frame's resources and reads whether it was complete. `TXAV_INCOMPLETE`: the frame
/// overflowed the tile bins, which were grown; record it again. `TXAV_INVALID_ARGUMENT`
/// ("nothing pending") when no frame was recorded since the last completion. Does not use the
/// queue.
///
/// # Safety
/// `renderer` must be live, and the submission of its last recording must have completed.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_completed(renderer: *mut TxavRenderer) -> TxavStatus {
    let mut complete = true;
    let status = guard(|| {
        // SAFETY: the caller guarantees a live renderer used by no other call.
        let r = unsafe { object_mut(renderer, "renderer")? };
        if r.in_scene.is_some() {
            return Err(invalid("the renderer's last frame was a scene's: call txav_scene_completed"));
        }
        let recording = r
            .pending
            .take()
            .ok_or_else(|| invalid("nothing pending: no frame was recorded since the last txav_renderer_completed"))?;
        // SAFETY: the caller guarantees the submission completed.
        let timings = unsafe { recording.completed() };
        // Finished even when the timestamps were unreadable: the frame is done either way, and
        // the renderer would otherwise refuse every later record as still in flight.
        complete = r.renderer.finish(&r.loaded.shared.ctx)?;
        timings?;
        Ok(())
    });
    incomplete_unless(status, complete)
}

/// `status`, or `TXAV_INCOMPLETE` (with its message) for a successful completion of a frame
/// that overflowed its bins.
pub(crate) fn incomplete_unless(status: TxavStatus, complete: bool) -> TxavStatus {
    match (status, complete) {
        (TxavStatus::TXAV_OK, false) => {
            set_error("the frame overflowed the tile bins, which were grown: record it again");
            TxavStatus::TXAV_INCOMPLETE
        }
        _ => status,
    }
}
