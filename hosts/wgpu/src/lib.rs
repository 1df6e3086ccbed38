//! `texavatars-wgpu-host`: the runtime inside a real host. wgpu owns the Vulkan instance,
//! device and queue; the engine borrows them ([`WgpuHost::engine_context`]), records the avatar
//! into a wgpu command encoder, behind the depth of a scene wgpu drew, and a wgpu pass
//! composites it over wgpu's colour ([`Compositor`]). README.md beside this crate has the
//! handle flow and the barriers.

mod capture;
mod frame;
pub mod scene;

use std::future::Future;
use std::sync::Arc;
use std::task::{Poll, Wake, Waker};

use ash::vk;
use engine::{Context, ContextOptions, HostVulkan, ValidationMessage};
use wgpu::hal::api::Vulkan;

use crate::capture::Capture;

pub use frame::{Compositor, FrameOutput, DEPTH_FAR, DEPTH_NEAR};
pub use wgpu;

/// What can go wrong in the host.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// wgpu refused or lacks something (adapter, device, backend, extension).
    #[error("wgpu: {0}")]
    Wgpu(String),
    /// The engine refused the borrowed device or failed.
    #[error(transparent)]
    Engine(#[from] engine::Error),
    /// The runtime refused its input or failed.
    #[error(transparent)]
    Avatar(#[from] avatar::AvatarError),
}

/// How the host's wgpu instance is made.
#[derive(Debug, Clone, Default)]
pub struct HostOptions {
    /// wgpu's `InstanceFlags::VALIDATION` (the Khronos layer; wgpu also turns on its
    /// synchronization validation) with our own debug messenger catching what the layer says
    /// ([`WgpuHost::take_validation_messages`]). Refused when the layer is not installed.
    pub validation: bool,
    /// Pick the adapter whose name contains this (case-insensitive), e.g. `llvmpipe`.
    pub device_name: Option<String>,
}

impl HostOptions {
    /// Validation on, the device from `TEXAVATARS_DEVICE` (the engine's variable).
    pub fn validated_from_env() -> Self {
        Self { validation: true, device_name: std::env::var("TEXAVATARS_DEVICE").ok().filter(|s| !s.is_empty()) }
    }
}

/// wgpu's instance, adapter, device and queue (Vulkan backend), as a wgpu application has them.
///
/// Fields drop in order: the device and queue, the adapter, then our messenger, then the
/// instance (the messenger must go before the instance, and after the device so it sees what
/// the layer reports while the device is destroyed).
#[derive(Debug)]
pub struct WgpuHost {
    /// wgpu's device.
    pub device: wgpu::Device,
    /// wgpu's queue (the one the engine is given, too).
    pub queue: wgpu::Queue,
    /// The adapter the device was opened on.
    pub adapter: wgpu::Adapter,
    capture: Option<Capture>,
    /// wgpu's instance.
    pub instance: wgpu::Instance,
}

/// Runs a future to completion on this thread (wgpu's native futures are ready at once).
pub(crate) fn block_on<F: Future>(future: F) -> F::Output {
    struct Unpark(std::thread::Thread);
    impl Wake for Unpark {
        fn wake(self: Arc<Self>) {
            self.0.unpark();
        }
    }
    let waker = Waker::from(Arc::new(Unpark(std::thread::current())));
    let mut cx = std::task::Context::from_waker(&waker);
    let mut future = std::pin::pin!(future);
    loop {
        match future.as_mut().poll(&mut cx) {
            Poll::Ready(value) => return value,
            Poll::Pending => std::thread::park(),
        }
    }
}

fn type_rank(kind: wgpu::DeviceType) -> u32 {
    match kind {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

impl WgpuHost {
    /// A wgpu instance on the Vulkan backend, its adapter (by name, else discrete > integrated >
    /// virtual > CPU, the engine's order) and a device with wgpu's default limits and no optional
    /// feature: the engine needs nothing wgpu does not open anyway (core Vulkan 1.1 with subgroup
    /// operations in compute and timestamps on the queue family; it enables no device feature or
    /// extension of its own, and [`engine::Context::from_raw`] checks the rest).
    pub fn new(options: &HostOptions) -> Result<Self, HostError> {
        let flags = if options.validation {
            wgpu::InstanceFlags::VALIDATION | wgpu::InstanceFlags::DEBUG
        } else {
            wgpu::InstanceFlags::empty()
        };
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::VULKAN,
            flags,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let capture = if options.validation { Some(Self::capture(&instance)?) } else { None };
        let adapters = block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
        let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        let wanted = options.device_name.as_deref().map(str::to_lowercase);
        let adapter = match &wanted {
            Some(w) => adapters.into_iter().find(|a| a.get_info().name.to_lowercase().contains(w.as_str())),
            None => adapters.into_iter().min_by_key(|a| type_rank(a.get_info().device_type)),
        }
        .ok_or_else(|| {
            HostError::Wgpu(format!("no Vulkan adapter matches {:?} (wgpu sees: {})", wanted, names.join(", ")))
        })?;
        let (device, queue) = block_on(
            adapter
                .request_device(&wgpu::DeviceDescriptor { label: Some("texavatars wgpu host"), ..Default::default() }),
        )
        .map_err(|e| HostError::Wgpu(format!("request_device: {e}")))?;
        Ok(Self { device, queue, adapter, capture, instance })
    }

    /// Our messenger on wgpu's instance (module docs of `capture`).
    fn capture(instance: &wgpu::Instance) -> Result<Capture, HostError> {
        // SAFETY: only reads the instance's handles and function tables; nothing is destroyed.
        let hal = unsafe { instance.as_hal::<Vulkan>() }
            .ok_or_else(|| HostError::Wgpu("the instance has no Vulkan backend".into()))?;
        let shared = hal.shared_instance();
        // SAFETY: a query on the loader wgpu loaded.
        let layers = unsafe { shared.entry().enumerate_instance_layer_properties() }
            .map_err(|e| HostError::Wgpu(format!("vkEnumerateInstanceLayerProperties: {e}")))?;
        let has_layer =
            layers.iter().any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == c"VK_LAYER_KHRONOS_validation"));
        if !has_layer {
            return Err(HostError::Wgpu(
                "validation was asked for but VK_LAYER_KHRONOS_validation is not installed \
                 (Debian/Ubuntu: vulkan-validationlayers)"
                    .into(),
            ));
        }
        if !shared.extensions().contains(&ash::ext::debug_utils::NAME) {
            return Err(HostError::Wgpu("wgpu's instance has no VK_EXT_debug_utils".into()));
        }
        // SAFETY: wgpu's loader and live instance; `WgpuHost` drops the capture before the
        // instance (field order).
        unsafe { Capture::new(shared.entry(), shared.raw_instance()) }
            .map_err(|e| HostError::Wgpu(format!("vkCreateDebugUtilsMessengerEXT: {e}")))
    }

    /// Drops wgpu's device, queue and adapter (the layer reports leaks while the device is
    /// destroyed), then returns every message not yet taken, then drops the messenger and the
    /// instance.
    pub fn close(self) -> Vec<ValidationMessage> {
        let Self { device, queue, adapter, capture, instance } = self;
        drop((queue, device, adapter));
        let messages = capture.as_ref().map(Capture::take).unwrap_or_default();
        drop(capture);
        drop(instance);
        messages
    }

    /// Drains what the validation layer reported so far (nothing without validation).
    pub fn take_validation_messages(&self) -> Vec<ValidationMessage> {
        self.capture.as_ref().map(Capture::take).unwrap_or_default()
    }

    /// The engine's context on wgpu's device: the handles come out of wgpu-hal (`as_hal` on the
    /// instance, adapter, device and queue: `vkGetInstanceProcAddr` of wgpu's loader, the
    /// `VkInstance`, `VkPhysicalDevice`, `VkDevice`, the queue family and `VkQueue`) into
    /// [`HostVulkan::from_handles`] and [`Context::from_raw`], which checks the device's
    /// capabilities and refuses what it cannot use. The engine names its objects through
    /// `VK_EXT_debug_utils` when wgpu enabled it.
    ///
    /// The engine submits its own setup work (uploads, [`avatar::Renderer::render`]) to wgpu's
    /// queue; the host must not submit from another thread meanwhile.
    ///
    /// # Safety
    /// The context and everything made from it (buffers, kernels, avatars, renderers, recorders,
    /// pending [`engine::HostRecording`]s) must be dropped before `self`: the engine never
    /// destroys the borrowed handles, and wgpu destroys them when the host is dropped.
    pub unsafe fn engine_context(&self, options: ContextOptions) -> Result<Context, HostError> {
        let no_vulkan = || HostError::Wgpu("the wgpu objects are not on the Vulkan backend".into());
        // SAFETY: each guard only reads handles; none is destroyed, and every guard is dropped
        // before this function returns (they hold wgpu's locks).
        let (get_instance_proc_addr, instance, debug_utils, adapter_pd) = unsafe {
            let hal_instance = self.instance.as_hal::<Vulkan>().ok_or_else(no_vulkan)?;
            let shared = hal_instance.shared_instance();
            let hal_adapter = self.adapter.as_hal::<Vulkan>().ok_or_else(no_vulkan)?;
            (
                shared.entry().static_fn().get_instance_proc_addr,
                shared.raw_instance().handle(),
                shared.extensions().contains(&ash::ext::debug_utils::NAME),
                hal_adapter.raw_physical_device(),
            )
        };
        // SAFETY: as above.
        let (physical_device, device, family, device_queue) = unsafe {
            let hal_device = self.device.as_hal::<Vulkan>().ok_or_else(no_vulkan)?;
            (
                hal_device.raw_physical_device(),
                hal_device.raw_device().handle(),
                hal_device.queue_family_index(),
                hal_device.raw_queue(),
            )
        };
        // SAFETY: as above.
        let queue = unsafe { self.queue.as_hal::<Vulkan>().ok_or_else(no_vulkan)?.as_raw() };
        if adapter_pd != physical_device || queue != device_queue {
            return Err(HostError::Wgpu("wgpu's adapter, device and queue disagree on their handles".into()));
        }
        // SAFETY: the entry point is wgpu's loader's, the instance its instance, the physical
        // device the one the device was opened on and the queue one of `family` on that device
        // (all read from wgpu-hal just above).
        let mut host = unsafe {
            HostVulkan::from_handles(get_instance_proc_addr, instance, physical_device, device, family, queue)
        }
        .map_err(engine::Error::from)?;
        host.debug_utils_enabled = debug_utils;
        // SAFETY: the handles belong together (above); the caller keeps them alive for the
        // context's life; the engine enables no feature of its own, so the device has what it
        // claims; this host submits from one thread only.
        Ok(unsafe { Context::from_raw(host, options) }?)
    }

    /// The `VkBuffer` behind a wgpu buffer, for [`engine::HostBuffer`].
    ///
    /// # Safety
    /// The handle must not be destroyed, and not used after `buffer` is dropped or destroyed.
    pub unsafe fn raw_buffer(buffer: &wgpu::Buffer) -> Result<vk::Buffer, HostError> {
        // SAFETY: reads the handle only; the guard (it holds wgpu's snatch lock) is dropped here.
        let raw = unsafe { buffer.as_hal::<Vulkan>().map(|b| b.raw_handle()) };
        raw.ok_or_else(|| HostError::Wgpu("the buffer is not on the Vulkan backend".into()))
    }
}
