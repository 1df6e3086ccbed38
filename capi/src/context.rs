//! The host's Vulkan handles lent to a context, and the context's FLAME model.

use std::ffi::{c_char, c_void, CStr};
use std::path::Path;
use std::sync::{Arc, Mutex};

use data::flame::FlameFile;
use engine::ash::vk::{self, Handle};
use engine::{Context, ContextOptions, HostHandleProblem, HostVulkan};

use crate::status::{guard, invalid, non_null, object, put, quiet, Failure, TxavStatus};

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
    /// `VkQueue`: the calls the crate docs list under "the host's queue" submit to it and wait;
    /// frames recorded into the host's command buffers never do.
    pub queue: *mut c_void,
}

/// What every object made from a context shares: the engine's context on the host's device and
/// the FLAME model last loaded ([`txav_context_load_flame`]).
#[derive(Debug)]
pub(crate) struct Shared {
    pub ctx: Context,
    flame: Mutex<Option<Arc<FlameFile>>>,
}

impl Shared {
    /// The FLAME model of the context, if one was loaded.
    pub fn flame(&self) -> Option<Arc<FlameFile>> {
        self.flame.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

/// A context on the host's device (thread rules: the crate docs).
#[derive(Debug)]
pub struct TxavContext {
    pub(crate) shared: Arc<Shared>,
}

/// The host's handles as the engine's [`HostVulkan`] ([`HostVulkan::from_handles`] refuses what
/// would crash instead of failing), its refusals named by [`TxavHostVulkan`]'s fields.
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
    // SAFETY: the caller guarantees the handles are what TxavHostVulkan documents.
    let lent = unsafe {
        HostVulkan::from_handles(
            gipa,
            vk::Instance::from_raw(h.instance as u64),
            vk::PhysicalDevice::from_raw(h.physical_device as u64),
            vk::Device::from_raw(h.device as u64),
            h.queue_family_index,
            vk::Queue::from_raw(h.queue as u64),
        )
    };
    lent.map_err(|problem| match problem {
        HostHandleProblem::Null(what) => invalid(format!("host->{what} is null")),
        HostHandleProblem::InstanceLacks(missing) => invalid(format!(
            "host->instance lacks {}: it must be a Vulkan 1.1 instance of the loader whose vkGetInstanceProcAddr \
             is host->get_instance_proc_addr",
            HostHandleProblem::commands(&missing)
        )),
        HostHandleProblem::DeviceLacks(missing) => invalid(format!(
            "host->device lacks {}: it must be a Vulkan 1.1 device of host->instance (created with \
             VkApplicationInfo::apiVersion 1.1 or later: a device offers no command of a newer version than that)",
            HostHandleProblem::commands(&missing)
        )),
        HostHandleProblem::NoSuchQueueFamily { index, families } => invalid(format!(
            "host->queue_family_index is {index} but host->physical_device has {families} queue families"
        )),
    })
}

/// Creates a context on the host's device. Each handle is checked for null, the instance and
/// device for their Vulkan 1.1 commands and `queue_family_index` against the physical
/// device's families (`TXAV_INVALID_ARGUMENT`, naming the field); the device's capabilities
/// are then checked (`TXAV_GPU`). Does not use the queue.
///
/// # Safety
/// `host` must point at valid handles that belong together and outlive every object made
/// from the context; `out` must be writable.
#[no_mangle]
pub unsafe extern "C" fn txav_context_create(host: *const TxavHostVulkan, out: *mut *mut TxavContext) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a TxavHostVulkan (or null).
        let host = unsafe { object(host, "host")? };
        non_null(out, "out")?;
        // SAFETY: the caller guarantees the handles are what TxavHostVulkan documents.
        let lent = unsafe { lend(host)? };
        // The host's device and its options are the host's; only the profile override
        // (TEXAVATARS_DEVICE_PROFILE) reaches through, so a test can run a GPU's kernels on a CPU driver,
        // and the test-only fault plan (TEXAVATARS_FAULT), so a test can fail the engine's calls.
        let options = ContextOptions {
            device_profile: engine::DeviceProfile::override_from_env()?,
            fault: engine::FaultPlan::from_env()?,
            ..Default::default()
        };
        // SAFETY: checked above as far as can be; the caller keeps the handles alive past the
        // context.
        let ctx = unsafe { Context::from_raw(lent, options)? };
        let shared = Arc::new(Shared { ctx, flame: Mutex::new(None) });
        // SAFETY: `out` is non-null and writable.
        unsafe { put(out, Box::into_raw(Box::new(TxavContext { shared }))) };
        Ok(())
    })
}

/// Destroys a context (objects made from it keep it alive until they are destroyed; the call
/// that releases the last of them waits for the queue: the crate docs).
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

/// Reads and checks a FLAME model file (UTF-8 path; the `.safetensors` file
/// `scripts/convert_flame.py` makes, `docs/flame.md`) for `txav_renderer_set_flame`:
/// one model per context, shared by its avatars (each avatar's drive is baked from it the
/// first time one of its renderers is posed by FLAME parameters). A second call replaces the
/// model for later `txav_renderer_set_flame` calls; poses already set keep theirs. Whether the
/// model fits an avatar (its vertex count and faces) is checked by `txav_renderer_set_flame`.
/// `TXAV_BAD_FILE`: missing, unreadable or malformed (the message names the array); a refused
/// call leaves the model loaded before. Does not use the GPU.
///
/// # Safety
/// `ctx` must be a live context and `path` a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn txav_context_load_flame(ctx: *const TxavContext, path: *const c_char) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live context.
        let ctx = unsafe { object(ctx, "ctx")? };
        // SAFETY: the caller guarantees a NUL-terminated string.
        let path = unsafe { utf8_path(path)? };
        let model = FlameFile::load(Path::new(path)).map_err(|e| Failure(TxavStatus::TXAV_BAD_FILE, e.to_string()))?;
        *ctx.shared.flame.lock().unwrap_or_else(|e| e.into_inner()) = Some(Arc::new(model));
        Ok(())
    })
}

/// A path argument as UTF-8.
///
/// # Safety
/// `path` must be null or a NUL-terminated string that outlives `'a`.
pub(crate) unsafe fn utf8_path<'a>(path: *const c_char) -> Result<&'a str, Failure> {
    non_null(path, "path")?;
    // SAFETY: non-null and NUL-terminated, as the caller guarantees.
    let path = unsafe { CStr::from_ptr(path) };
    path.to_str().map_err(|_| invalid("the path is not UTF-8"))
}
