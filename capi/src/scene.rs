//! Several renderers' avatars splatted together in one frame, overlapping per pixel by depth.

use std::ffi::c_void;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use avatar::camera::Camera;
use avatar::{Member, Renderer, Scene};
use engine::ash::vk::{self, Handle};
use engine::HostRecording;

use crate::context::{Shared, TxavContext};
use crate::io::{FrameIo, Role, TxavDepthConvention};
use crate::renderer::{destroy, incomplete_unless, TxavRenderer};
use crate::status::{array, guard, invalid, non_null, object, object_mut, put, Failure};
use crate::targets::{plane, set_camera, set_convention, set_depth_values, set_image, Host};
use crate::TxavStatus;

/// Tile-bin intersections a scene starts with per Gaussian (the training default; the bins
/// grow on overflow, [`TxavStatus::TXAV_INCOMPLETE`]).
const INTERSECTIONS_PER_GAUSSIAN: f32 = 8.0;

/// Scene frames recorded in this process: the id a frame's renderers are marked with.
static FRAMES: AtomicU64 = AtomicU64::new(1);

/// One splatting of several renderers' avatars, with its camera and its own outputs.
#[derive(Debug)]
pub struct TxavScene {
    shared: Arc<Shared>,
    scene: Scene,
    max_gaussians: usize,
    camera: Option<Camera>,
    io: FrameIo,
    /// The recorded frame and its id, until [`txav_scene_completed`].
    pending: Option<(HostRecording, u64)>,
}

impl Host for TxavScene {
    const NAME: &'static str = "scene";
    type Target = Scene;
    fn target(&self) -> &Scene {
        &self.scene
    }
    fn parts(&mut self) -> (&mut Scene, &mut FrameIo) {
        (&mut self.scene, &mut self.io)
    }
    fn keep_camera(&mut self, c: Camera) -> Result<(), Failure> {
        if !(c.fx.is_finite() && c.fy.is_finite() && c.fx > 0.0 && c.fy > 0.0) {
            return Err(invalid(format!("focal lengths fx = {}, fy = {} must be finite and positive", c.fx, c.fy)));
        }
        if !(c.cx.is_finite() && c.cy.is_finite()) || c.world_to_camera.iter().flatten().any(|x| !x.is_finite()) {
            return Err(invalid("the principal point and world-to-camera matrix must be finite"));
        }
        self.camera = Some(c);
        Ok(())
    }
}

/// A scene of `width × height` on `ctx` for up to `max_gaussians` Gaussians in all (the sum of
/// its members' `txav_avatar_gaussian_count`), its image over `background` (3
/// floats, linear RGB). Allocates once and uploads (the host's queue).
///
/// # Safety
/// `ctx` must be live, `background` hold 3 floats, `out` writable.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_create(
    ctx: *const TxavContext,
    width: u32,
    height: u32,
    max_gaussians: u32,
    background: *const f32,
    out: *mut *mut TxavScene,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live context and 3 readable floats.
        let (ctx, background) = unsafe { (object(ctx, "ctx")?, array::<3>(background, "background")?) };
        non_null(out, "out")?;
        let max_gaussians = max_gaussians as usize;
        let scene = Scene::new(&ctx.shared.ctx, width, height, max_gaussians, INTERSECTIONS_PER_GAUSSIAN, background)?;
        let shared = Arc::clone(&ctx.shared);
        let boxed =
            Box::new(TxavScene { shared, scene, max_gaussians, camera: None, io: FrameIo::default(), pending: None });
        // SAFETY: `out` is non-null and writable.
        unsafe { put(out, Box::into_raw(boxed)) };
        Ok(())
    })
}

/// Destroys a scene. A frame recorded but not completed must have finished on the GPU or never
/// have been submitted (its resources are released here); its renderers then stay marked as in
/// that frame and can only be destroyed: complete a scene's frame before destroying it.
///
/// # Safety
/// `scene` must be null or a scene from [`txav_scene_create`] not yet destroyed.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_destroy(scene: *mut TxavScene) {
    // SAFETY: made by Box::into_raw in txav_scene_create, as the caller guarantees.
    unsafe { destroy(scene, "txav_scene_destroy", |s| s.pending.take().map(|(recording, _)| recording)) }
}

/// Sets the scene's camera, as `txav_renderer_set_camera` does a renderer's (the
/// scene's image size). The members' own cameras are not used in a scene.
///
/// # Safety
/// `scene` must be live; `k` must hold 9 floats and `world_to_camera` 16.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_set_camera(
    scene: *mut TxavScene,
    k: *const f32,
    world_to_camera: *const f32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_camera(scene, k, world_to_camera) }
}

/// The `count` distinct renderers at `renderers`.
///
/// # Safety
/// `renderers` must hold `count` pointers, each null or a live renderer used by no other call.
unsafe fn members<'a>(renderers: *const *mut TxavRenderer, count: u32) -> Result<Vec<&'a mut TxavRenderer>, Failure> {
    if count == 0 {
        return Ok(Vec::new());
    }
    non_null(renderers, "renderers")?;
    // SAFETY: non-null; the caller guarantees `count` pointers.
    let pointers = unsafe { std::slice::from_raw_parts(renderers, count as usize) };
    for (k, &p) in pointers.iter().enumerate() {
        non_null(p, &format!("renderers[{k}]"))?;
        if let Some(j) = pointers[..k].iter().position(|&q| q == p) {
            return Err(invalid(format!("renderers[{k}] is renderers[{j}] again: each renderer once")));
        }
    }
    // SAFETY: live (the caller), non-null and distinct (above): one exclusive borrow each.
    Ok(pointers.iter().map(|&p| unsafe { &mut *p }).collect())
}

/// Records one frame of the `count` renderers at `renderers` (each once, of the scene's size and
/// context) into the host's command buffer, as `txav_renderer_record` records one
/// renderer's: each contributes the pose last set (tracked mesh or FLAME parameters) and its
/// placement; the scene's camera, host depth and targets are used (the renderers' are not).
/// Every renderer is checked before anything is recorded. Until [`txav_scene_completed`] the
/// renderers are in the scene's frame: they refuse records of their own.
///
/// # Safety
/// `scene` and each renderer must be live and used by no other call (no other thread records
/// a member meanwhile); `command_buffer` as for `txav_renderer_record`.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_record(
    scene: *mut TxavScene,
    renderers: *const *mut TxavRenderer,
    count: u32,
    command_buffer: *mut c_void,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live scene used by no other call.
        let s = unsafe { object_mut(scene, "scene")? };
        non_null(command_buffer, "command_buffer")?;
        if s.pending.is_some() {
            return Err(invalid(
                "the previous scene frame was not completed: call txav_scene_completed after its fence",
            ));
        }
        let TxavScene { shared, scene, max_gaussians, camera, io, pending } = s;
        let camera = camera.as_ref().ok_or_else(|| invalid("no camera: call txav_scene_set_camera first"))?;
        // SAFETY: the caller guarantees `count` live renderers used by no other call.
        let mut rs = unsafe { members(renderers, count)? };
        if rs.is_empty() {
            return Err(invalid("no renderers: a scene frame has at least one"));
        }
        let mut total = 0;
        for (k, r) in rs.iter().enumerate() {
            let member = |Failure(status, m): Failure| Failure(status, format!("renderers[{k}]: {m}"));
            if !Arc::ptr_eq(&r.loaded.shared, shared) {
                return Err(member(invalid("of another context than the scene")));
            }
            r.ready().map_err(member)?;
            if r.renderer.size() != scene.size() {
                let (a, b) = (r.renderer.size(), scene.size());
                return Err(member(invalid(format!("the renderer is {}×{}, the scene {}×{}", a.0, a.1, b.0, b.1))));
            }
            let posed = r.posed.as_ref().ok_or_else(|| {
                member(invalid("no pose: call txav_renderer_set_pose or txav_renderer_set_flame first"))
            })?;
            posed.check(&r.renderer, &r.loaded.avatar, camera).map_err(member)?;
            total += r.loaded.avatar.gaussians();
        }
        if total > *max_gaussians {
            return Err(invalid(format!(
                "the renderers have {total} Gaussians; the scene was made for {max_gaussians}"
            )));
        }
        // One splatting has one antialiasing: the scene takes its members' (the scene refuses
        // members that disagree), so a host need not know how each avatar was trained.
        let antialias = rs[0].loaded.avatar.file().config.antialias;
        if rs.iter().all(|r| r.loaded.avatar.file().config.antialias == antialias) {
            scene.set_antialias(&shared.ctx, antialias)?;
        }
        let cmd = vk::CommandBuffer::from_raw(command_buffer as u64);
        // SAFETY: the caller guarantees a recording command buffer of this device and family.
        let mut rec = unsafe { shared.ctx.recorder_for_host(cmd)? };
        io.record_inputs(scene, &mut rec)?;
        let mut frame: Vec<Member<'_>> = Vec::with_capacity(rs.len());
        for r in rs.iter_mut() {
            let TxavRenderer { loaded, renderer, posed, .. } = &mut **r;
            let pose = posed.as_ref().expect("checked above").pose();
            frame.push(Member { avatar: &loaded.avatar, renderer, pose });
        }
        scene.record(&mut rec, camera, &mut frame)?;
        drop(frame);
        io.record_outputs(scene, &mut rec)?;
        let id = FRAMES.fetch_add(1, Ordering::Relaxed);
        *pending = Some((rec.finish_external(), id));
        io.recorded();
        rs.iter_mut().for_each(|r| r.in_scene = Some(id));
        Ok(())
    })
}

/// After the host's fence of the submission holding the scene's frame signalled: releases the
/// frame's resources and its renderers (`renderers`, `count`: every renderer of the frame not
/// destroyed since, in any order) and reads whether it was complete. `TXAV_INCOMPLETE`: the
/// frame overflowed the tile bins, which were grown; record it again. Refused (nothing
/// released) without a pending frame or with a renderer that is not in it.
///
/// # Safety
/// `scene` and each renderer must be live and used by no other call; the submission must have
/// completed.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_completed(
    scene: *mut TxavScene,
    renderers: *const *mut TxavRenderer,
    count: u32,
) -> TxavStatus {
    let mut complete = true;
    let status = guard(|| {
        // SAFETY: the caller guarantees a live scene used by no other call.
        let s = unsafe { object_mut(scene, "scene")? };
        let id = s.pending.as_ref().map(|p| p.1).ok_or_else(|| {
            invalid("nothing pending: no scene frame was recorded since the last txav_scene_completed")
        })?;
        // SAFETY: the caller guarantees `count` live renderers used by no other call.
        let mut rs = unsafe { members(renderers, count)? };
        if let Some(k) = rs.iter().position(|r| r.in_scene != Some(id)) {
            return Err(invalid(format!("renderers[{k}] is not in the scene's pending frame")));
        }
        let (recording, _) = s.pending.take().expect("checked above");
        // SAFETY: the caller guarantees the submission completed.
        let timings = unsafe { recording.completed() };
        let mut released: Vec<&mut Renderer> = rs
            .iter_mut()
            .map(|r| {
                r.in_scene = None;
                &mut r.renderer
            })
            .collect();
        complete = s.scene.finish(&s.shared.ctx, &mut released)?;
        timings?;
        Ok(())
    });
    incomplete_unless(status, complete)
}

/// The scene's image over its background, planar `[3][H][W]` (`txav_renderer_image_buffer`).
/// This and the scene's other buffers are stable for the scene's life; 0 for a null scene.
///
/// # Safety
/// `scene` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_image_buffer(scene: *const TxavScene) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(scene, 0) }
}

/// The scene's premultiplied RGBA, planar `[4][H][W]` (`txav_renderer_rgba_buffer`).
///
/// # Safety
/// `scene` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_rgba_buffer(scene: *const TxavScene) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(scene, 1) }
}

/// The scene's expected view depth `[H][W]` (`txav_renderer_depth_buffer`).
///
/// # Safety
/// `scene` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_depth_buffer(scene: *const TxavScene) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(scene, 2) }
}

/// The scene's host depth `[H][W]` (`txav_renderer_host_depth_buffer`).
///
/// # Safety
/// `scene` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_host_depth_buffer(scene: *const TxavScene) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(scene, 3) }
}

/// `txav_renderer_set_depth_convention` for the scene.
///
/// # Safety
/// `scene` must be live.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_set_depth_convention(
    scene: *mut TxavScene,
    kind: TxavDepthConvention,
    near: f32,
    far: f32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_convention(scene, kind, near, far) }
}

/// `txav_renderer_set_depth_values` for the scene.
///
/// # Safety
/// `scene` must be live and `values` hold `count` readable floats.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_set_depth_values(
    scene: *mut TxavScene,
    values: *const f32,
    count: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_depth_values(scene, values, count) }
}

/// `txav_renderer_set_depth_image` for the scene.
///
/// # Safety
/// As `txav_renderer_set_depth_image`, for the scene.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_set_depth_image(
    scene: *mut TxavScene,
    image: u64,
    format: i32,
    layout: i32,
    width: u32,
    height: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_image(scene, Role::HostDepth, image, format, layout, width, height) }
}

/// `txav_renderer_set_color_target` for the scene.
///
/// # Safety
/// As `txav_renderer_set_color_target`, for the scene.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_set_color_target(
    scene: *mut TxavScene,
    image: u64,
    format: i32,
    layout: i32,
    width: u32,
    height: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_image(scene, Role::Color, image, format, layout, width, height) }
}

/// `txav_renderer_set_depth_target` for the scene.
///
/// # Safety
/// As `txav_renderer_set_depth_target`, for the scene.
#[no_mangle]
pub unsafe extern "C" fn txav_scene_set_depth_target(
    scene: *mut TxavScene,
    image: u64,
    format: i32,
    layout: i32,
    width: u32,
    height: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_image(scene, Role::Depth, image, format, layout, width, height) }
}
