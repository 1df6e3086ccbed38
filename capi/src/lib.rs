//! The C ABI of the TexAvatars runtime (`include/texavatars.h`, generated from this file by
//! cbindgen and checked by the tests): a host that owns its Vulkan instance, device and queue
//! lends them, loads an avatar file, sets a frame's mesh, codes and camera, and records the
//! frame into its own command buffer; after its fence it reports completion and copies the
//! planar float image (`[3][H][W]`, the buffer [`txav_renderer_image_buffer`] names) wherever it
//! wants.
//!
//! Conventions: every call returns a [`TxavStatus`] (or a plain value where it cannot fail);
//! on failure [`txav_last_error`] gives the message (UTF-8, valid until the next call on the
//! same thread). Nothing panics across the boundary: a panic becomes
//! [`TxavStatus::TXAV_INTERNAL`] (in a call without a status, its 0 or nothing, with the
//! message left for [`txav_last_error`]). Objects are reference-counted inside, so they may be
//! destroyed in any order; each `*_destroy` accepts null. A refused call records nothing into
//! the host's command buffer and changes nothing. One frame in flight per renderer: after
//! [`txav_renderer_record`], call [`txav_renderer_completed`] once the host's fence signalled,
//! before the next record.
//!
//! The `unsafe` here is the boundary itself (raw pointers from C); the Vulkan work stays in
//! the engine.

use std::cell::RefCell;
use std::ffi::{c_char, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::Arc;

use avatar::camera::Camera;
use avatar::{Avatar, AvatarError, FrameInput, Renderer};
use engine::ash;
use engine::ash::vk::{self, Handle};
use engine::{Context, ContextOptions, HostRecording, HostVulkan};

/// Result of a call.
#[repr(C)]
#[allow(non_camel_case_types)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TxavStatus {
    /// Success.
    TXAV_OK = 0,
    /// A null pointer, a size or input the avatar cannot take, or a call out of order.
    TXAV_INVALID_ARGUMENT = 1,
    /// The avatar file is missing, unreadable, damaged or of another format version.
    TXAV_BAD_FILE = 2,
    /// The device refused (out of memory, lost device, missing capability).
    TXAV_GPU = 3,
    /// The frame overflowed the tile bins, which were grown: record it again.
    TXAV_INCOMPLETE = 4,
    /// A bug in the library (a panic caught at the boundary).
    TXAV_INTERNAL = 5,
}

/// The host's Vulkan objects, as raw handles; none may be null.
#[repr(C)]
#[derive(Debug)]
pub struct TxavHostVulkan {
    /// The host loader's `vkGetInstanceProcAddr`, cast to a data pointer.
    pub get_instance_proc_addr: *const c_void,
    /// `VkInstance`, created with `VkApplicationInfo::apiVersion` 1.1 or later.
    pub instance: *mut c_void,
    /// `VkPhysicalDevice` that `device` was created on.
    pub physical_device: *mut c_void,
    /// `VkDevice`.
    pub device: *mut c_void,
    /// The family of `queue` (below the physical device's family count): compute with timestamps.
    pub queue_family_index: u32,
    /// `VkQueue` (the engine's own submissions use it; frames recorded for the host do not).
    pub queue: *mut c_void,
}

/// A context on the host's device.
#[derive(Debug)]
pub struct TxavContext {
    ctx: Arc<Context>,
}

/// A loaded avatar.
#[derive(Debug)]
pub struct TxavAvatar {
    ctx: Arc<Context>,
    avatar: Arc<Avatar>,
}

/// A renderer of one avatar at one image size, with the frame inputs last set.
#[derive(Debug)]
pub struct TxavRenderer {
    ctx: Arc<Context>,
    avatar: Arc<Avatar>,
    renderer: Renderer,
    vertices: Vec<[f32; 3]>,
    codes: [Vec<f32>; 3],
    camera: Option<Camera>,
    pending: Option<HostRecording>,
}

struct Failure(TxavStatus, String);

impl From<AvatarError> for Failure {
    fn from(e: AvatarError) -> Self {
        let status = match e {
            AvatarError::Input(_) => TxavStatus::TXAV_INVALID_ARGUMENT,
            AvatarError::Gpu(_) => TxavStatus::TXAV_GPU,
            _ => TxavStatus::TXAV_BAD_FILE,
        };
        Failure(status, e.to_string())
    }
}

impl From<engine::Error> for Failure {
    fn from(e: engine::Error) -> Self {
        Failure(TxavStatus::TXAV_GPU, e.to_string())
    }
}

fn invalid(message: impl Into<String>) -> Failure {
    Failure(TxavStatus::TXAV_INVALID_ARGUMENT, message.into())
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// Sets this thread's message. `try_with` and `try_borrow_mut`, because this runs outside the
/// `catch_unwind` (and may run in a host's thread-local destructor, after ours is gone).
fn set_error(message: &str) {
    let text = CString::new(message.replace('\0', " ")).unwrap_or_default();
    let _ = LAST_ERROR.try_with(|e| e.try_borrow_mut().map(|mut e| *e = text));
}

/// The text of a caught panic.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    let what = panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned());
    format!("internal error: {}", what.unwrap_or_else(|| "a panic".into()))
}

/// Runs `body` for a call that cannot report a status (an accessor or a `*_destroy`): a panic
/// gives `fallback` and leaves its message for [`txav_last_error`].
fn quiet<T>(fallback: T, body: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or_else(|panic| {
        set_error(&panic_message(&*panic));
        // The payload's own drop may panic: leak it rather than abort the host.
        std::mem::forget(panic);
        fallback
    })
}

/// Runs `body`, turning errors and panics into a status and the last-error text.
fn guard(body: impl FnOnce() -> Result<(), Failure>) -> TxavStatus {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {
            set_error("");
            TxavStatus::TXAV_OK
        }
        Ok(Err(Failure(status, message))) => {
            set_error(&message);
            status
        }
        Err(panic) => {
            set_error(&panic_message(&*panic));
            // The payload's own drop may panic: leak it rather than abort the host.
            std::mem::forget(panic);
            TxavStatus::TXAV_INTERNAL
        }
    }
}

fn non_null<T>(p: *const T, name: &str) -> Result<(), Failure> {
    if p.is_null() {
        Err(invalid(format!("argument `{name}` is null")))
    } else {
        Ok(())
    }
}

/// `len` floats at `p` (null with `len` 0 is the empty slice).
///
/// # Safety
/// `p` must point at `len` readable floats unless `len` is 0.
unsafe fn floats<'a>(p: *const f32, len: u32, name: &str) -> Result<&'a [f32], Failure> {
    if len == 0 {
        return Ok(&[]);
    }
    non_null(p, name)?;
    // SAFETY: the caller guarantees `len` readable floats at a non-null `p`.
    Ok(unsafe { std::slice::from_raw_parts(p, len as usize) })
}

/// The message of the last failed call on this thread ("" after a success); valid until the
/// next call on this thread.
#[no_mangle]
pub extern "C" fn txav_last_error() -> *const c_char {
    // Outside this thread's lifetime of thread-locals (a host's TLS destructor): "".
    LAST_ERROR.try_with(|e| e.try_borrow().map(|e| e.as_ptr()).ok()).ok().flatten().unwrap_or(c"".as_ptr())
}

/// The library's version, packed as Vulkan packs versions: `major << 22 | minor << 12 | patch`
/// (`VK_API_VERSION_MAJOR` and friends decode it). The major version is the one in the shared
/// library's SONAME (`libtexavatars_capi.so.MAJOR`).
#[no_mangle]
pub extern "C" fn txav_version() -> u32 {
    VERSION
}

/// [`txav_version`], from the crate's version.
const VERSION: u32 = (number(env!("CARGO_PKG_VERSION_MAJOR")) << 22)
    | (number(env!("CARGO_PKG_VERSION_MINOR")) << 12)
    | number(env!("CARGO_PKG_VERSION_PATCH"));

/// A decimal number at compile time (the `CARGO_PKG_VERSION_*` parts).
const fn number(digits: &str) -> u32 {
    let (bytes, mut i, mut n) = (digits.as_bytes(), 0, 0);
    while i < bytes.len() {
        assert!(bytes[i].is_ascii_digit(), "a version part that is not a number");
        n = n * 10 + (bytes[i] - b'0') as u32;
        i += 1;
    }
    n
}

/// The host's handles as the engine's [`HostVulkan`], refusing what would crash instead of
/// failing: a null handle (the loader and drivers dereference them), a function table with
/// holes (ash fills each hole with a stub that panics, and a panic in an `extern "system"` fn
/// aborts the host: `catch_unwind` cannot stop it), or a queue family the device does not have.
///
/// # Safety
/// Non-null fields must be what [`TxavHostVulkan`] documents.
unsafe fn lend(h: &TxavHostVulkan) -> Result<HostVulkan, Failure> {
    non_null(h.get_instance_proc_addr, "host->get_instance_proc_addr")?;
    non_null(h.instance, "host->instance")?;
    non_null(h.physical_device, "host->physical_device")?;
    non_null(h.device, "host->device")?;
    non_null(h.queue, "host->queue")?;
    // SAFETY: a non-null data pointer the caller made from vkGetInstanceProcAddr.
    let gipa: vk::PFN_vkGetInstanceProcAddr = unsafe { std::mem::transmute(h.get_instance_proc_addr) };
    let raw_instance = vk::Instance::from_raw(h.instance as u64);
    let physical_device = vk::PhysicalDevice::from_raw(h.physical_device as u64);
    let raw_device = vk::Device::from_raw(h.device as u64);

    // SAFETY: the caller's loader entry point, asked for commands of the caller's instance.
    let instance_fn = |name: &CStr| unsafe { gipa(raw_instance, name.as_ptr()) };
    let mut missing = Vec::new();
    let v1_0 = ash::InstanceFnV1_0::load(noting(&mut missing, instance_fn));
    let v1_1 = ash::InstanceFnV1_1::load(noting(&mut missing, instance_fn));
    let v1_3 = ash::InstanceFnV1_3::load(optional(instance_fn));
    if !missing.is_empty() {
        return Err(invalid(format!(
            "host->instance lacks {}: it must be a Vulkan 1.1 instance of the loader whose vkGetInstanceProcAddr \
             is host->get_instance_proc_addr",
            commands(&missing)
        )));
    }
    let instance = ash::Instance::from_parts_1_3(raw_instance, v1_0, v1_1, v1_3);
    // SAFETY: the caller's physical device of this instance; the command was found above.
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) }.len();
    if h.queue_family_index as usize >= families {
        return Err(invalid(format!(
            "host->queue_family_index is {} but host->physical_device has {families} queue families",
            h.queue_family_index
        )));
    }
    let gdpa = instance.fp_v1_0().get_device_proc_addr;
    // SAFETY: the instance's vkGetDeviceProcAddr, asked for commands of the caller's device.
    let device_fn = |name: &CStr| unsafe { gdpa(raw_device, name.as_ptr()) };
    let d1_0 = ash::DeviceFnV1_0::load(noting(&mut missing, device_fn));
    let d1_1 = ash::DeviceFnV1_1::load(noting(&mut missing, device_fn));
    let (d1_2, d1_3) = (ash::DeviceFnV1_2::load(optional(device_fn)), ash::DeviceFnV1_3::load(optional(device_fn)));
    if !missing.is_empty() {
        return Err(invalid(format!(
            "host->device lacks {}: it must be a Vulkan 1.1 device of host->instance (created with \
             VkApplicationInfo::apiVersion 1.1 or later: a device offers no command of a newer version than that)",
            commands(&missing)
        )));
    }
    let device = ash::Device::from_parts_1_3(raw_device, d1_0, d1_1, d1_2, d1_3);
    Ok(HostVulkan {
        // SAFETY: the caller's loader entry point; the engine uses no global command of a lent
        // context (the instance and device tables above are loaded and checked separately).
        entry: unsafe { ash::Entry::from_static_fn(ash::StaticFn { get_instance_proc_addr: gipa }) },
        instance,
        physical_device,
        device,
        queue_family_index: h.queue_family_index,
        queue: vk::Queue::from_raw(h.queue as u64),
        debug_utils_enabled: false,
    })
}

/// A loader for ash's function tables that notes in `missing` the commands `get` lacks.
fn noting<'a>(
    missing: &'a mut Vec<String>,
    get: impl Fn(&CStr) -> vk::PFN_vkVoidFunction + 'a,
) -> impl FnMut(&CStr) -> *const c_void + 'a {
    move |name| match get(name) {
        Some(f) => f as *const c_void,
        None => {
            missing.push(name.to_string_lossy().into_owned());
            std::ptr::null()
        }
    }
}

/// "N Vulkan 1.0/1.1 commands (the first few, …)" for a message.
fn commands(missing: &[String]) -> String {
    const SHOWN: usize = 4;
    let more = if missing.len() > SHOWN { ", …" } else { "" };
    let names = missing[..missing.len().min(SHOWN)].join(", ");
    format!("{} Vulkan 1.0/1.1 command(s) ({names}{more})", missing.len())
}

/// A loader for tables of commands the engine does not call on a lent context (Vulkan 1.2, 1.3).
fn optional(get: impl Fn(&CStr) -> vk::PFN_vkVoidFunction) -> impl FnMut(&CStr) -> *const c_void {
    move |name| get(name).map_or(std::ptr::null(), |f| f as *const c_void)
}

/// Creates a context on the host's device. Each handle is checked for null, the instance and
/// device for their Vulkan 1.1 commands and `queue_family_index` against the physical
/// device's families (`TXAV_INVALID_ARGUMENT`, naming the field); the device's capabilities
/// are then checked (`TXAV_GPU`).
///
/// # Safety
/// `host` must point at valid handles that belong together and outlive every object made
/// from the context; `out` must be writable.
#[no_mangle]
pub unsafe extern "C" fn txav_context_create(host: *const TxavHostVulkan, out: *mut *mut TxavContext) -> TxavStatus {
    guard(|| {
        non_null(host, "host")?;
        non_null(out, "out")?;
        // SAFETY: checked non-null; the caller guarantees it points at a TxavHostVulkan.
        let lent = unsafe { lend(&*host)? };
        // SAFETY: checked above as far as can be; the caller keeps the handles alive past the
        // context.
        let ctx = unsafe { Context::from_raw(lent, ContextOptions::default())? };
        let boxed = Box::new(TxavContext { ctx: Arc::new(ctx) });
        // SAFETY: `out` is non-null and writable.
        unsafe { *out = Box::into_raw(boxed) };
        Ok(())
    })
}

/// Destroys a context (objects made from it keep it alive until they are destroyed).
///
/// # Safety
/// `ctx` must be null or a context from [`txav_context_create`] not yet destroyed.
#[no_mangle]
pub unsafe extern "C" fn txav_context_destroy(ctx: *mut TxavContext) {
    if !ctx.is_null() {
        // SAFETY: made by Box::into_raw in txav_context_create, destroyed once.
        quiet((), || drop(unsafe { Box::from_raw(ctx) }));
    }
}

/// Loads and checks an avatar file (UTF-8 path) and uploads its tables.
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
        non_null(ctx, "ctx")?;
        non_null(path, "path")?;
        non_null(out, "out")?;
        // SAFETY: checked non-null; the caller guarantees a live context and a C string.
        let (ctx, path) = unsafe { (&(*ctx).ctx, CStr::from_ptr(path)) };
        let path = path.to_str().map_err(|_| invalid("the path is not UTF-8"))?;
        let avatar = Avatar::load(ctx, Path::new(path))?;
        let boxed = Box::new(TxavAvatar { ctx: Arc::clone(ctx), avatar: Arc::new(avatar) });
        // SAFETY: `out` is non-null and writable.
        unsafe { *out = Box::into_raw(boxed) };
        Ok(())
    })
}

/// Vertices per mesh of the avatar's template (0 for a null avatar).
///
/// # Safety
/// `avatar` must be null or a live avatar.
#[no_mangle]
pub unsafe extern "C" fn txav_avatar_vertex_count(avatar: *const TxavAvatar) -> u32 {
    // SAFETY: null or live, as the caller guarantees.
    quiet(0, || unsafe { avatar.as_ref() }.map_or(0, |a| a.avatar.vertices() as u32))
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

/// Allocates a renderer of `avatar` at `width × height`.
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
        non_null(avatar, "avatar")?;
        non_null(out, "out")?;
        // SAFETY: checked non-null; live as the caller guarantees.
        let a = unsafe { &*avatar };
        let renderer = Renderer::new(&a.ctx, &a.avatar, width, height)?;
        let boxed = Box::new(TxavRenderer {
            ctx: Arc::clone(&a.ctx),
            avatar: Arc::clone(&a.avatar),
            renderer,
            vertices: Vec::new(),
            codes: Default::default(),
            camera: None,
            pending: None,
        });
        // SAFETY: `out` is non-null and writable.
        unsafe { *out = Box::into_raw(boxed) };
        Ok(())
    })
}

/// Destroys a renderer. A frame recorded but not yet completed must have finished on the GPU
/// (the host waited for its fence) or never have been submitted: its resources are released
/// here as [`txav_renderer_completed`] would, without reading the frame.
///
/// # Safety
/// `renderer` must be null or a renderer from [`txav_renderer_create`] not yet destroyed; the
/// submission of a frame recorded but not completed must have completed, or not be made.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_destroy(renderer: *mut TxavRenderer) {
    if renderer.is_null() {
        return;
    }
    // SAFETY: made by Box::into_raw in txav_renderer_create, destroyed once.
    let mut r = unsafe { Box::from_raw(renderer) };
    quiet((), move || {
        if let Some(recording) = r.pending.take() {
            // Dropped instead, the recording would leak its frame (command pool, query pool,
            // descriptors) and keep the device's allocator alive: the host's vkDestroyDevice
            // would then find live objects.
            // SAFETY: the caller guarantees the submission completed or will not be made.
            if let Err(e) = unsafe { recording.completed() } {
                set_error(&format!("txav_renderer_destroy: releasing the pending frame: {e}"));
            }
        }
        drop(r);
    });
}

/// Sets the next frame's tracked mesh (`vertex_count × 3` floats, the template's vertex order)
/// and codes: FLAME expression (≤ 100), pose (≤ 15) and emotion (≤ 128), zero-padded. Checked
/// here; a refused pose leaves the previous one.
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
        non_null(renderer, "renderer")?;
        // SAFETY: checked non-null; live and not aliased during the call, as the caller guarantees.
        let r = unsafe { &mut *renderer };
        // SAFETY: the caller guarantees each count of readable floats.
        let (flat, codes) = unsafe {
            (
                floats(
                    vertices,
                    vertex_count.checked_mul(3).ok_or_else(|| invalid("vertex_count overflows"))?,
                    "vertices",
                )?,
                [
                    floats(expression, expression_len, "expression")?,
                    floats(pose, pose_len, "pose")?,
                    floats(emotion, emotion_len, "emotion")?,
                ],
            )
        };
        let mesh: Vec<[f32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        r.renderer.check_pose(&r.avatar, &mesh, codes)?;
        r.vertices = mesh;
        r.codes = codes.map(<[f32]>::to_vec);
        Ok(())
    })
}

/// Sets the camera: OpenCV intrinsics `k` (row-major 3×3, `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`,
/// pixels of the renderer's image) and `world_to_camera` (row-major 4×4, x right, y down,
/// z forward; finite, last row exactly `[0, 0, 0, 1]`).
///
/// # Safety
/// `renderer` must be live; `k` must hold 9 floats and `world_to_camera` 16.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_camera(
    renderer: *mut TxavRenderer,
    k: *const f32,
    world_to_camera: *const f32,
) -> TxavStatus {
    guard(|| {
        non_null(renderer, "renderer")?;
        // SAFETY: checked non-null; live and not aliased during the call.
        let r = unsafe { &mut *renderer };
        // SAFETY: the caller guarantees 9 and 16 readable floats.
        let (k, m) = unsafe { (floats(k, 9, "k")?, floats(world_to_camera, 16, "world_to_camera")?) };
        if [k[1], k[3], k[6], k[7], k[8] - 1.0].iter().any(|&x| x != 0.0) {
            return Err(invalid(format!("k = {k:?} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")));
        }
        // The renderer reads only the top three rows; a projective last row would be ignored
        // silently, which is how a transposed (column-major) matrix would slip through.
        if m[12..] != [0.0, 0.0, 0.0, 1.0] {
            return Err(invalid(format!(
                "world_to_camera's last row is {:?}; it must be exactly [0, 0, 0, 1] (a row-major rigid transform)",
                &m[12..]
            )));
        }
        let mut w2c = [[0.0; 4]; 4];
        (0..16).for_each(|i| w2c[i / 4][i % 4] = m[i]);
        let (width, height) = r.renderer.size();
        let camera =
            Camera { id: "host".into(), width, height, fx: k[0], fy: k[4], cx: k[2], cy: k[5], world_to_camera: w2c };
        r.renderer.check_camera(&camera)?;
        r.camera = Some(camera);
        Ok(())
    })
}

/// Records the frame (the pose and camera last set) into the host's command buffer, which must
/// be recording. The image is in [`txav_renderer_image_buffer`] once the host's submission
/// completed; the host inserts its own barrier (compute shader writes → its reads) before using
/// it. Refused (nothing recorded) without a pose or camera, or with a frame still pending.
///
/// # Safety
/// `renderer` must be live; `command_buffer` a `VkCommandBuffer` of the context's device and
/// queue family in the recording state, used by no other thread during the call.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_record(renderer: *mut TxavRenderer, command_buffer: *mut c_void) -> TxavStatus {
    guard(|| {
        non_null(renderer, "renderer")?;
        non_null(command_buffer, "command_buffer")?;
        // SAFETY: checked non-null; live and not aliased during the call.
        let r = unsafe { &mut *renderer };
        if r.pending.is_some() {
            return Err(invalid("the previous frame was not completed: call txav_renderer_completed after its fence"));
        }
        let camera = r.camera.as_ref().ok_or_else(|| invalid("no camera: call txav_renderer_set_camera first"))?;
        if r.vertices.is_empty() {
            return Err(invalid("no pose: call txav_renderer_set_pose first"));
        }
        let [expression, pose, emotion] = &r.codes;
        let input = FrameInput { vertices: &r.vertices, expression, pose, emotion, camera };
        // Checked before the recorder touches the host's command buffer.
        r.renderer.check(&r.avatar, &input)?;
        let cmd = vk::CommandBuffer::from_raw(command_buffer as u64);
        // SAFETY: the caller guarantees a recording command buffer of this device and family.
        let mut rec = unsafe { r.ctx.recorder_for_host(cmd)? };
        r.renderer.record(&mut rec, &r.avatar, &input)?;
        r.pending = Some(rec.finish_external());
        Ok(())
    })
}

/// After the host's fence of the submission holding the recorded frame signalled: releases the
/// frame's resources and reads whether it was complete. `TXAV_INCOMPLETE`: the frame
/// overflowed the tile bins, which were grown; record it again. `TXAV_INVALID_ARGUMENT`
/// ("nothing pending") when no frame was recorded since the last completion.
///
/// # Safety
/// `renderer` must be live, and the submission of its last recording must have completed.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_completed(renderer: *mut TxavRenderer) -> TxavStatus {
    let mut complete = true;
    let status = guard(|| {
        non_null(renderer, "renderer")?;
        // SAFETY: checked non-null; live and not aliased during the call.
        let r = unsafe { &mut *renderer };
        let recording = r
            .pending
            .take()
            .ok_or_else(|| invalid("nothing pending: no frame was recorded since the last txav_renderer_completed"))?;
        // SAFETY: the caller guarantees the submission completed.
        let timings = unsafe { recording.completed() };
        // Finished even when the timestamps were unreadable: the frame is done either way, and
        // the renderer would otherwise refuse every later record as still in flight.
        complete = r.renderer.finish(&r.ctx)?;
        timings?;
        Ok(())
    });
    match (status, complete) {
        (TxavStatus::TXAV_OK, false) => {
            set_error("the frame overflowed the tile bins, which were grown: record it again");
            TxavStatus::TXAV_INCOMPLETE
        }
        _ => status,
    }
}

/// The `VkBuffer` (as its 64-bit handle) holding the last frame's image, planar `[3][H][W]`
/// floats from offset 0 (0 for a null renderer).
///
/// # Safety
/// `renderer` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_image_buffer(renderer: *const TxavRenderer) -> u64 {
    // SAFETY: null or live, as the caller guarantees.
    quiet(0, || unsafe { renderer.as_ref() }.map_or(0, |r| r.renderer.image().raw().handle().as_raw()))
}
