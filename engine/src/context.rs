//! The Vulkan context: instance, device, queue, allocator, validation sink, profiler and the
//! list of in-flight submissions whose resources must outlive their fence.
//!
//! A context either owns its handles ([`Context::headless`], [`Context::new`]) or borrows a host
//! application's ([`Context::from_raw`]) and then never destroys them. `Context` is not `Clone`:
//! buffers and kernels keep the device alive through an internal `Arc`, and dropping the
//! `Context` waits for the queue, so nothing in flight outlives it.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};

use crate::error::{Error, Result, VkContext};
use crate::fault::{self, FaultPlan, Faults};
pub use crate::host_vulkan::{HostHandleProblem, HostVulkan};
use crate::pipelines::PipelineStore;
use crate::profile::Profiler;
use crate::vk::device::{self, Capabilities};
use crate::vk::device_profile::DeviceProfile;
use crate::vk::frame::FramePool;
use crate::vk::instance::{self, MessageSink, Messenger, ValidationChoice, ValidationMessage};
use crate::vk::submit::InFlightList;
use crate::window::{required_extensions, Window, WindowSurface};

/// How a headless context is created. [`ContextOptions::from_env`] reads the environment.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ContextOptions {
    /// Enable `VK_LAYER_KHRONOS_validation` (env `TEXAVATARS_VALIDATION=1`).
    pub validation: bool,
    /// Also run synchronization validation (hazards between dispatches).
    pub synchronization_validation: bool,
    /// Also run GPU-assisted validation (out-of-bounds shader accesses).
    pub gpu_assisted_validation: bool,
    /// Print validation messages to stderr as they arrive.
    pub echo_validation: bool,
    /// Fill every new buffer with noise, so nothing relies on zeroed memory
    /// (env `TEXAVATARS_NOISE_FILL=1`; always on in the test suite).
    pub noise_fill: bool,
    /// Pick the device whose name contains this (env `TEXAVATARS_DEVICE`).
    pub device_name: Option<String>,
    /// Make every per-device kernel choice as for this kind of device instead of the one the
    /// device's type gives (env `TEXAVATARS_DEVICE_PROFILE=cpu|gpu|auto`): on lavapipe, `Gpu`
    /// runs the kernels and tiles a GPU runs. Results stay within the numerical contract; the
    /// choice changes speed, not meaning.
    pub device_profile: Option<DeviceProfile>,
    /// Calls that fail as on a failing device, for tests (env `TEXAVATARS_FAULT`,
    /// [`crate::fault`]).
    pub fault: FaultPlan,
    /// How long a fence wait may take before the GPU counts as hung (env
    /// `TEXAVATARS_FENCE_TIMEOUT` seconds; `None`: [`crate::fault::DEFAULT_FENCE_TIMEOUT`]).
    pub fence_timeout: Option<Duration>,
}

fn env_flag(name: &str) -> bool {
    std::env::var(name).is_ok_and(|v| !v.is_empty() && v != "0")
}

impl ContextOptions {
    /// Options from `TEXAVATARS_VALIDATION`, `TEXAVATARS_SYNC_VALIDATION`, `TEXAVATARS_GPU_AV`,
    /// `TEXAVATARS_NOISE_FILL`, `TEXAVATARS_DEVICE`, `TEXAVATARS_DEVICE_PROFILE` (a word other
    /// than `cpu`, `gpu` or `auto` there is an [`Error::Input`] naming it), `TEXAVATARS_FAULT`
    /// and `TEXAVATARS_FENCE_TIMEOUT` (bad values: an [`Error::Input`] naming the variable).
    pub fn from_env() -> Result<Self> {
        Ok(Self {
            validation: env_flag("TEXAVATARS_VALIDATION"),
            synchronization_validation: env_flag("TEXAVATARS_SYNC_VALIDATION"),
            gpu_assisted_validation: env_flag("TEXAVATARS_GPU_AV"),
            echo_validation: env_flag("TEXAVATARS_VALIDATION"),
            noise_fill: env_flag("TEXAVATARS_NOISE_FILL"),
            device_name: std::env::var(device::DEVICE_ENV).ok(),
            device_profile: DeviceProfile::override_from_env()?,
            fault: FaultPlan::from_env()?,
            fence_timeout: fault::fence_timeout_from_env()?,
        })
    }
}

/// Validation messages gathered by a context's messenger (see [`Context::validation_log`]).
#[derive(Debug, Clone)]
pub struct ValidationLog(MessageSink);

impl ValidationLog {
    /// Drains the messages gathered so far.
    pub fn take(&self) -> Vec<ValidationMessage> {
        std::mem::take(&mut *self.0.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// True once the context's device, messenger and instance are destroyed (nothing but this
    /// log holds its messages any more): a context whose submissions or buffers leaked never
    /// gets there, and the validation layer never sees it to report the leak.
    pub fn context_destroyed(&self) -> bool {
        Arc::strong_count(&self.0) == 1
    }
}

/// State shared by the context, its buffers, kernels and recorders.
pub(crate) struct Shared {
    /// Keeps the loader library mapped until the fields below are destroyed.
    _entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical_device: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    pub queue_family: u32,
    pub caps: Capabilities,
    pub options: ContextOptions,
    owns_handles: bool,
    /// The window's surface of a context made by [`Context::for_window`].
    pub surface: Option<WindowSurface>,
    debug_utils: Option<ash::ext::debug_utils::Device>,
    messenger: Mutex<Option<Messenger>>,
    messages: MessageSink,
    allocator: Mutex<Option<Allocator>>,
    queue_lock: Mutex<()>,
    pub frames: FramePool,
    pub in_flight: InFlightList,
    pub profiler: Mutex<Profiler>,
    pub pipelines: PipelineStore,
    noise_counter: std::sync::atomic::AtomicU64,
    /// Injected faults, the fence timeout and whether the device counts as lost.
    pub faults: Faults,
}

impl Shared {
    /// Gives a Vulkan object a debug name (no-op without debug utils).
    pub fn set_name<H: vk::Handle>(&self, handle: H, name: &str) {
        let Some(utils) = &self.debug_utils else { return };
        let Ok(name) = std::ffi::CString::new(name.replace('\0', " ")) else { return };
        let info = vk::DebugUtilsObjectNameInfoEXT::default().object_handle(handle).object_name(&name);
        // SAFETY: the handle belongs to this device; naming is externally synchronized per object
        // and we only name objects right after creating them.
        let _ = unsafe { utils.set_debug_utils_object_name(&info) };
    }

    pub fn allocator(&self) -> MutexGuard<'_, Option<Allocator>> {
        self.allocator.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs `body` with the queue, under the queue lock (presentation's submits and presents).
    #[cfg(feature = "present")]
    pub fn with_queue<R>(&self, body: impl FnOnce(vk::Queue) -> R) -> R {
        let _guard = self.queue_lock.lock().unwrap_or_else(|e| e.into_inner());
        body(self.queue)
    }

    /// Submits one command buffer under the queue lock.
    pub fn queue_submit(&self, cmd: vk::CommandBuffer, fence: vk::Fence) -> Result<()> {
        self.faults.before_submit("vkQueueSubmit")?;
        let buffers = [cmd];
        let submit = vk::SubmitInfo::default().command_buffers(&buffers);
        let _guard = self.queue_lock.lock().unwrap_or_else(|e| e.into_inner());
        // SAFETY: the queue is externally synchronized by `queue_lock`; `cmd` is fully recorded
        // and `fence` is unsignalled and owned by the submission.
        unsafe { self.device.queue_submit(self.queue, &[submit], fence) }
            .vk_context(|| "vkQueueSubmit".into())
            .map_err(|e| self.faults.observe(e))
    }

    pub fn next_noise_seed(&self) -> u64 {
        self.noise_counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    }

    pub fn wait_idle(&self) -> Result<()> {
        self.faults.check_lost("vkQueueWaitIdle")?;
        self.queue_wait_idle().map_err(|e| self.faults.observe(e))?;
        self.in_flight.retire_completed(self)
    }

    /// Waits for the real queue, whatever the fault plan says.
    pub fn queue_wait_idle(&self) -> Result<()> {
        let _guard = self.queue_lock.lock().unwrap_or_else(|e| e.into_inner());
        // SAFETY: the queue is externally synchronized by `queue_lock`.
        unsafe { self.device.queue_wait_idle(self.queue) }.vk_context(|| "vkQueueWaitIdle".into())
    }

    /// Waits for the real queue whatever the context's state (a lost device's queue returns at
    /// once) and retires every submission, signalled or not: the end of the context, after
    /// which nothing of its submissions is in use.
    pub fn shut_down(&self) {
        let _ = self.queue_wait_idle();
        self.in_flight.retire_all(self);
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        // Best effort: a lost device must still release what it can.
        self.shut_down();
        self.frames.destroy_all(&self.device);
        // The allocator frees its memory blocks through the device, so it goes first.
        drop(self.allocator.lock().unwrap_or_else(|e| e.into_inner()).take());
        // SAFETY: every kernel (which keeps `Shared` alive) is gone, so no pipeline is being made.
        unsafe { self.pipelines.destroy(&self.device) };
        if self.owns_handles {
            // SAFETY: every object created from this device has been destroyed above or by its
            // owner (owners keep `Shared` alive, so they are gone); the device is idle.
            unsafe { self.device.destroy_device(None) };
        }
        if let Some(surface) = self.surface.as_mut() {
            surface.destroy();
        }
        if let Some(mut messenger) = self.messenger.lock().unwrap_or_else(|e| e.into_inner()).take() {
            messenger.destroy();
        }
        if self.owns_handles {
            // SAFETY: the device and messenger of this instance are destroyed.
            unsafe { self.instance.destroy_instance(None) };
        }
    }
}

/// The engine's Vulkan context. See the module docs for ownership rules.
pub struct Context {
    pub(crate) shared: Arc<Shared>,
}

impl std::fmt::Debug for Context {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Context").field("device", &self.shared.caps.device_name).finish_non_exhaustive()
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        // Retiring drops the resources in-flight submissions keep, which breaks the
        // Shared → in-flight → buffer → Shared cycle; buffers the caller still holds stay valid.
        // A lost (or injected-lost) context retires them too, or they would leak.
        self.shared.shut_down();
    }
}

impl Context {
    /// A context on the device chosen by the environment (see [`ContextOptions::from_env`]).
    pub fn headless() -> Result<Self> {
        Self::new(ContextOptions::from_env()?)
    }

    /// A context that owns its instance and device, created with `options`.
    pub fn new(options: ContextOptions) -> Result<Self> {
        Self::create(options, None)
    }

    /// A context that owns its instance and device and can present to `window`
    /// ([`crate::present::Presenter`]): the instance gets the window system's surface
    /// extensions, the device `VK_KHR_swapchain`, and the queue is one that computes and presents
    /// (the first such family of the first device, in [`Context::new`]'s order, that has one).
    /// The window is kept alive until the context is gone. Only with the `present` feature.
    #[cfg(feature = "present")]
    pub fn for_window(options: ContextOptions, window: Arc<dyn crate::present::PresentTarget>) -> Result<Self> {
        Self::create(options, Some(window))
    }

    fn create(options: ContextOptions, window: Option<Window>) -> Result<Self> {
        // SAFETY: loading the system Vulkan loader; its initialisation has no preconditions.
        let entry = unsafe { ash::Entry::load() }.map_err(|e| Error::Loader(e.to_string()))?;
        let choice = ValidationChoice {
            enabled: options.validation || options.gpu_assisted_validation || options.synchronization_validation,
            synchronization: options.synchronization_validation,
            gpu_assisted: options.gpu_assisted_validation,
        };
        let required = match &window {
            Some(w) => required_extensions(w)?,
            None => Vec::new(),
        };
        let created = instance::create_instance(&entry, choice, &required)?;
        let instance = created.instance;
        let messages: MessageSink = Arc::default();
        let destroy_instance = |instance: &ash::Instance| {
            // SAFETY: nothing else was created from the instance yet (or it was destroyed).
            unsafe { instance.destroy_instance(None) }
        };
        let messenger = if created.debug_utils && choice.enabled {
            match Messenger::new(&entry, &instance, &messages, options.echo_validation) {
                Ok(m) => Some(m),
                Err(e) => {
                    destroy_instance(&instance);
                    return Err(e);
                }
            }
        } else {
            None
        };
        let cleanup = |mut messenger: Option<Messenger>, surface: Option<WindowSurface>, instance: &ash::Instance| {
            if let Some(mut s) = surface {
                s.destroy();
            }
            if let Some(m) = messenger.as_mut() {
                m.destroy();
            }
            destroy_instance(instance);
        };
        let surface = match window.map(|w| WindowSurface::new(&entry, &instance, w)).transpose() {
            Ok(s) => s,
            Err(e) => {
                cleanup(messenger, None, &instance);
                return Err(e);
            }
        };
        let wanted = options.device_name.as_deref();
        let picked = match &surface {
            Some(surface) => choose_presenting(&instance, wanted, surface),
            None => device::choose_physical_device(&instance, wanted).and_then(|(pd, _)| {
                let family = device::choose_queue_family(&instance, pd).ok_or_else(|| {
                    Error::NoDevice(format!(
                        "no compute queue on any of: {}",
                        device::list_devices(&instance).join(", ")
                    ))
                })?;
                Ok((pd, family))
            }),
        };
        let (pd, family) = match picked {
            Ok(p) => p,
            Err(e) => {
                cleanup(messenger, surface, &instance);
                return Err(e);
            }
        };
        let device = match create_device(&instance, pd, family, surface.is_some()) {
            Ok(d) => d,
            Err(e) => {
                cleanup(messenger, surface, &instance);
                return Err(e);
            }
        };
        // SAFETY: queue 0 of `family` was requested at device creation.
        let queue = unsafe { device.get_device_queue(family, 0) };
        let host = HostVulkan {
            entry,
            instance,
            physical_device: pd,
            device,
            queue_family_index: family,
            queue,
            debug_utils_enabled: created.debug_utils,
        };
        Self::assemble(host, options, true, messenger, messages, surface)
    }

    /// Wraps a host application's Vulkan objects. The engine never destroys them.
    ///
    /// # Safety
    /// All handles must be valid, belong together, and outlive this context and every buffer,
    /// kernel and recorder made from it. The device must have been created with the features
    /// `host` claims. While the engine submits, the host must not use `queue` concurrently.
    pub unsafe fn from_raw(host: HostVulkan, options: ContextOptions) -> Result<Self> {
        Self::assemble(host, options, false, None, Arc::default(), None)
    }

    fn assemble(
        host: HostVulkan,
        options: ContextOptions,
        owns_handles: bool,
        messenger: Option<Messenger>,
        messages: MessageSink,
        mut surface: Option<WindowSurface>,
    ) -> Result<Self> {
        let mut fail = |mut messenger: Option<Messenger>, host: &HostVulkan| {
            if owns_handles {
                // SAFETY: we created these and nothing else uses them yet.
                unsafe { host.device.destroy_device(None) };
                if let Some(s) = surface.as_mut() {
                    s.destroy();
                }
                if let Some(m) = messenger.as_mut() {
                    m.destroy();
                }
                // SAFETY: as above; the device is gone.
                unsafe { host.instance.destroy_instance(None) };
            }
        };
        let caps = match device::check_capabilities(&host.instance, host.physical_device, host.queue_family_index) {
            Ok(c) => c.with_profile(options.device_profile),
            Err(e) => {
                fail(messenger, &host);
                return Err(e);
            }
        };
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: host.instance.clone(),
            device: host.device.clone(),
            physical_device: host.physical_device,
            debug_settings: {
                let mut settings = gpu_allocator::AllocatorDebugSettings::default();
                settings.log_leaks_on_shutdown = true;
                settings
            },
            buffer_device_address: false,
            allocation_sizes: gpu_allocator::AllocationSizes::default(),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(e) => {
                fail(messenger, &host);
                return Err(Error::Allocation { name: "allocator".into(), size: 0, reason: e.to_string() });
            }
        };
        let pipelines = match PipelineStore::new(&host.device) {
            Ok(p) => p,
            Err(e) => {
                fail(messenger, &host);
                return Err(e);
            }
        };
        let debug_utils =
            host.debug_utils_enabled.then(|| ash::ext::debug_utils::Device::new(&host.instance, &host.device));
        let faults = Faults::new(options.fault, options.fence_timeout);
        let shared = Shared {
            _entry: host.entry,
            instance: host.instance,
            physical_device: host.physical_device,
            device: host.device,
            queue: host.queue,
            queue_family: host.queue_family_index,
            caps,
            options,
            owns_handles,
            surface,
            debug_utils,
            messenger: Mutex::new(messenger),
            messages,
            allocator: Mutex::new(Some(allocator)),
            queue_lock: Mutex::new(()),
            frames: FramePool::default(),
            in_flight: InFlightList::default(),
            profiler: Mutex::new(Profiler::new()),
            pipelines,
            noise_counter: std::sync::atomic::AtomicU64::new(0x5EED),
            faults,
        };
        Ok(Self { shared: Arc::new(shared) })
    }

    /// What the device offers.
    pub fn caps(&self) -> &Capabilities {
        &self.shared.caps
    }

    /// The options this context was created with.
    pub fn options(&self) -> &ContextOptions {
        &self.shared.options
    }

    /// The raw device, for hosts and tests that issue their own Vulkan calls.
    pub fn raw_device(&self) -> &ash::Device {
        &self.shared.device
    }

    /// The raw instance.
    pub fn raw_instance(&self) -> &ash::Instance {
        &self.shared.instance
    }

    /// The raw physical device.
    pub fn raw_physical_device(&self) -> vk::PhysicalDevice {
        self.shared.physical_device
    }

    /// The queue family the engine records for.
    pub fn queue_family_index(&self) -> u32 {
        self.shared.queue_family
    }

    /// The context's pipeline cache, for a later process ([`Context::load_pipeline_cache`]).
    pub fn pipeline_cache_data(&self) -> Result<Vec<u8>> {
        let device = &self.shared.device;
        // SAFETY: the cache belongs to this device; reading its data is internally synchronized.
        unsafe { device.get_pipeline_cache_data(self.shared.pipelines.cache) }
            .vk_context(|| "vkGetPipelineCacheData".into())
    }

    /// Merges a saved pipeline cache into this context's (before creating kernels, so they can
    /// use it). Returns `false` when the data is for another device or driver (ignored); refuses
    /// data that is not a pipeline cache (`pipelines`' module docs).
    pub fn load_pipeline_cache(&self, data: &[u8]) -> Result<bool> {
        // SAFETY: a query on the context's live physical device.
        let properties = unsafe { self.shared.instance.get_physical_device_properties(self.shared.physical_device) };
        if !crate::pipelines::cache_matches(data, &properties)? {
            return Ok(false);
        }
        let device = &self.shared.device;
        let info = vk::PipelineCacheCreateInfo::default().initial_data(data);
        // SAFETY: the header was checked for this device; drivers validate the rest.
        let loaded = unsafe { device.create_pipeline_cache(&info, None) }
            .vk_context(|| "vkCreatePipelineCache(loaded)".into())?;
        let merged = {
            let _exclusive = self.shared.pipelines.writing();
            // SAFETY: both caches belong to this device; no pipeline is being created through
            // the destination while the write guard is held.
            unsafe { device.merge_pipeline_caches(self.shared.pipelines.cache, &[loaded]) }
        };
        // SAFETY: `loaded` is ours and no longer used.
        unsafe { device.destroy_pipeline_cache(loaded, None) };
        merged.vk_context(|| "vkMergePipelineCaches".into())?;
        Ok(true)
    }

    /// A handle on the validation messages that outlives the context, so a test can see what the
    /// layer reports while the device is destroyed (leaked objects).
    pub fn validation_log(&self) -> ValidationLog {
        ValidationLog(Arc::clone(&self.shared.messages))
    }

    /// Drains the validation messages (warnings and errors) gathered so far.
    pub fn take_validation_messages(&self) -> Vec<ValidationMessage> {
        std::mem::take(&mut *self.shared.messages.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// The GPU profile aggregated over every waited submission.
    pub fn profiler(&self) -> MutexGuard<'_, Profiler> {
        self.shared.profiler.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Waits until the queue is idle and releases everything in-flight submissions kept alive.
    pub fn wait_idle(&self) -> Result<()> {
        self.shared.wait_idle()
    }

    /// Bytes held by the live buffers of this context (every memory kind, as the allocator
    /// sub-allocated them): what a renderer or trainer costs in GPU memory. Buffers that
    /// unfinished submissions keep alive count until [`Context::wait_idle`].
    pub fn allocated_bytes(&self) -> u64 {
        self.shared.allocator().as_ref().map_or(0, |a| a.generate_report().total_allocated_bytes)
    }

    /// Number of submissions whose fence has not been seen signalled yet.
    pub fn in_flight_count(&self) -> usize {
        self.shared.in_flight.len()
    }

    /// Names the devices the loader sees (for `selfcheck` output and error messages).
    pub fn device_list(&self) -> Vec<String> {
        device::list_devices(&self.shared.instance)
    }
}

/// The first device (in preference order) with a queue family that computes and presents to
/// `surface`, and that family; the error names each device and what it lacks.
fn choose_presenting(
    instance: &ash::Instance,
    wanted: Option<&str>,
    surface: &WindowSurface,
) -> Result<(vk::PhysicalDevice, u32)> {
    let mut refusals = Vec::new();
    for pd in device::ranked_devices(instance, wanted)? {
        let name = device::physical_device_name(instance, pd);
        if !device::has_device_extension(instance, pd, ash::khr::swapchain::NAME) {
            refusals.push(format!("{name}: no VK_KHR_swapchain"));
            continue;
        }
        match device::presenting_queue_family(instance, pd, |family| surface.supports(pd, family)) {
            Some(family) => return Ok((pd, family)),
            None => refusals.push(format!("{name}: no queue family that both computes and presents to this window")),
        }
    }
    Err(Error::Present(format!("no device can present to this window ({})", refusals.join("; "))))
}

fn create_device(instance: &ash::Instance, pd: vk::PhysicalDevice, family: u32, presents: bool) -> Result<ash::Device> {
    let priorities = [1.0f32];
    let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priorities)];
    // The kernels need no device extension: every one keeps to core Vulkan 1.1 (gradients reduce
    // in a fixed order instead of with float atomics, DESIGN §3). Presenting needs the swapchain.
    let extensions = [ash::khr::swapchain::NAME.as_ptr()];
    let extensions = if presents { &extensions[..] } else { &[] };
    let info = vk::DeviceCreateInfo::default().queue_create_infos(&queues).enabled_extension_names(extensions);
    // SAFETY: every pointer in `info` refers to locals that outlive the call.
    unsafe { instance.create_device(pd, &info, None) }.vk_context(|| "vkCreateDevice".into())
}
