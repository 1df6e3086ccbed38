//! Embedding the engine in an application that owns its Vulkan device.
//!
//! The "host" below creates its own instance, device, queue, command pool and fence with ash —
//! as a game engine or renderer would — then lends them to the engine with
//! `Context::from_raw`. The engine records a prefix sum into the host's command buffer; the host
//! submits it with its own fence, waits, and tells the engine the work completed. The engine
//! never destroys the host's handles: the host does, after the context is gone.
//!
//! Run: `cargo run --release -p texavatars-engine --example embed_in_host`

use engine::ash::{self, vk};
use engine::kernels::scan::{exclusive_scan_cpu, ExclusiveScan};
use engine::{Buffer, Context, ContextOptions, HostVulkan, MemoryKind};

/// The host's own Vulkan objects (also the avatar crate's embedding example's host).
#[allow(missing_debug_implementations)]
pub struct Host {
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical_device: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue_family: u32,
    pub queue: vk::Queue,
}

impl Host {
    /// The handles as the engine borrows them (`Context::from_raw`).
    pub fn lend(&self) -> HostVulkan {
        HostVulkan {
            entry: self.entry.clone(),
            instance: self.instance.clone(),
            physical_device: self.physical_device,
            device: self.device.clone(),
            queue_family_index: self.queue_family,
            queue: self.queue,
            debug_utils_enabled: false,
        }
    }
}

pub fn create_host() -> Result<Host, Box<dyn std::error::Error>> {
    // SAFETY: loading the system Vulkan loader.
    let entry = unsafe { ash::Entry::load()? };
    let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_2);
    // SAFETY: valid create info; destroyed in `destroy_host`.
    let instance = unsafe { entry.create_instance(&vk::InstanceCreateInfo::default().application_info(&app), None)? };
    // SAFETY: enumeration on a live instance.
    let physical_device = *unsafe { instance.enumerate_physical_devices()? }.first().ok_or("no Vulkan device")?;
    // SAFETY: `physical_device` belongs to `instance`.
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) };
    let queue_family = families
        .iter()
        .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE) && f.timestamp_valid_bits > 0)
        .ok_or("no compute queue with timestamps")? as u32;
    let priorities = [1.0];
    let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(queue_family).queue_priorities(&priorities)];
    // SAFETY: valid create info; destroyed in `destroy_host`.
    let device = unsafe {
        instance.create_device(physical_device, &vk::DeviceCreateInfo::default().queue_create_infos(&queues), None)?
    };
    // SAFETY: queue 0 of this family was requested.
    let queue = unsafe { device.get_device_queue(queue_family, 0) };
    Ok(Host { entry, instance, physical_device, device, queue_family, queue })
}

/// Scans `data` with the engine inside the host's command buffer; returns the engine's result.
pub fn run(data: &[u32]) -> Result<Vec<u32>, Box<dyn std::error::Error>> {
    let host = create_host()?;
    let lent = host.lend();
    let result = {
        // SAFETY: the handles are valid and outlive the context (destroyed below, after it).
        let ctx = unsafe { Context::from_raw(lent, ContextOptions::default())? };
        let scan = ExclusiveScan::new(&ctx)?;
        let src = Buffer::from_slice(&ctx, data, MemoryKind::DeviceLocal, "host data")?;
        let dst = Buffer::<u32>::new(&ctx, data.len(), MemoryKind::DeviceLocal, "host prefix")?;
        let scratch =
            Buffer::<u32>::new(&ctx, scan.scratch_requirements(data.len()), MemoryKind::DeviceLocal, "scan scratch")?;

        // The host's command pool, buffer and fence.
        let pool_info = vk::CommandPoolCreateInfo::default().queue_family_index(host.queue_family);
        // SAFETY: valid create info on the host's device.
        let pool = unsafe { host.device.create_command_pool(&pool_info, None)? };
        let alloc = vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1);
        // SAFETY: the pool was just created.
        let cmd = unsafe { host.device.allocate_command_buffers(&alloc)? }[0];
        // SAFETY: default fence info.
        let fence = unsafe { host.device.create_fence(&vk::FenceCreateInfo::default(), None)? };
        // SAFETY: the host begins its own command buffer.
        unsafe { host.device.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default())? };

        // SAFETY: `cmd` is recording, on the engine's queue family, used by no other thread.
        let mut rec = unsafe { ctx.recorder_for_host(cmd)? };
        rec.scope("host-owned scan", |rec| scan.record(rec, &src, &dst, data.len(), None, &scratch));
        let recording = rec.finish_external();

        // SAFETY: the host ends and submits its command buffer, then waits on its fence.
        unsafe {
            host.device.end_command_buffer(cmd)?;
            let submit = vk::SubmitInfo::default().command_buffers(std::slice::from_ref(&cmd));
            host.device.queue_submit(host.queue, &[submit], fence)?;
            host.device.wait_for_fences(&[fence], true, u64::MAX)?;
        }
        // SAFETY: the fence of the submission containing the recording was waited.
        let timings = unsafe { recording.completed()? };
        for scope in &timings {
            println!("{}: {:.3} ms on the GPU", scope.label, (scope.end_ns - scope.start_ns) / 1e6);
        }
        let result = ctx.download(&dst)?;
        // SAFETY: the submission finished; these are the host's own objects.
        unsafe {
            host.device.destroy_fence(fence, None);
            host.device.destroy_command_pool(pool, None);
        }
        result
        // The context and its buffers drop here; the host's device stays alive.
    };
    // SAFETY: the engine released everything it created on the device.
    unsafe {
        host.device.destroy_device(None);
        host.instance.destroy_instance(None);
    }
    Ok(result)
}

#[allow(dead_code)]
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let data: Vec<u32> = (0..100_000u32).map(|i| i % 7).collect();
    let result = run(&data)?;
    let (expected, _) = exclusive_scan_cpu(&data);
    assert_eq!(result, expected, "the engine's scan in the host's command buffer is wrong");
    println!("embedded prefix sum of {} elements matches the CPU reference", data.len());
    Ok(())
}
