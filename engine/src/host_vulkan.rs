//! The Vulkan objects a host lends to [`crate::Context::from_raw`], and their loading from raw
//! handles for hosts that are not ash programs (the C ABI, wgpu's raw handles).
//!
//! [`HostVulkan::from_handles`] loads the instance's and device's function tables through the
//! host's own `vkGetInstanceProcAddr` and refuses what would crash instead of failing: a null
//! handle (the loader and drivers dereference them), a table with holes (ash fills each hole
//! with a stub that panics, and a panic inside an `extern "system"` function aborts the host: no
//! `catch_unwind` can stop it), or a queue family the physical device does not have.

use std::ffi::{c_void, CStr};

use ash::vk;

/// Handles owned by a host application, lent to [`Context::from_raw`].
#[derive(Clone)]
pub struct HostVulkan {
    /// The loader the host used.
    pub entry: ash::Entry,
    /// The host's instance (Vulkan 1.1 or later).
    pub instance: ash::Instance,
    /// The physical device behind `device`.
    pub physical_device: vk::PhysicalDevice,
    /// The host's logical device.
    pub device: ash::Device,
    /// Family of `queue`; must support compute and timestamps.
    pub queue_family_index: u32,
    /// The queue the engine submits to. The host must not use it from another thread while the
    /// engine submits, or must record engine work into its own command buffers instead.
    pub queue: vk::Queue,
    /// The host enabled `VK_EXT_debug_utils` on the instance (object names are set when true).
    pub debug_utils_enabled: bool,
}

/// Why raw handles cannot be lent ([`HostVulkan::from_handles`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HostHandleProblem {
    /// This handle is null.
    Null(&'static str),
    /// The instance lacks these Vulkan 1.0/1.1 commands (not a 1.1 instance of that loader).
    InstanceLacks(Vec<String>),
    /// The device lacks these Vulkan 1.0/1.1 commands (a device of an instance created with an
    /// older `apiVersion` offers none of 1.1).
    DeviceLacks(Vec<String>),
    /// The queue family is not one of the physical device's `families`.
    NoSuchQueueFamily {
        /// The family asked for.
        index: u32,
        /// How many the physical device has.
        families: usize,
    },
}

impl HostHandleProblem {
    /// "N Vulkan 1.0/1.1 command(s) (the first few, …)" of a missing list.
    pub fn commands(missing: &[String]) -> String {
        const SHOWN: usize = 4;
        let more = if missing.len() > SHOWN { ", …" } else { "" };
        let names = missing[..missing.len().min(SHOWN)].join(", ");
        format!("{} Vulkan 1.0/1.1 command(s) ({names}{more})", missing.len())
    }
}

impl std::fmt::Display for HostHandleProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Null(what) => write!(f, "the {what} handle is null"),
            Self::InstanceLacks(missing) => write!(f, "the instance lacks {}", Self::commands(missing)),
            Self::DeviceLacks(missing) => write!(f, "the device lacks {}", Self::commands(missing)),
            Self::NoSuchQueueFamily { index, families } => {
                write!(f, "queue family {index}: the physical device has {families} queue families")
            }
        }
    }
}

impl From<HostHandleProblem> for crate::Error {
    fn from(problem: HostHandleProblem) -> Self {
        crate::Error::Input { what: "host handles".into(), problem: problem.to_string() }
    }
}

impl HostVulkan {
    /// The host's objects from raw Vulkan handles, for hosts not written with ash (the C ABI,
    /// wgpu's raw handles): the instance and device function tables are loaded through the
    /// host's own `vkGetInstanceProcAddr` and checked (module docs). Object names are not set
    /// (`debug_utils_enabled` is false; a host that enabled the extension may set it).
    ///
    /// # Safety
    /// `get_instance_proc_addr` must be the `vkGetInstanceProcAddr` of the loader that created
    /// `instance`; non-null handles must be valid: `physical_device` the instance's device that
    /// `device` was created on, and `queue` a queue of family `queue_family_index` of `device`.
    pub unsafe fn from_handles(
        get_instance_proc_addr: vk::PFN_vkGetInstanceProcAddr,
        raw_instance: vk::Instance,
        physical_device: vk::PhysicalDevice,
        raw_device: vk::Device,
        queue_family_index: u32,
        queue: vk::Queue,
    ) -> Result<Self, HostHandleProblem> {
        use vk::Handle;
        for (null, what) in [
            (raw_instance.is_null(), "instance"),
            (physical_device.is_null(), "physical device"),
            (raw_device.is_null(), "device"),
            (queue.is_null(), "queue"),
        ] {
            if null {
                return Err(HostHandleProblem::Null(what));
            }
        }
        let gipa = get_instance_proc_addr;
        // SAFETY: the caller's loader entry point, asked for commands of the caller's instance.
        let instance_fn = |name: &CStr| unsafe { gipa(raw_instance, name.as_ptr()) };
        let mut missing = Vec::new();
        let v1_0 = ash::InstanceFnV1_0::load(noting(&mut missing, instance_fn));
        let v1_1 = ash::InstanceFnV1_1::load(noting(&mut missing, instance_fn));
        let v1_3 = ash::InstanceFnV1_3::load(optional(instance_fn));
        if !missing.is_empty() {
            return Err(HostHandleProblem::InstanceLacks(missing));
        }
        let instance = ash::Instance::from_parts_1_3(raw_instance, v1_0, v1_1, v1_3);
        // SAFETY: the caller's physical device of this instance; the command was found above.
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) }.len();
        if queue_family_index as usize >= families {
            return Err(HostHandleProblem::NoSuchQueueFamily { index: queue_family_index, families });
        }
        let gdpa = instance.fp_v1_0().get_device_proc_addr;
        // SAFETY: the instance's vkGetDeviceProcAddr, asked for commands of the caller's device.
        let device_fn = |name: &CStr| unsafe { gdpa(raw_device, name.as_ptr()) };
        let d1_0 = ash::DeviceFnV1_0::load(noting(&mut missing, device_fn));
        let d1_1 = ash::DeviceFnV1_1::load(noting(&mut missing, device_fn));
        let (d1_2, d1_3) = (ash::DeviceFnV1_2::load(optional(device_fn)), ash::DeviceFnV1_3::load(optional(device_fn)));
        if !missing.is_empty() {
            return Err(HostHandleProblem::DeviceLacks(missing));
        }
        let device = ash::Device::from_parts_1_3(raw_device, d1_0, d1_1, d1_2, d1_3);
        Ok(Self {
            // SAFETY: the caller's loader entry point; the engine uses no global command of a lent
            // context (the instance and device tables above are loaded and checked separately).
            entry: unsafe { ash::Entry::from_static_fn(ash::StaticFn { get_instance_proc_addr: gipa }) },
            instance,
            physical_device,
            device,
            queue_family_index,
            queue,
            debug_utils_enabled: false,
        })
    }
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

/// A loader for tables of commands the engine does not call on a lent context (Vulkan 1.2, 1.3).
fn optional(get: impl Fn(&CStr) -> vk::PFN_vkVoidFunction) -> impl FnMut(&CStr) -> *const c_void {
    move |name| get(name).map_or(std::ptr::null(), |f| f as *const c_void)
}

impl std::fmt::Debug for HostVulkan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HostVulkan")
            .field("physical_device", &self.physical_device)
            .field("queue_family_index", &self.queue_family_index)
            .finish_non_exhaustive()
    }
}
