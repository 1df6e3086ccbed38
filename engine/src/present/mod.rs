//! Presentation: the engine's compute render shown in a window, on the engine's own device.
//!
//! A [`Context::for_window`] context owns the window's surface; a [`Presenter`] owns the
//! swapchain, a render pass over its images (for an overlay such as a UI) and the per-frame
//! synchronization. Per frame:
//! 1. [`Presenter::acquire`] takes the next image (`None` while the window has no area; a lost,
//!    out-of-date or resized swapchain is recreated first) — its extent is the size to render at;
//! 2. the caller records its render, then [`Presenter::record_pack`] (planar RGB `[3][H][W]` of
//!    that extent → the presenter's staging pixels, [`crate::kernels::present`]) into an engine
//!    recorder, and submits it;
//! 3. [`Presenter::present`] copies the staging pixels into the image, runs the caller's overlay
//!    inside the presenter's render pass, optionally reads the finished image back (a
//!    screenshot, exactly what is presented), and queues the present.
//!
//! Formats: the first of `B8G8R8A8_UNORM`, `R8G8B8A8_UNORM`, `B8G8R8A8_SRGB`, `R8G8B8A8_SRGB`
//! (sRGB-nonlinear colour space) the surface offers and the device can copy to and draw on. The
//! render's values are display-encoded (as the datasets' PNGs), so they are copied as bytes with
//! no conversion; an overlay drawing on an `_SRGB` view must know it ([`Presenter::is_srgb`]).
//! Present mode: FIFO with vsync, else IMMEDIATE, MAILBOX or FIFO, whichever comes first.
//!
//! One frame in flight: `acquire` waits for the previous frame's copy and overlay, and the
//! caller's render submission is waited for before `present` records (queue order and a barrier
//! would do, but the caller waits anyway to read its GPU timings).

mod format;
mod frame;
pub(crate) mod surface;
mod swapchain;

use std::sync::Arc;

use ash::vk;

use crate::buffer::{Buffer, MemoryKind};
use crate::context::{Context, Shared};
use crate::error::{Error, Result, VkContext};
use crate::kernels::present::{ByteOrder, PlanarImage, PresentPack};
use crate::recorder::Recorder;
use format::{choose_format, choose_present_mode};
pub use surface::PresentTarget;
use swapchain::{Chain, ChainSpec};

/// How long [`Presenter::acquire`] waits for an image before it reports none (so a frame loop
/// never blocks on a presentation engine that holds every image).
const ACQUIRE_TIMEOUT_NS: u64 = 1_000_000_000;

/// How a presenter presents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PresenterOptions {
    /// Wait for vertical blank (FIFO); otherwise present as soon as a frame is ready.
    pub vsync: bool,
}

/// An acquired swapchain image, to be handed back to [`Presenter::present`].
#[derive(Debug)]
#[must_use = "an acquired image must be presented"]
pub struct PresentFrame {
    image_index: u32,
    extent: (u32, u32),
}

impl PresentFrame {
    /// `(width, height)` in pixels: the size to render this frame at.
    pub fn extent(&self) -> (u32, u32) {
        self.extent
    }
}

/// A presented image read back: 8-bit RGB, row-major, `width × height`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Screenshot {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `3 · width · height` bytes.
    pub rgb: Vec<u8>,
}

/// Swapchain, render pass and frame synchronization for one window (module docs).
pub struct Presenter {
    shared: Arc<Shared>,
    spec: ChainSpec,
    order: ByteOrder,
    chain: Option<Chain>,
    /// The window's size in pixels as last reported; the swapchain follows it.
    wanted: (u32, u32),
    stale: bool,
    pack: PresentPack,
    pixels: Option<Buffer<u32>>,
    capture: Option<Buffer<u32>>,
    command_pool: vk::CommandPool,
    command_buffer: vk::CommandBuffer,
    fence: vk::Fence,
    /// The fence is signalled or a submitted batch will signal it; false between its reset and a
    /// successful submit (a failed frame), so no wait is ever made on a fence nothing signals.
    fence_will_signal: bool,
    acquired: vk::Semaphore,
}

impl std::fmt::Debug for Presenter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Presenter")
            .field("format", &self.spec.format.format)
            .field("present_mode", &self.spec.present_mode)
            .field("extent", &self.chain.as_ref().map(|c| c.extent))
            .finish_non_exhaustive()
    }
}

fn create_render_pass(device: &ash::Device, format: vk::Format) -> Result<vk::RenderPass> {
    // The image arrives with the render copied in (COLOR_ATTACHMENT_OPTIMAL by a barrier) and
    // leaves the same way; the barriers around the pass do the layout work.
    let attachment = [vk::AttachmentDescription::default()
        .format(format)
        .samples(vk::SampleCountFlags::TYPE_1)
        .load_op(vk::AttachmentLoadOp::LOAD)
        .store_op(vk::AttachmentStoreOp::STORE)
        .stencil_load_op(vk::AttachmentLoadOp::DONT_CARE)
        .stencil_store_op(vk::AttachmentStoreOp::DONT_CARE)
        .initial_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
        .final_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)];
    let color = [vk::AttachmentReference::default().attachment(0).layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)];
    let subpass = [vk::SubpassDescription::default()
        .pipeline_bind_point(vk::PipelineBindPoint::GRAPHICS)
        .color_attachments(&color)];
    let info = vk::RenderPassCreateInfo::default().attachments(&attachment).subpasses(&subpass);
    // SAFETY: `info` refers to locals that outlive the call.
    unsafe { device.create_render_pass(&info, None) }.vk_context(|| "vkCreateRenderPass".into())
}

impl Presenter {
    /// A presenter for `ctx`'s window (made by [`Context::for_window`]), whose drawable area is
    /// `size` pixels now.
    pub fn new(ctx: &Context, size: (u32, u32), options: PresenterOptions) -> Result<Self> {
        let shared = Arc::clone(&ctx.shared);
        let (format, order) = choose_format(&shared)?;
        let present_mode = choose_present_mode(&shared, options.vsync)?;
        let pack = PresentPack::new(ctx)?;
        let device = &shared.device;
        let render_pass = create_render_pass(device, format.format)?;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(shared.queue_family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // Built step by step: if a step fails, Drop destroys what was made (null handles are
        // ignored by the destroy calls, and no fence means nothing to wait for).
        let mut presenter = Self {
            spec: ChainSpec { format, present_mode, render_pass },
            order,
            chain: None,
            wanted: size,
            stale: true,
            pack,
            pixels: None,
            capture: None,
            command_pool: vk::CommandPool::null(),
            command_buffer: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            fence_will_signal: false,
            acquired: vk::Semaphore::null(),
            shared: Arc::clone(&shared),
        };
        // SAFETY: valid create infos for this device; each handle is owned by `presenter`,
        // whose Drop destroys the non-null ones.
        unsafe {
            presenter.command_pool =
                device.create_command_pool(&pool_info, None).vk_context(|| "vkCreateCommandPool".into())?;
            let alloc = vk::CommandBufferAllocateInfo::default()
                .command_pool(presenter.command_pool)
                .level(vk::CommandBufferLevel::PRIMARY)
                .command_buffer_count(1);
            presenter.command_buffer =
                device.allocate_command_buffers(&alloc).vk_context(|| "vkAllocateCommandBuffers".into())?[0];
            let signalled = vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED);
            presenter.fence = device.create_fence(&signalled, None).vk_context(|| "vkCreateFence".into())?;
            presenter.fence_will_signal = true;
            presenter.acquired = device
                .create_semaphore(&vk::SemaphoreCreateInfo::default(), None)
                .vk_context(|| "vkCreateSemaphore".into())?;
        }
        shared.set_name(render_pass, "presenter render pass");
        Ok(presenter)
    }

    /// The swapchain's format (the overlay's render pass attachment).
    pub fn format(&self) -> vk::Format {
        self.spec.format.format
    }

    /// True when the images are viewed as `_SRGB` (an overlay's blending runs in linear light).
    pub fn is_srgb(&self) -> bool {
        matches!(self.spec.format.format, vk::Format::B8G8R8A8_SRGB | vk::Format::R8G8B8A8_SRGB)
    }

    /// The present mode in use.
    pub fn present_mode(&self) -> vk::PresentModeKHR {
        self.spec.present_mode
    }

    /// The render pass the overlay of [`Presenter::present`] draws in (one colour attachment,
    /// the swapchain's format, loaded and stored): what an overlay renderer is built for.
    pub fn render_pass(&self) -> vk::RenderPass {
        self.spec.render_pass
    }

    /// Runs `body` with the queue (under the engine's queue lock) and a command pool of its
    /// family, for an overlay's own uploads (e.g. a UI's font texture). `body` must finish the
    /// work it submits before returning.
    pub fn with_upload_queue<R>(&self, body: impl FnOnce(vk::Queue, vk::CommandPool) -> R) -> R {
        self.shared.with_queue(|queue| body(queue, self.command_pool))
    }

    /// Tells the presenter the window's drawable size changed; the swapchain is recreated at the
    /// next [`Presenter::acquire`].
    pub fn resize(&mut self, size: (u32, u32)) {
        if size != self.wanted {
            self.wanted = size;
            self.stale = true;
        }
    }

    /// Waits for the last frame's fence, bounded by the context's fence timeout; fails as the
    /// device does once it is lost (`crate::fault`).
    fn wait_frame(&self) -> Result<()> {
        if !self.fence_will_signal {
            return Ok(());
        }
        const WHAT: &str = "vkWaitForFences(presenter)";
        let faults = &self.shared.faults;
        faults.before_wait(WHAT)?;
        match self.wait_fence(faults.timeout_ns()) {
            Ok(()) => Ok(()),
            Err(vk::Result::TIMEOUT) => Err(faults.timed_out(WHAT)),
            Err(e) => Err(faults.observe(Error::vk(WHAT, e))),
        }
    }

    fn wait_fence(&self, timeout_ns: u64) -> std::result::Result<(), vk::Result> {
        // SAFETY: the fence belongs to this device.
        unsafe { self.shared.device.wait_for_fences(&[self.fence], true, timeout_ns) }
    }

    fn recreate(&mut self) -> Result<()> {
        self.wait_frame()?;
        self.shared.wait_idle()?;
        let old = self.chain.take();
        let old_handle = old.as_ref().map_or(vk::SwapchainKHR::null(), |c| c.handle);
        let new = Chain::new(&self.shared, &self.spec, self.wanted, old_handle);
        drop(old);
        self.chain = new?;
        self.stale = false;
        if let Some(chain) = &self.chain {
            let n = chain.extent.width as usize * chain.extent.height as usize;
            if self.pixels.as_ref().is_none_or(|b| b.len() != n) {
                self.pixels = Some(Buffer::new_in(&self.shared, n, MemoryKind::DeviceLocal, "presenter pixels")?);
                self.capture = None;
            }
        }
        Ok(())
    }

    /// Acquires the next image (module docs); `None` while the window has no area or no image
    /// came within a second.
    pub fn acquire(&mut self) -> Result<Option<PresentFrame>> {
        for _ in 0..3 {
            if self.stale || self.chain.is_none() {
                self.recreate()?;
            }
            let Some(chain) = &self.chain else { return Ok(None) };
            self.wait_frame()?;
            // SAFETY: the semaphore is unsignalled with no pending operation (the frame that
            // waited on it completed: its fence was waited above).
            let acquired = unsafe {
                chain.loader.acquire_next_image(chain.handle, ACQUIRE_TIMEOUT_NS, self.acquired, vk::Fence::null())
            };
            match acquired {
                Ok((index, suboptimal)) => {
                    // A suboptimal image is still presentable: show it, recreate after.
                    self.stale |= suboptimal;
                    let extent = (chain.extent.width, chain.extent.height);
                    return Ok(Some(PresentFrame { image_index: index, extent }));
                }
                Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => self.stale = true,
                // No image within the timeout (a compositor holding them all while the window is
                // hidden): nothing to present now; the semaphore was not signalled.
                Err(vk::Result::TIMEOUT | vk::Result::NOT_READY) => return Ok(None),
                Err(e) => return Err(Error::vk("vkAcquireNextImageKHR", e)),
            }
        }
        Err(Error::Present("the swapchain stayed out of date after being recreated three times".into()))
    }

    /// Records the pack of the planar RGB `image` (`[3][H][W]` of `frame`'s extent, from its
    /// start) into the staging pixels that [`Presenter::present`] copies to the screen.
    pub fn record_pack(&self, rec: &mut Recorder, frame: &PresentFrame, image: &Buffer<f32>) {
        let pixels = self.pixels.as_ref().expect("a chain with area has staging pixels");
        let n = frame.extent.0 as usize * frame.extent.1 as usize;
        rec.scope("present.pack", |rec| {
            self.pack.record(rec, PlanarImage { planes: image, pixels: n }, self.order, pixels)
        });
    }
}

impl Drop for Presenter {
    fn drop(&mut self) {
        // Best effort: the frame's objects must be idle before they are destroyed, on a lost
        // context too (the real fence and queue are waited for, not the fault plan's).
        if self.fence_will_signal {
            let _ = self.wait_fence(self.shared.faults.timeout_ns());
        }
        let _ = self.shared.queue_wait_idle();
        drop(self.chain.take());
        let device = &self.shared.device;
        // SAFETY: the queue is idle, so nothing uses these; null handles (a failed `new`) are
        // ignored by Vulkan's destroy functions.
        unsafe {
            device.destroy_semaphore(self.acquired, None);
            device.destroy_fence(self.fence, None);
            device.destroy_command_pool(self.command_pool, None);
            device.destroy_render_pass(self.spec.render_pass, None);
        }
    }
}
