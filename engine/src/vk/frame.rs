//! Per-recording Vulkan objects — command pool and buffer, fence, descriptor pools, timestamp
//! query pools — recycled through a free list so a training loop allocates nothing per
//! iteration once warm.

use std::sync::Mutex;

use ash::vk;

use crate::context::Shared;
use crate::error::{Result, VkContext};

/// Timestamps per query pool; a recording that writes more chains another pool.
pub(crate) const QUERIES_PER_POOL: u32 = 512;
const SETS_PER_POOL: u32 = 256;
const STORAGE_BUFFERS_PER_POOL: u32 = 2048;
const TEXEL_BUFFERS_PER_POOL: u32 = 1024;

pub(crate) struct DescriptorPool {
    pub handle: vk::DescriptorPool,
    sets_left: u32,
    buffers_left: u32,
    texels_left: u32,
}

pub(crate) struct Frame {
    pub command_pool: vk::CommandPool,
    pub command_buffer: vk::CommandBuffer,
    pub fence: vk::Fence,
    pub descriptor_pools: Vec<DescriptorPool>,
    pub active_descriptor_pool: usize,
    pub query_pools: Vec<vk::QueryPool>,
}

impl Frame {
    fn create(shared: &Shared) -> Result<Self> {
        let device = &shared.device;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(shared.queue_family)
            .flags(vk::CommandPoolCreateFlags::TRANSIENT);
        // SAFETY: valid create info for this device.
        let command_pool =
            unsafe { device.create_command_pool(&pool_info, None) }.vk_context(|| "vkCreateCommandPool".into())?;
        shared.set_name(command_pool, "recorder command pool");
        let alloc = vk::CommandBufferAllocateInfo::default()
            .command_pool(command_pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool was just created on this device.
        let command_buffer = match unsafe { device.allocate_command_buffers(&alloc) } {
            Ok(b) => b[0],
            Err(e) => {
                // SAFETY: the pool is unused.
                unsafe { device.destroy_command_pool(command_pool, None) };
                return Err(crate::Error::vk("vkAllocateCommandBuffers", e));
            }
        };
        shared.set_name(command_buffer, "recorder command buffer");
        // SAFETY: default fence create info.
        let fence = match unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) } {
            Ok(f) => f,
            Err(e) => {
                // SAFETY: the pool (and its buffer) are unused.
                unsafe { device.destroy_command_pool(command_pool, None) };
                return Err(crate::Error::vk("vkCreateFence", e));
            }
        };
        shared.set_name(fence, "recorder fence");
        Ok(Self {
            command_pool,
            command_buffer,
            fence,
            descriptor_pools: Vec::new(),
            active_descriptor_pool: 0,
            query_pools: Vec::new(),
        })
    }

    /// A descriptor set for `layout` with `buffers` storage-buffer and `texels` uniform
    /// texel-buffer descriptors.
    pub fn allocate_set(
        &mut self,
        shared: &Shared,
        layout: vk::DescriptorSetLayout,
        buffers: u32,
        texels: u32,
    ) -> Result<vk::DescriptorSet> {
        assert!(
            buffers <= STORAGE_BUFFERS_PER_POOL && texels <= TEXEL_BUFFERS_PER_POOL,
            "a kernel with {buffers} + {texels} bindings exceeds the descriptor pool size"
        );
        loop {
            if self.active_descriptor_pool == self.descriptor_pools.len() {
                self.descriptor_pools.push(create_descriptor_pool(shared)?);
            }
            let pool = &mut self.descriptor_pools[self.active_descriptor_pool];
            if pool.sets_left >= 1 && pool.buffers_left >= buffers && pool.texels_left >= texels {
                pool.sets_left -= 1;
                pool.buffers_left -= buffers;
                pool.texels_left -= texels;
                let layouts = [layout];
                let info = vk::DescriptorSetAllocateInfo::default().descriptor_pool(pool.handle).set_layouts(&layouts);
                // SAFETY: the pool has room (tracked above) and the layout is alive (its kernel is
                // kept by the recorder).
                let sets = unsafe { shared.device.allocate_descriptor_sets(&info) }
                    .vk_context(|| "vkAllocateDescriptorSets".into())?;
                return Ok(sets[0]);
            }
            self.active_descriptor_pool += 1;
        }
    }

    /// The query pool holding timestamp `index`, creating pools as needed; returns whether the
    /// pool is new to this recording (and so must be reset before use).
    pub fn query_pool_for(&mut self, shared: &Shared, index: u32) -> Result<vk::QueryPool> {
        let pool_index = (index / QUERIES_PER_POOL) as usize;
        while self.query_pools.len() <= pool_index {
            let info =
                vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(QUERIES_PER_POOL);
            // SAFETY: valid create info.
            let pool =
                unsafe { shared.device.create_query_pool(&info, None) }.vk_context(|| "vkCreateQueryPool".into())?;
            shared.set_name(pool, "recorder timestamps");
            self.query_pools.push(pool);
        }
        Ok(self.query_pools[pool_index])
    }

    fn reset(&mut self, shared: &Shared) -> Result<()> {
        let device = &shared.device;
        // SAFETY: the frame's fence has signalled (or it was never submitted), so nothing in
        // these pools is in use.
        unsafe {
            device
                .reset_command_pool(self.command_pool, vk::CommandPoolResetFlags::empty())
                .vk_context(|| "vkResetCommandPool".into())?;
            device.reset_fences(&[self.fence]).vk_context(|| "vkResetFences".into())?;
            for pool in &mut self.descriptor_pools {
                device
                    .reset_descriptor_pool(pool.handle, vk::DescriptorPoolResetFlags::empty())
                    .vk_context(|| "vkResetDescriptorPool".into())?;
                pool.sets_left = SETS_PER_POOL;
                pool.buffers_left = STORAGE_BUFFERS_PER_POOL;
                pool.texels_left = TEXEL_BUFFERS_PER_POOL;
            }
        }
        self.active_descriptor_pool = 0;
        Ok(())
    }

    fn destroy(self, device: &ash::Device) {
        // SAFETY: called only when the frame is idle (after its fence, or at shutdown after
        // `vkQueueWaitIdle`).
        unsafe {
            for pool in &self.descriptor_pools {
                device.destroy_descriptor_pool(pool.handle, None);
            }
            for &pool in &self.query_pools {
                device.destroy_query_pool(pool, None);
            }
            device.destroy_fence(self.fence, None);
            device.destroy_command_pool(self.command_pool, None);
        }
    }
}

fn create_descriptor_pool(shared: &Shared) -> Result<DescriptorPool> {
    let sizes = [
        vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: STORAGE_BUFFERS_PER_POOL },
        vk::DescriptorPoolSize {
            ty: vk::DescriptorType::UNIFORM_TEXEL_BUFFER,
            descriptor_count: TEXEL_BUFFERS_PER_POOL,
        },
    ];
    let info = vk::DescriptorPoolCreateInfo::default().max_sets(SETS_PER_POOL).pool_sizes(&sizes);
    // SAFETY: valid create info.
    let handle =
        unsafe { shared.device.create_descriptor_pool(&info, None) }.vk_context(|| "vkCreateDescriptorPool".into())?;
    shared.set_name(handle, "recorder descriptors");
    Ok(DescriptorPool {
        handle,
        sets_left: SETS_PER_POOL,
        buffers_left: STORAGE_BUFFERS_PER_POOL,
        texels_left: TEXEL_BUFFERS_PER_POOL,
    })
}

/// Free frames, reused by later recorders.
#[derive(Default)]
pub(crate) struct FramePool {
    free: Mutex<Vec<Frame>>,
}

impl FramePool {
    pub fn acquire(&self, shared: &Shared) -> Result<Frame> {
        let reused = self.free.lock().unwrap_or_else(|e| e.into_inner()).pop();
        match reused {
            Some(frame) => Ok(frame),
            None => Frame::create(shared),
        }
    }

    /// Resets an idle frame and keeps it for reuse (destroys it if the reset fails).
    pub fn release(&self, shared: &Shared, mut frame: Frame) {
        match frame.reset(shared) {
            Ok(()) => self.free.lock().unwrap_or_else(|e| e.into_inner()).push(frame),
            Err(_) => frame.destroy(&shared.device),
        }
    }

    pub fn destroy_all(&self, device: &ash::Device) {
        for frame in self.free.lock().unwrap_or_else(|e| e.into_inner()).drain(..) {
            frame.destroy(device);
        }
    }
}
