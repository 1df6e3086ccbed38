//! The swapchain of a presenter with everything sized by it: its images, their views and
//! framebuffers, and one render-finished semaphore per image (a semaphore the presentation
//! engine waits on is reused only once its image comes back from `vkAcquireNextImageKHR`).

use std::sync::Arc;

use ash::vk;

use crate::context::Shared;
use crate::error::{Error, Result, VkContext};

/// The usage every swapchain image needs: the render is copied in, the overlay drawn on top.
pub(crate) const REQUIRED_USAGE: vk::ImageUsageFlags = vk::ImageUsageFlags::from_raw(
    vk::ImageUsageFlags::TRANSFER_DST.as_raw() | vk::ImageUsageFlags::COLOR_ATTACHMENT.as_raw(),
);

/// What a swapchain is made with.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChainSpec {
    pub format: vk::SurfaceFormatKHR,
    pub present_mode: vk::PresentModeKHR,
    pub render_pass: vk::RenderPass,
}

pub(crate) struct Chain {
    shared: Arc<Shared>,
    pub loader: ash::khr::swapchain::Device,
    pub handle: vk::SwapchainKHR,
    pub images: Vec<vk::Image>,
    views: Vec<vk::ImageView>,
    pub framebuffers: Vec<vk::Framebuffer>,
    pub render_done: Vec<vk::Semaphore>,
    pub extent: vk::Extent2D,
    /// The images can be copied from (screenshots).
    pub readable: bool,
}

impl Chain {
    /// A swapchain for `wanted` (the window's size in pixels) replacing `old`; `None` when the
    /// surface has no area (a minimized window).
    pub(crate) fn new(
        shared: &Arc<Shared>,
        spec: &ChainSpec,
        wanted: (u32, u32),
        old: vk::SwapchainKHR,
    ) -> Result<Option<Self>> {
        let surface = shared.surface.as_ref().expect("a presenter's context has a surface");
        // SAFETY: the surface and physical device belong to this instance.
        let caps =
            unsafe { surface.loader.get_physical_device_surface_capabilities(shared.physical_device, surface.handle) }
                .vk_context(|| "vkGetPhysicalDeviceSurfaceCapabilitiesKHR".into())?;
        let extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D {
                width: wanted.0.clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                height: wanted.1.clamp(caps.min_image_extent.height, caps.max_image_extent.height),
            }
        };
        if extent.width == 0 || extent.height == 0 {
            return Ok(None);
        }
        if !caps.supported_usage_flags.contains(REQUIRED_USAGE) {
            return Err(Error::Present(format!(
                "the surface's images allow usage {:?}; the engine needs {REQUIRED_USAGE:?} (a copy in, an overlay on top)",
                caps.supported_usage_flags
            )));
        }
        let readable = caps.supported_usage_flags.contains(vk::ImageUsageFlags::TRANSFER_SRC);
        let usage = if readable { REQUIRED_USAGE | vk::ImageUsageFlags::TRANSFER_SRC } else { REQUIRED_USAGE };
        let mut count = caps.min_image_count.max(2);
        if caps.max_image_count > 0 {
            count = count.min(caps.max_image_count);
        }
        let alpha = [
            vk::CompositeAlphaFlagsKHR::OPAQUE,
            vk::CompositeAlphaFlagsKHR::INHERIT,
            vk::CompositeAlphaFlagsKHR::PRE_MULTIPLIED,
            vk::CompositeAlphaFlagsKHR::POST_MULTIPLIED,
        ]
        .into_iter()
        .find(|&a| caps.supported_composite_alpha.contains(a))
        .unwrap_or(vk::CompositeAlphaFlagsKHR::OPAQUE);
        let family = [shared.queue_family];
        let info = vk::SwapchainCreateInfoKHR::default()
            .surface(surface.handle)
            .min_image_count(count)
            .image_format(spec.format.format)
            .image_color_space(spec.format.color_space)
            .image_extent(extent)
            .image_array_layers(1)
            .image_usage(usage)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .queue_family_indices(&family)
            .pre_transform(caps.current_transform)
            .composite_alpha(alpha)
            .present_mode(spec.present_mode)
            .clipped(true)
            .old_swapchain(old);
        let loader = ash::khr::swapchain::Device::new(&shared.instance, &shared.device);
        // SAFETY: `info` refers to locals that outlive the call; the surface is alive and `old`
        // (if any) is retired by this call and destroyed by its owner afterwards.
        let handle = unsafe { loader.create_swapchain(&info, None) }.vk_context(|| "vkCreateSwapchainKHR".into())?;
        let mut chain = Self {
            shared: Arc::clone(shared),
            loader,
            handle,
            images: Vec::new(),
            views: Vec::new(),
            framebuffers: Vec::new(),
            render_done: Vec::new(),
            extent,
            readable,
        };
        chain.create_per_image(spec)?;
        Ok(Some(chain))
    }

    /// Views, framebuffers and semaphores; on error, `Drop` destroys what was made.
    fn create_per_image(&mut self, spec: &ChainSpec) -> Result<()> {
        let device = &self.shared.device;
        // SAFETY: the swapchain was just created on this device.
        self.images =
            unsafe { self.loader.get_swapchain_images(self.handle) }.vk_context(|| "vkGetSwapchainImagesKHR".into())?;
        for &image in &self.images {
            let view_info = vk::ImageViewCreateInfo::default()
                .image(image)
                .view_type(vk::ImageViewType::TYPE_2D)
                .format(spec.format.format)
                .subresource_range(color_range());
            // SAFETY: `image` belongs to this device's swapchain; the info is complete.
            let view =
                unsafe { device.create_image_view(&view_info, None) }.vk_context(|| "vkCreateImageView".into())?;
            self.views.push(view);
            let attachments = [view];
            let fb_info = vk::FramebufferCreateInfo::default()
                .render_pass(spec.render_pass)
                .attachments(&attachments)
                .width(self.extent.width)
                .height(self.extent.height)
                .layers(1);
            // SAFETY: the view matches the render pass's one attachment in format and samples.
            let fb =
                unsafe { device.create_framebuffer(&fb_info, None) }.vk_context(|| "vkCreateFramebuffer".into())?;
            self.framebuffers.push(fb);
            // SAFETY: default semaphore create info.
            let sem = unsafe { device.create_semaphore(&vk::SemaphoreCreateInfo::default(), None) }
                .vk_context(|| "vkCreateSemaphore".into())?;
            self.render_done.push(sem);
        }
        Ok(())
    }
}

/// The colour subresource of a single-level, single-layer image.
pub(crate) fn color_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange::default().aspect_mask(vk::ImageAspectFlags::COLOR).level_count(1).layer_count(1)
}

impl Drop for Chain {
    fn drop(&mut self) {
        let device = &self.shared.device;
        // SAFETY: the presenter waited for the queue before dropping a chain, so no command
        // buffer or presentation uses these objects; each is destroyed once.
        unsafe {
            for &sem in &self.render_done {
                device.destroy_semaphore(sem, None);
            }
            for &fb in &self.framebuffers {
                device.destroy_framebuffer(fb, None);
            }
            for &view in &self.views {
                device.destroy_image_view(view, None);
            }
            self.loader.destroy_swapchain(self.handle, None);
        }
    }
}
