//! One presented frame: the copy of the staging pixels into the swapchain image, the caller's
//! overlay in the presenter's render pass, the optional read-back, the submission and the
//! present (see [`crate::present`]).

use ash::vk;

use super::swapchain::color_range;
use super::{PresentFrame, Presenter, Screenshot};
use crate::buffer::{Buffer, MemoryKind};
use crate::error::{Error, Result, VkContext};
use crate::kernels::present::unpack_rgb8;

impl Presenter {
    /// Copies the staging pixels into `frame`'s image, records `overlay` (given the command
    /// buffer inside the presenter's render pass and the extent), reads the image back when
    /// `screenshot` is set (the swapchain allows it: [`Presenter::can_screenshot`]), and
    /// presents. Returns the screenshot; a lost or suboptimal swapchain is recreated at the
    /// next acquire.
    pub fn present(
        &mut self,
        frame: PresentFrame,
        overlay: impl FnOnce(vk::CommandBuffer, vk::Extent2D),
        screenshot: bool,
    ) -> Result<Option<Screenshot>> {
        let chain = self.chain.as_ref().expect("a frame was acquired from this chain");
        let pixels = self.pixels.as_ref().expect("a chain with area has staging pixels");
        let n = chain.extent.width as usize * chain.extent.height as usize;
        if screenshot && !chain.readable {
            return Err(Error::Present("this surface's images cannot be read back (no TRANSFER_SRC usage)".into()));
        }
        if screenshot && self.capture.is_none() {
            self.capture = Some(Buffer::new_in(&self.shared, n, MemoryKind::Readback, "presenter screenshot")?);
        }
        let index = frame.image_index as usize;
        let (image, cmd, device) = (chain.images[index], self.command_buffer, &self.shared.device);
        let barrier = |cmd, src_stage, dst_stage, src_access, dst_access, old, new| {
            let b = [vk::ImageMemoryBarrier::default()
                .src_access_mask(src_access)
                .dst_access_mask(dst_access)
                .old_layout(old)
                .new_layout(new)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(color_range())];
            // SAFETY: recording into our command buffer; `image` is this chain's.
            unsafe {
                device.cmd_pipeline_barrier(cmd, src_stage, dst_stage, vk::DependencyFlags::empty(), &[], &[], &b)
            };
        };
        let memory = |src_stage, dst_stage, src_access, dst_access| {
            let b = [vk::MemoryBarrier::default().src_access_mask(src_access).dst_access_mask(dst_access)];
            // SAFETY: recording into our command buffer.
            unsafe {
                device.cmd_pipeline_barrier(cmd, src_stage, dst_stage, vk::DependencyFlags::empty(), &b, &[], &[])
            };
        };
        use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
        let region = [vk::BufferImageCopy::default()
            .image_subresource(
                vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1),
            )
            .image_extent(vk::Extent3D { width: chain.extent.width, height: chain.extent.height, depth: 1 })];
        // SAFETY: the previous frame's fence was waited in `acquire`, so the command buffer is
        // idle; every handle belongs to this device and lives until the fence is waited again.
        unsafe {
            device
                .reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())
                .vk_context(|| "vkResetCommandBuffer(presenter)".into())?;
            let begin = vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            device.begin_command_buffer(cmd, &begin).vk_context(|| "vkBeginCommandBuffer(presenter)".into())?;
        }
        // The staging pixels were written by an earlier submission's compute shader.
        memory(S::COMPUTE_SHADER, S::TRANSFER, A::SHADER_WRITE, A::TRANSFER_READ);
        barrier(cmd, S::TRANSFER, S::TRANSFER, A::empty(), A::TRANSFER_WRITE, L::UNDEFINED, L::TRANSFER_DST_OPTIMAL);
        // SAFETY: as above; the image is in TRANSFER_DST_OPTIMAL and the buffer holds `n` words.
        unsafe { device.cmd_copy_buffer_to_image(cmd, pixels.raw().handle(), image, L::TRANSFER_DST_OPTIMAL, &region) };
        barrier(
            cmd,
            S::TRANSFER,
            S::COLOR_ATTACHMENT_OUTPUT,
            A::TRANSFER_WRITE,
            A::COLOR_ATTACHMENT_READ | A::COLOR_ATTACHMENT_WRITE,
            L::TRANSFER_DST_OPTIMAL,
            L::COLOR_ATTACHMENT_OPTIMAL,
        );
        let pass = vk::RenderPassBeginInfo::default()
            .render_pass(self.spec.render_pass)
            .framebuffer(chain.framebuffers[index])
            .render_area(vk::Rect2D { offset: vk::Offset2D::default(), extent: chain.extent });
        // SAFETY: the framebuffer is this image's, made for this render pass and extent.
        unsafe { device.cmd_begin_render_pass(cmd, &pass, vk::SubpassContents::INLINE) };
        overlay(cmd, chain.extent);
        // SAFETY: the render pass begun above is still active (the overlay only draws in it).
        unsafe { device.cmd_end_render_pass(cmd) };
        let capture = if screenshot { self.capture.as_ref() } else { None };
        if let Some(capture) = capture {
            barrier(
                cmd,
                S::COLOR_ATTACHMENT_OUTPUT,
                S::TRANSFER,
                A::COLOR_ATTACHMENT_WRITE,
                A::TRANSFER_READ,
                L::COLOR_ATTACHMENT_OPTIMAL,
                L::TRANSFER_SRC_OPTIMAL,
            );
            // SAFETY: the image is in TRANSFER_SRC_OPTIMAL; the buffer holds `n` words.
            unsafe {
                device.cmd_copy_image_to_buffer(cmd, image, L::TRANSFER_SRC_OPTIMAL, capture.raw().handle(), &region)
            };
            memory(S::TRANSFER, S::HOST, A::TRANSFER_WRITE, A::HOST_READ);
            barrier(
                cmd,
                S::TRANSFER,
                S::BOTTOM_OF_PIPE,
                A::empty(),
                A::empty(),
                L::TRANSFER_SRC_OPTIMAL,
                L::PRESENT_SRC_KHR,
            );
        } else {
            barrier(
                cmd,
                S::COLOR_ATTACHMENT_OUTPUT,
                S::BOTTOM_OF_PIPE,
                A::COLOR_ATTACHMENT_WRITE,
                A::empty(),
                L::COLOR_ATTACHMENT_OPTIMAL,
                L::PRESENT_SRC_KHR,
            );
        }
        // SAFETY: recording state, ours.
        unsafe { device.end_command_buffer(cmd) }.vk_context(|| "vkEndCommandBuffer(presenter)".into())?;
        let waits = [self.acquired];
        let stages = [S::TRANSFER];
        let cmds = [cmd];
        let signals = [chain.render_done[index]];
        let submit = vk::SubmitInfo::default()
            .wait_semaphores(&waits)
            .wait_dst_stage_mask(&stages)
            .command_buffers(&cmds)
            .signal_semaphores(&signals);
        let swapchains = [chain.handle];
        let indices = [frame.image_index];
        let present =
            vk::PresentInfoKHR::default().wait_semaphores(&signals).swapchains(&swapchains).image_indices(&indices);
        self.shared.faults.before_submit("vkQueueSubmit(presenter)")?;
        let presented = self.shared.with_queue(|queue| {
            // SAFETY: the queue is held under the engine's lock; every handle in the infos is
            // alive, the semaphore waited on was signalled by this frame's acquire.
            unsafe {
                device.reset_fences(&[self.fence]).vk_context(|| "vkResetFences(presenter)".into())?;
                self.fence_will_signal = false;
                device.queue_submit(queue, &[submit], self.fence).vk_context(|| "vkQueueSubmit(presenter)".into())?;
                self.fence_will_signal = true;
                Ok::<_, Error>(chain.loader.queue_present(queue, &present))
            }
        })?;
        match presented {
            Ok(false) => {}
            Ok(true) | Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => self.stale = true,
            Err(e) => return Err(Error::vk("vkQueuePresentKHR", e)),
        }
        let Some(capture) = capture else { return Ok(None) };
        self.wait_frame()?;
        let (width, height) = (chain.extent.width, chain.extent.height);
        Ok(Some(Screenshot { width, height, rgb: unpack_rgb8(&capture.read(), self.order) }))
    }

    /// True when the swapchain's images can be read back ([`Presenter::present`]'s screenshot).
    pub fn can_screenshot(&self) -> bool {
        self.chain.as_ref().is_some_and(|c| c.readable)
    }

    /// Waits for the last frame's copy, overlay and present submission.
    pub fn wait_idle(&self) -> Result<()> {
        self.wait_frame()?;
        self.shared.wait_idle()
    }
}
