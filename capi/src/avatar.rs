//! A loaded avatar, what a host reads of its file, and its FLAME drive.

use std::ffi::{c_char, CString};
use std::path::Path;
use std::sync::{Arc, Mutex};

use avatar::camera::{project_camera, Camera};
use avatar::model::{EMOTION_LEN, EXPRESSION_LEN, POSE_LEN};
use avatar::{Avatar, FlameDrive};
use data::flame::FlameFile;

use crate::context::{utf8_path, Shared, TxavContext};
use crate::status::{guard, invalid, non_null, object, put, quiet, Failure, TxavStatus};

/// What an avatar's renderers share with it.
#[derive(Debug)]
pub(crate) struct Loaded {
    pub shared: Arc<Shared>,
    pub avatar: Avatar,
    /// The training cameras' ids, for [`txav_avatar_camera_id`].
    ids: Vec<CString>,
    /// The drive baked from the context's FLAME model, and that model.
    drive: Mutex<Option<(Arc<FlameFile>, Arc<FlameDrive>)>>,
}

impl Loaded {
    /// The drive of this avatar from the context's FLAME model: baked and uploaded (one
    /// submission on the host's queue) the first time, and again after another model was loaded.
    pub fn drive(&self) -> Result<Arc<FlameDrive>, Failure> {
        let model = self
            .shared
            .flame()
            .ok_or_else(|| invalid("no FLAME model: call txav_context_load_flame on the avatar's context first"))?;
        let mut cached = self.drive.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((from, drive)) = &*cached {
            if Arc::ptr_eq(from, &model) {
                return Ok(Arc::clone(drive));
            }
        }
        let drive = Arc::new(FlameDrive::new(&self.shared.ctx, &self.avatar, &model)?);
        *cached = Some((model, Arc::clone(&drive)));
        Ok(drive)
    }
}

/// A loaded avatar.
#[derive(Debug)]
pub struct TxavAvatar {
    pub(crate) loaded: Arc<Loaded>,
}

/// Loads and checks an avatar file (UTF-8 path) and uploads its tables (the host's queue).
///
/// # Safety
/// `ctx` must be a live context, `path` a NUL-terminated string, `out` writable.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_load(
    ctx: *const TxavContext,
    path: *const c_char,
    out: *mut *mut TxavAvatar,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live context and a C string.
        let (ctx, path) = unsafe { (object(ctx, "ctx")?, utf8_path(path)?) };
        non_null(out, "out")?;
        let avatar = Avatar::load(&ctx.shared.ctx, Path::new(path))?;
        let ids = avatar.file().cameras.iter().map(|c| CString::new(c.id.replace('\0', " ")).unwrap_or_default());
        let loaded = Loaded { shared: Arc::clone(&ctx.shared), ids: ids.collect(), avatar, drive: Mutex::new(None) };
        // SAFETY: `out` is non-null and writable.
        unsafe { put(out, Box::into_raw(Box::new(TxavAvatar { loaded: Arc::new(loaded) }))) };
        Ok(())
    })
}

/// Destroys an avatar (renderers made from it keep it alive).
///
/// # Safety
/// `avatar` must be null or an avatar from [`txav_avatar_load`] not yet destroyed.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_destroy(avatar: *mut TxavAvatar) {
    if !avatar.is_null() {
        // SAFETY: made by Box::into_raw in txav_avatar_load, destroyed once.
        quiet((), || drop(unsafe { Box::from_raw(avatar) }));
    }
}

/// `f` of the avatar, or `fallback` for a null one (an accessor that cannot fail).
///
/// # Safety
/// `avatar` must be null or live.
unsafe fn read<T: Copy>(avatar: *const TxavAvatar, fallback: T, f: impl FnOnce(&Loaded) -> T) -> T {
    // SAFETY: null or live, as the caller guarantees.
    quiet(fallback, || unsafe { avatar.as_ref() }.map_or(fallback, |a| f(&a.loaded)))
}

/// `f` of the live avatar written through `outs` (each refused by its name when null, before `f`
/// runs): an accessor that can fail or gives several values.
///
/// # Safety
/// `avatar` must be live and each out pointer writable.
unsafe fn write<T, const K: usize>(
    avatar: *const TxavAvatar,
    outs: [(*mut T, &str); K],
    f: impl FnOnce(&Loaded) -> Result<[T; K], Failure>,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live avatar.
        let a = unsafe { object(avatar, "avatar")? };
        for &(out, name) in &outs {
            non_null(out, name)?;
        }
        for ((out, _), value) in outs.into_iter().zip(f(&a.loaded)?) {
            // SAFETY: checked non-null; writable as the caller guarantees.
            unsafe { put(out, value) };
        }
        Ok(())
    })
}

/// Vertices per mesh of the avatar's template (0 for a null avatar).
///
/// # Safety
/// `avatar` must be null or a live avatar.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_vertex_count(avatar: *const TxavAvatar) -> u32 {
    // SAFETY: as the caller guarantees.
    unsafe { read(avatar, 0, |a| a.avatar.vertices() as u32) }
}

/// Gaussians the avatar splats per frame: what a scene of it takes (`txav_scene_create`'s
/// `max_gaussians` is at least the sum over its members). 0 for a null avatar.
///
/// # Safety
/// `avatar` must be null or a live avatar.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_gaussian_count(avatar: *const TxavAvatar) -> u32 {
    // SAFETY: as the caller guarantees.
    unsafe { read(avatar, 0, |a| a.avatar.gaussians() as u32) }
}

/// The lengths of the codes the avatar's decoders take: FLAME expression (100), pose (15) and
/// emotion (128, or 0 for an avatar trained without the emotion code, which ignores any given).
/// Longer codes are refused by `txav_renderer_set_pose`; shorter ones are zero-padded.
///
/// # Safety
/// `avatar` must be live; each out pointer writable.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_code_sizes(
    avatar: *const TxavAvatar,
    expression: *mut u32,
    pose: *mut u32,
    emotion: *mut u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe {
        write(avatar, [(expression, "expression"), (pose, "pose"), (emotion, "emotion")], |a| {
            let eta = if a.avatar.file().config.emotion_code { EMOTION_LEN } else { 0 };
            Ok([EXPRESSION_LEN as u32, POSE_LEN as u32, eta as u32])
        })
    }
}

/// Whether the avatar's file carries its subject's FLAME identity, so that
/// `txav_renderer_set_flame` can pose it (false for a null avatar).
///
/// # Safety
/// `avatar` must be null or a live avatar.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_has_flame_identity(avatar: *const TxavAvatar) -> bool {
    // SAFETY: as the caller guarantees.
    unsafe { read(avatar, false, |a| a.avatar.file().flame.is_some()) }
}

/// The training resolution divisor (the file's cameras are at the dataset's resolution, the
/// avatar was trained at theirs over this); 0 for a null avatar.
///
/// # Safety
/// `avatar` must be null or a live avatar.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_downscale(avatar: *const TxavAvatar) -> u32 {
    // SAFETY: as the caller guarantees.
    unsafe { read(avatar, 0, |a| a.avatar.file().downscale) }
}

/// The image size the avatar was trained at: the first training camera's over the downscale
/// (integer division). `TXAV_INVALID_ARGUMENT` for a file without cameras.
///
/// # Safety
/// `avatar` must be live; `width` and `height` writable.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_training_size(
    avatar: *const TxavAvatar,
    width: *mut u32,
    height: *mut u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe {
        write(avatar, [(width, "width"), (height, "height")], |a| {
            let (w, h) = a.avatar.file().training_size().ok_or_else(|| invalid("the avatar file has no cameras"))?;
            Ok([w, h])
        })
    }
}

/// The background colour (linear RGB) the avatar was trained over: what
/// `txav_renderer_image_buffer`'s image is composited on.
///
/// # Safety
/// `avatar` must be live; `rgb` must hold 3 writable floats.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_background(avatar: *const TxavAvatar, rgb: *mut f32) -> TxavStatus {
    // SAFETY: as the caller guarantees (3 writable floats).
    unsafe { write(avatar, [(rgb.cast::<[f32; 3]>(), "rgb")], |a| Ok([a.avatar.file().background])) }
}

/// Training cameras in the file (0 for a null avatar).
///
/// # Safety
/// `avatar` must be null or a live avatar.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_camera_count(avatar: *const TxavAvatar) -> u32 {
    // SAFETY: as the caller guarantees.
    unsafe { read(avatar, 0, |a| a.avatar.file().cameras.len() as u32) }
}

/// The id of training camera `index` (UTF-8, valid as long as the avatar); null for a null
/// avatar or an index past [`txav_avatar_camera_count`].
///
/// # Safety
/// `avatar` must be null or a live avatar.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_camera_id(avatar: *const TxavAvatar, index: u32) -> *const c_char {
    // SAFETY: as the caller guarantees.
    unsafe { read(avatar, std::ptr::null(), |a| a.ids.get(index as usize).map_or(std::ptr::null(), |id| id.as_ptr())) }
}

/// Training camera `index` for an image of `width × height`, as `txav_renderer_set_camera`
/// takes it: `k` (row-major 3×3) and `world_to_camera` (row-major 4×4).
///
/// Intrinsics rule (pixel centres at `j + ½`, continuous coordinates, no half-pixel shift): at
/// the training size ([`txav_avatar_training_size`], `W/d × H/d` for the file's camera of
/// `W × H` and downscale `d`) exactly the camera the avatar was trained with, `fx/d, fy/d, cx/d,
/// cy/d`; at any other size `fx·w/W, fy·h/H, cx·w/W, cy·h/H` (the two agree when `d` divides
/// `W` and `H`). A size of another aspect ratio than the camera's stretches the image.
///
/// # Safety
/// `avatar` must be live; `k` must hold 9 writable floats and `world_to_camera` 16.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_camera(
    avatar: *const TxavAvatar,
    index: u32,
    width: u32,
    height: u32,
    k: *mut f32,
    world_to_camera: *mut f32,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live avatar.
        let a = unsafe { object(avatar, "avatar")? };
        non_null(k, "k")?;
        non_null(world_to_camera, "world_to_camera")?;
        let file = a.loaded.avatar.file();
        let c = file.cameras.get(index as usize).ok_or_else(|| {
            invalid(format!("camera index {index}: the avatar file has {} cameras", file.cameras.len()))
        })?;
        if width == 0 || height == 0 {
            return Err(invalid(format!("image size {width}×{height} has no pixels")));
        }
        let at = camera_at(c, file.downscale, width, height);
        let intrinsics = [at.fx, 0.0, at.cx, 0.0, at.fy, at.cy, 0.0, 0.0, 1.0];
        // SAFETY: checked non-null; 9 and 16 writable floats as the caller guarantees.
        unsafe {
            put(k.cast::<[f32; 9]>(), intrinsics);
            put(world_to_camera.cast::<[[f32; 4]; 4]>(), at.world_to_camera);
        }
        Ok(())
    })
}

/// Camera `c` (at the dataset's resolution; the avatar trained at downscale `d`) for an image of
/// `width × height` ([`txav_avatar_camera`]'s rule).
pub(crate) fn camera_at(c: &Camera, d: u32, width: u32, height: u32) -> Camera {
    if d > 0 && (width, height) == (c.width / d, c.height / d) {
        let p = project_camera(c, d);
        return Camera { fx: p.fx, fy: p.fy, cx: p.cx, cy: p.cy, width, height, ..c.clone() };
    }
    let sx = f64::from(width) / f64::from(c.width.max(1));
    let sy = f64::from(height) / f64::from(c.height.max(1));
    let scaled = |v: f32, s: f64| (f64::from(v) * s) as f32;
    Camera {
        fx: scaled(c.fx, sx),
        fy: scaled(c.fy, sy),
        cx: scaled(c.cx, sx),
        cy: scaled(c.cy, sy),
        width,
        height,
        ..c.clone()
    }
}
