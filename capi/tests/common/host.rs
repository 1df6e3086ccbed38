//! A Rust host of the C ABI: its own instance (validation layer and a messenger gathering every
//! warning and error), physical device (`TEXAVATARS_DEVICE`'s) and device with one queue of its
//! first compute family; command buffers and host-visible readback buffers.

#![allow(dead_code)]

use std::ffi::{c_void, CStr};
use std::sync::Mutex;

use engine::ash::{self, vk, vk::Handle};
use engine::vk::instance::gather_messages;
use engine::ValidationMessage;
use texavatars::dataset::Frame;
use texavatars_capi::{txav_last_error, txav_renderer_set_pose, TxavHostVulkan, TxavRenderer, TxavStatus};

/// What the host's messenger gathered (`engine::vk::instance::gather_messages`, as the engine's
/// own messenger and filter keep them).
static MESSAGES: Mutex<Vec<ValidationMessage>> = Mutex::new(Vec::new());

/// `txav_renderer_set_pose` with `fr`'s tracked mesh and codes: its status.
///
/// # Safety
/// `r` must be a live renderer used by no other call.
pub unsafe fn set_tracked_pose(r: *mut TxavRenderer, fr: &Frame) -> TxavStatus {
    let n = |v: &[f32]| v.len() as u32;
    let (e, p, m, v) = (&fr.expression, &fr.pose, &fr.emotion, fr.vertices.as_flattened());
    // SAFETY: the caller's renderer; each pointer holds its count of floats.
    unsafe {
        txav_renderer_set_pose(
            r,
            v.as_ptr(),
            fr.vertices.len() as u32,
            e.as_ptr(),
            n(e),
            p.as_ptr(),
            n(p),
            m.as_ptr(),
            n(m),
        )
    }
}

/// The validation messages so far (taken).
pub fn take_messages() -> Vec<String> {
    std::mem::take(&mut *MESSAGES.lock().unwrap_or_else(|e| e.into_inner())).iter().map(ToString::to_string).collect()
}

/// `txav_last_error` now.
pub fn last_error() -> String {
    // SAFETY: a NUL-terminated string valid until the next call on this thread.
    unsafe { CStr::from_ptr(txav_last_error()) }.to_string_lossy().into_owned()
}

/// Panics with the message unless `status` is `TXAV_OK`.
#[track_caller]
pub fn ok(status: TxavStatus) {
    assert_eq!(status, TxavStatus::TXAV_OK, "{}", last_error());
}

/// Asserts `status` is `TXAV_INVALID_ARGUMENT` with a message containing `needle`.
#[track_caller]
pub fn refused(status: TxavStatus, needle: &str) {
    let message = last_error();
    assert_eq!(status, TxavStatus::TXAV_INVALID_ARGUMENT, "{message}");
    assert!(message.contains(needle), "{needle:?} not in {message:?}");
}

/// A host's instance, physical device and device (module docs).
pub struct Host {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    messenger: (ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT),
    pub pd: vk::PhysicalDevice,
    pub device: ash::Device,
    pub family: u32,
}

impl Host {
    pub fn new(api: u32) -> Self {
        // SAFETY: the system loader; every call below follows its create-info's rules.
        unsafe {
            let entry = ash::Entry::load().expect("the Vulkan loader");
            let app = vk::ApplicationInfo::default().api_version(api);
            let layers = [c"VK_LAYER_KHRONOS_validation".as_ptr()];
            let extensions = [ash::ext::debug_utils::NAME.as_ptr()];
            let mut report = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(engine::MESSENGER_SEVERITIES)
                .message_type(engine::MESSENGER_TYPES)
                .pfn_user_callback(Some(gather_messages::<false>))
                .user_data(&MESSAGES as *const Mutex<Vec<ValidationMessage>> as *mut c_void);
            let info = vk::InstanceCreateInfo::default()
                .application_info(&app)
                .enabled_layer_names(&layers)
                .enabled_extension_names(&extensions)
                .push_next(&mut report);
            let instance = entry.create_instance(&info, None).expect("an instance with the validation layer");
            let utils = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let messenger = utils.create_debug_utils_messenger(&report, None).unwrap();
            let want = std::env::var("TEXAVATARS_DEVICE").unwrap_or_default();
            let pd = *instance
                .enumerate_physical_devices()
                .unwrap()
                .iter()
                .find(|&&pd| {
                    let props = instance.get_physical_device_properties(pd);
                    props.device_name_as_c_str().is_ok_and(|n| n.to_string_lossy().contains(&want))
                })
                .expect("the TEXAVATARS_DEVICE device");
            let family = instance
                .get_physical_device_queue_family_properties(pd)
                .iter()
                .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE) && f.timestamp_valid_bits > 0)
                .expect("a compute queue family with timestamps") as u32;
            let priority = [1.0];
            let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priority)];
            let device = instance.create_device(pd, &vk::DeviceCreateInfo::default().queue_create_infos(&queues), None);
            Self { entry, instance, messenger: (utils, messenger), pd, device: device.unwrap(), family }
        }
    }

    pub fn queue(&self) -> vk::Queue {
        // SAFETY: queue 0 of `family` was created with the device.
        unsafe { self.device.get_device_queue(self.family, 0) }
    }

    pub fn handles(&self) -> TxavHostVulkan {
        TxavHostVulkan {
            get_instance_proc_addr: self.entry.static_fn().get_instance_proc_addr as *const c_void,
            instance: self.instance.handle().as_raw() as *mut c_void,
            physical_device: self.pd.as_raw() as *mut c_void,
            device: self.device.handle().as_raw() as *mut c_void,
            queue_family_index: self.family,
            queue: self.queue().as_raw() as *mut c_void,
        }
    }

    /// Submits `cmds` (ended) with one fence and waits for it.
    pub fn submit_and_wait(&self, cmds: &[vk::CommandBuffer]) {
        // SAFETY: the command buffers are recorded and ended, and this thread alone uses the
        // queue; the fence is waited for and destroyed here.
        unsafe {
            let fence = self.device.create_fence(&vk::FenceCreateInfo::default(), None).unwrap();
            let submit = vk::SubmitInfo::default().command_buffers(cmds);
            self.device.queue_submit(self.queue(), &[submit], fence).unwrap();
            self.device.wait_for_fences(&[fence], true, u64::MAX).unwrap();
            self.device.destroy_fence(fence, None);
        }
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        // SAFETY: every context made on these handles was destroyed; children go first.
        unsafe {
            self.device.destroy_device(None);
            self.messenger.0.destroy_debug_utils_messenger(self.messenger.1, None);
            self.instance.destroy_instance(None);
        }
    }
}

/// A command pool with one primary command buffer, for one thread at a time.
pub struct Commands<'a> {
    host: &'a Host,
    pool: vk::CommandPool,
    pub cmd: vk::CommandBuffer,
}

impl<'a> Commands<'a> {
    pub fn new(host: &'a Host) -> Self {
        let info = vk::CommandPoolCreateInfo::default()
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER)
            .queue_family_index(host.family);
        // SAFETY: a pool of the host's family and one primary buffer from it.
        unsafe {
            let pool = host.device.create_command_pool(&info, None).unwrap();
            let alloc = vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1);
            let cmd = host.device.allocate_command_buffers(&alloc).unwrap()[0];
            Self { host, pool, cmd }
        }
    }

    /// The command buffer as the C ABI takes it.
    pub fn raw(&self) -> *mut c_void {
        self.cmd.as_raw() as *mut c_void
    }

    pub fn begin(&self) {
        // SAFETY: not pending (every submission was waited for); reset by begin.
        unsafe { self.host.device.begin_command_buffer(self.cmd, &vk::CommandBufferBeginInfo::default()).unwrap() }
    }

    pub fn end(&self) {
        // SAFETY: recording.
        unsafe { self.host.device.end_command_buffer(self.cmd).unwrap() }
    }

    /// Records a barrier (compute and transfer writes → transfer reads), then the copy of the
    /// first `bytes` of `buffer` into `into`, then a barrier to host reads.
    pub fn copy(&self, buffer: u64, into: &Readback<'_>) {
        let d = &self.host.device;
        let before = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::TRANSFER_READ);
        let after = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ);
        let region = vk::BufferCopy { src_offset: 0, dst_offset: 0, size: into.bytes };
        let stages = vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER;
        let (transfer, host) = (vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::HOST);
        // SAFETY: recording; `buffer` is a library buffer of at least `bytes` with TRANSFER_SRC.
        unsafe {
            d.cmd_pipeline_barrier(self.cmd, stages, transfer, vk::DependencyFlags::empty(), &[before], &[], &[]);
            d.cmd_copy_buffer(self.cmd, vk::Buffer::from_raw(buffer), into.buffer, &[region]);
            d.cmd_pipeline_barrier(self.cmd, transfer, host, vk::DependencyFlags::empty(), &[after], &[], &[]);
        }
    }
}

impl Drop for Commands<'_> {
    fn drop(&mut self) {
        // SAFETY: no submission of the buffer is pending.
        unsafe { self.host.device.destroy_command_pool(self.pool, None) };
    }
}

/// A host-visible, coherent buffer copies land in.
pub struct Readback<'a> {
    host: &'a Host,
    buffer: vk::Buffer,
    memory: vk::DeviceMemory,
    bytes: u64,
}

impl<'a> Readback<'a> {
    /// Room for `floats` floats.
    pub fn new(host: &'a Host, floats: usize) -> Self {
        let bytes = 4 * floats as u64;
        let d = &host.device;
        // SAFETY: a plain transfer-destination buffer bound to host-visible memory of its own.
        unsafe {
            let info = vk::BufferCreateInfo::default().size(bytes).usage(vk::BufferUsageFlags::TRANSFER_DST);
            let buffer = d.create_buffer(&info, None).unwrap();
            let req = d.get_buffer_memory_requirements(buffer);
            let props = host.instance.get_physical_device_memory_properties(host.pd);
            let wanted = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
            let kind = (0..props.memory_type_count)
                .find(|&i| {
                    req.memory_type_bits & (1 << i) != 0
                        && props.memory_types[i as usize].property_flags.contains(wanted)
                })
                .expect("host-visible memory");
            let alloc = vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(kind);
            let memory = d.allocate_memory(&alloc, None).unwrap();
            d.bind_buffer_memory(buffer, memory, 0).unwrap();
            Self { host, buffer, memory, bytes }
        }
    }

    /// The floats, after the submission that copied them was waited for.
    pub fn read(&self) -> Vec<f32> {
        let d = &self.host.device;
        // SAFETY: coherent memory mapped whole; the GPU's writes were made visible to the host by
        // the copy's barrier and the fence wait.
        unsafe {
            let p = d.map_memory(self.memory, 0, self.bytes, vk::MemoryMapFlags::empty()).unwrap();
            let out = std::slice::from_raw_parts(p.cast::<f32>(), self.bytes as usize / 4).to_vec();
            d.unmap_memory(self.memory);
            out
        }
    }
}

impl Drop for Readback<'_> {
    fn drop(&mut self) {
        // SAFETY: no submission that uses the buffer is pending.
        unsafe {
            self.host.device.destroy_buffer(self.buffer, None);
            self.host.device.free_memory(self.memory, None);
        }
    }
}
