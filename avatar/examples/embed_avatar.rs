//! Embedding an avatar in a native engine that owns its Vulkan device.
//!
//! The "host" creates its own instance, device and queue (the engine's `embed_in_host`
//! example's host), then its own command pool, command buffer, fence and an image — a
//! `R32_SFLOAT` image `W × 3H` holding the render's three colour planes stacked (R rows, then
//! G, then B). It lends the device to the engine (`Context::from_raw`), loads the avatar,
//! records the avatar's frame into its own command buffer, then records — itself — the
//! barrier from the engine's compute writes, the copy of the render into its image and a copy
//! of the image back to a host-visible buffer, submits with its own fence and reads the pixels.
//! After the fence, `HostRecording::completed` and `Renderer::finish` (bins grown when the frame
//! overflowed them; the host then records the frame again).
//!
//! Run: `cargo run --release -p texavatars-avatar --example embed_avatar -- AVATAR.safetensors`
//! (the rest pose of the template, neutral codes, the first training camera).

use std::path::Path;

use avatar::{Avatar, FrameInput, Renderer};
use engine::ash::vk;
use engine::{Context, ContextOptions};

#[path = "../../engine/examples/embed_in_host.rs"]
#[allow(dead_code)]
mod host;

type Error = Box<dyn std::error::Error>;

/// Frame `input` of the avatar file at `path` rendered inside the host's command buffer and
/// copied into the host's image; returns the image's texels read back (`[3H][W]`: the planar
/// render).
pub fn run(path: &Path, input: &FrameInput<'_>) -> Result<Vec<f32>, Error> {
    let host = host::create_host()?;
    let lent = host.lend();
    let dev = &host.device;
    let (w, h) = (input.camera.width, input.camera.height);
    let texels = 3 * w as usize * h as usize;
    let pixels = {
        // SAFETY: the handles are valid and outlive the context (destroyed below, after it).
        let ctx = unsafe { Context::from_raw(lent, ContextOptions::default())? };
        let avatar = Avatar::load(&ctx, path)?;
        let mut renderer = Renderer::new(&ctx, &avatar, w, h)?;
        let objects = HostObjects::new(&host, w, 3 * h)?;
        let mut complete = false;
        for _ in 0..2 {
            // SAFETY: the host begins its own command buffer (reset by the pool's flag).
            unsafe { dev.begin_command_buffer(objects.cmd, &vk::CommandBufferBeginInfo::default())? };
            // SAFETY: `cmd` is recording, on the engine's queue family, used by no other thread.
            let mut rec = unsafe { ctx.recorder_for_host(objects.cmd)? };
            renderer.record(&mut rec, &avatar, input)?;
            let recording = rec.finish_external();
            objects.record_copies(dev, renderer.image().raw().handle(), w, 3 * h);
            // SAFETY: the host ends and submits its command buffer, then waits on its fence.
            unsafe {
                dev.end_command_buffer(objects.cmd)?;
                let submit = vk::SubmitInfo::default().command_buffers(std::slice::from_ref(&objects.cmd));
                dev.queue_submit(host.queue, &[submit], objects.fence)?;
                dev.wait_for_fences(&[objects.fence], true, u64::MAX)?;
                dev.reset_fences(&[objects.fence])?;
            }
            // SAFETY: the fence of the submission containing the recording was waited.
            unsafe { recording.completed()? };
            if renderer.finish(&ctx)? {
                complete = true;
                break;
            }
        }
        if !complete {
            return Err("the tile intersections overflowed twice".into());
        }
        let pixels = objects.read(dev, texels)?;
        objects.destroy(dev);
        pixels
        // The context and its buffers drop here; the host's device stays alive.
    };
    // SAFETY: the engine released everything it created on the device.
    unsafe {
        host.device.destroy_device(None);
        host.instance.destroy_instance(None);
    }
    Ok(pixels)
}

/// The host's command pool and buffer, fence, image and readback buffer with their memory.
struct HostObjects {
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    image: vk::Image,
    image_memory: vk::DeviceMemory,
    readback: vk::Buffer,
    readback_memory: vk::DeviceMemory,
}

fn memory_type(host: &host::Host, bits: u32, flags: vk::MemoryPropertyFlags) -> Result<u32, Error> {
    // SAFETY: a query on the host's live physical device.
    let props = unsafe { host.instance.get_physical_device_memory_properties(host.physical_device) };
    (0..props.memory_type_count)
        .find(|&i| bits & (1 << i) != 0 && props.memory_types[i as usize].property_flags.contains(flags))
        .ok_or_else(|| format!("no memory type with {flags:?}").into())
}

impl HostObjects {
    fn new(host: &host::Host, width: u32, height: u32) -> Result<Self, Error> {
        let dev = &host.device;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(host.queue_family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid create infos on the host's device; everything is destroyed in `destroy`.
        unsafe {
            let pool = dev.create_command_pool(&pool_info, None)?;
            let alloc = vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1);
            let cmd = dev.allocate_command_buffers(&alloc)?[0];
            let fence = dev.create_fence(&vk::FenceCreateInfo::default(), None)?;
            let image_info = vk::ImageCreateInfo::default()
                .image_type(vk::ImageType::TYPE_2D)
                .format(vk::Format::R32_SFLOAT)
                .extent(vk::Extent3D { width, height, depth: 1 })
                .mip_levels(1)
                .array_layers(1)
                .samples(vk::SampleCountFlags::TYPE_1)
                .tiling(vk::ImageTiling::OPTIMAL)
                .usage(vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::TRANSFER_SRC)
                .initial_layout(vk::ImageLayout::UNDEFINED);
            let image = dev.create_image(&image_info, None)?;
            let req = dev.get_image_memory_requirements(image);
            let info = vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(memory_type(
                host,
                req.memory_type_bits,
                vk::MemoryPropertyFlags::DEVICE_LOCAL,
            )?);
            let image_memory = dev.allocate_memory(&info, None)?;
            dev.bind_image_memory(image, image_memory, 0)?;
            let bytes = 4 * u64::from(width) * u64::from(height);
            let buffer_info = vk::BufferCreateInfo::default().size(bytes).usage(vk::BufferUsageFlags::TRANSFER_DST);
            let readback = dev.create_buffer(&buffer_info, None)?;
            let req = dev.get_buffer_memory_requirements(readback);
            let visible = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
            let info = vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(memory_type(
                host,
                req.memory_type_bits,
                visible,
            )?);
            let readback_memory = dev.allocate_memory(&info, None)?;
            dev.bind_buffer_memory(readback, readback_memory, 0)?;
            Ok(Self { pool, cmd, fence, image, image_memory, readback, readback_memory })
        }
    }

    /// Records, after the engine's recording: compute writes → transfer, the render buffer into
    /// the image, the image into the readback buffer, transfer → host.
    fn record_copies(&self, dev: &engine::ash::Device, render: vk::Buffer, width: u32, height: u32) {
        let color =
            vk::ImageSubresourceRange::default().aspect_mask(vk::ImageAspectFlags::COLOR).level_count(1).layer_count(1);
        let layers = vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1);
        let region = vk::BufferImageCopy::default().image_subresource(layers).image_extent(vk::Extent3D {
            width,
            height,
            depth: 1,
        });
        // What the image's two transitions share; each sets its accesses and layouts on a copy.
        let image = vk::ImageMemoryBarrier::default()
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(self.image)
            .subresource_range(color);
        let transition =
            |(src, old), (dst, new)| image.src_access_mask(src).dst_access_mask(dst).old_layout(old).new_layout(new);
        let written = (vk::AccessFlags::TRANSFER_WRITE, vk::ImageLayout::TRANSFER_DST_OPTIMAL);
        let to_dst = transition((vk::AccessFlags::empty(), vk::ImageLayout::UNDEFINED), written);
        let to_src = transition(written, (vk::AccessFlags::TRANSFER_READ, vk::ImageLayout::TRANSFER_SRC_OPTIMAL));
        let compute_to_transfer = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE)
            .dst_access_mask(vk::AccessFlags::TRANSFER_READ);
        let to_host = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ);
        let stages = vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER;
        // SAFETY: the command buffer is recording; the image and buffers are the host's own and
        // the engine's render buffer, valid until the fence is waited.
        unsafe {
            self.barrier(dev, (stages, vk::PipelineStageFlags::TRANSFER), &[compute_to_transfer], &[to_dst]);
            dev.cmd_copy_buffer_to_image(
                self.cmd,
                render,
                self.image,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &[region],
            );
            self.barrier(dev, (vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::TRANSFER), &[], &[to_src]);
            dev.cmd_copy_image_to_buffer(
                self.cmd,
                self.image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                self.readback,
                &[region],
            );
            self.barrier(dev, (vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::HOST), &[to_host], &[]);
        }
    }

    /// Records a pipeline barrier `stages.0 → stages.1` with these memory and image barriers.
    fn barrier(
        &self,
        dev: &engine::ash::Device,
        stages: (vk::PipelineStageFlags, vk::PipelineStageFlags),
        memory: &[vk::MemoryBarrier<'_>],
        images: &[vk::ImageMemoryBarrier<'_>],
    ) {
        // SAFETY: the command buffer is recording; the barriers name the host's own image.
        unsafe {
            dev.cmd_pipeline_barrier(self.cmd, stages.0, stages.1, vk::DependencyFlags::empty(), memory, &[], images);
        }
    }

    /// The readback buffer's first `len` floats.
    fn read(&self, dev: &engine::ash::Device, len: usize) -> Result<Vec<f32>, Error> {
        // SAFETY: host-coherent memory of at least `4 len` bytes, written by a waited submission.
        unsafe {
            let ptr = dev.map_memory(self.readback_memory, 0, 4 * len as u64, vk::MemoryMapFlags::empty())?;
            let values = std::slice::from_raw_parts(ptr.cast::<f32>(), len).to_vec();
            dev.unmap_memory(self.readback_memory);
            Ok(values)
        }
    }

    fn destroy(self, dev: &engine::ash::Device) {
        // SAFETY: every submission using them was waited; these are the host's own objects.
        unsafe {
            dev.destroy_buffer(self.readback, None);
            dev.free_memory(self.readback_memory, None);
            dev.destroy_image(self.image, None);
            dev.free_memory(self.image_memory, None);
            dev.destroy_fence(self.fence, None);
            dev.destroy_command_pool(self.pool, None);
        }
    }
}

#[allow(dead_code)]
fn main() -> Result<(), Error> {
    let path = std::env::args().nth(1).ok_or("usage: embed_avatar AVATAR.safetensors")?;
    let file = avatar::AvatarFile::read(Path::new(&path))?;
    let id = &file.cameras.first().ok_or("the avatar has no cameras")?.id;
    let camera = file.training_camera(id).expect("listed");
    let input =
        FrameInput { vertices: &file.template.positions, expression: &[], pose: &[], emotion: &[], camera: &camera };
    let pixels = run(Path::new(&path), &input)?;
    let lit = pixels.iter().filter(|&&v| v != pixels[0]).count();
    println!(
        "rendered {}x{} into the host's image ({} of {} texels differ from the first)",
        camera.width,
        camera.height,
        lit,
        pixels.len()
    );
    Ok(())
}
