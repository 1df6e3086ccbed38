//! Copies between the engine's buffers and a host's images, recorded into a [`Recorder`]: the
//! composite's packed RGBA or its depth into the host's colour images, and the host's depth
//! image into a buffer the rasterizer reads.
//!
//! The host owns the image, its memory and its layout. The recorder orders the *buffer* side
//! against its own work (as every copy); the image side is the host's: the image must be in the
//! [`HostImage::layout`] it names when the copy runs (`TRANSFER_DST_OPTIMAL` or `GENERAL` to be
//! written, `TRANSFER_SRC_OPTIMAL` or `GENERAL` to be read), made with `TRANSFER_DST` /
//! `TRANSFER_SRC` usage, and the host's own barriers order its earlier and later accesses to it
//! (stage `TRANSFER`, access `TRANSFER_WRITE` / `TRANSFER_READ`).

use ash::vk;

use super::Recorder;
use crate::buffer::BufferRange;
use crate::vk::hazard::BufferAccess;

/// A host's 2D image, one mip level and one layer (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostImage {
    /// The image.
    pub image: vk::Image,
    /// Its format: it decides the texel size and the aspect (depth formats copy their depth).
    pub format: vk::Format,
    /// The layout it is in when the copy runs.
    pub layout: vk::ImageLayout,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
}

impl HostImage {
    /// Bytes per texel of the formats the engine copies (`None` for others).
    pub fn texel_bytes(&self) -> Option<u64> {
        match self.format {
            vk::Format::R8G8B8A8_UNORM | vk::Format::R32_SFLOAT | vk::Format::D32_SFLOAT => Some(4),
            vk::Format::R16G16B16A16_SFLOAT => Some(8),
            _ => None,
        }
    }

    /// The aspect a copy touches.
    fn aspect(&self) -> vk::ImageAspectFlags {
        if self.format == vk::Format::D32_SFLOAT {
            vk::ImageAspectFlags::DEPTH
        } else {
            vk::ImageAspectFlags::COLOR
        }
    }

    /// Bytes of the whole image's texels, tightly packed.
    pub fn bytes(&self) -> Option<u64> {
        Some(self.texel_bytes()? * u64::from(self.width) * u64::from(self.height))
    }

    fn region(&self, buffer_offset: u64) -> vk::BufferImageCopy {
        vk::BufferImageCopy::default()
            .buffer_offset(buffer_offset)
            .image_subresource(vk::ImageSubresourceLayers::default().aspect_mask(self.aspect()).layer_count(1))
            .image_extent(vk::Extent3D { width: self.width, height: self.height, depth: 1 })
    }

    fn check(&self, range: &BufferRange<'_>, what: &str) {
        let bytes = self.bytes().unwrap_or_else(|| panic!("{what}: the engine does not copy {:?} images", self.format));
        assert_eq!(
            range.bytes,
            bytes,
            "{what}: \"{}\" range of {} bytes for a {}×{} {:?} image of {bytes}",
            range.buffer.name(),
            range.bytes,
            self.width,
            self.height,
            self.format
        );
        assert_eq!(range.offset % 4, 0, "{what}: the buffer offset must be a multiple of 4");
    }
}

impl Recorder {
    /// Copies `src` (the image's texels, row-major, tightly packed) into the host's `image`.
    ///
    /// # Safety
    /// `image` must be a live image of this context's device with the module docs' usage and
    /// layout, not used by any other command while this recording's copy may run except as the
    /// host's own barriers order it.
    pub unsafe fn copy_buffer_to_host_image(&mut self, src: BufferRange<'_>, image: &HostImage) {
        image.check(&src, "copy into a host image");
        if src.bytes == 0 {
            return;
        }
        self.track(&[BufferAccess {
            buffer: src.buffer.handle(),
            write: false,
            stage: vk::PipelineStageFlags::TRANSFER,
            access: vk::AccessFlags::TRANSFER_READ,
        }]);
        self.keep_buffer(src.buffer);
        let region = image.region(src.offset);
        // SAFETY: the buffer is alive (kept) with TRANSFER_SRC usage and the range was checked
        // against the image's size; the caller guarantees the image, its usage and its layout.
        unsafe {
            self.shared.device.cmd_copy_buffer_to_image(
                self.cmd,
                src.buffer.handle(),
                image.image,
                image.layout,
                &[region],
            )
        };
    }

    /// Copies the host's `image` (a depth image's depth aspect) into `dst`, row-major, tightly
    /// packed.
    ///
    /// # Safety
    /// As [`Recorder::copy_buffer_to_host_image`], the image being read.
    pub unsafe fn copy_host_image_to_buffer(&mut self, image: &HostImage, dst: BufferRange<'_>) {
        image.check(&dst, "copy from a host image");
        if dst.bytes == 0 {
            return;
        }
        self.track(&[BufferAccess {
            buffer: dst.buffer.handle(),
            write: true,
            stage: vk::PipelineStageFlags::TRANSFER,
            access: vk::AccessFlags::TRANSFER_WRITE,
        }]);
        self.keep_buffer(dst.buffer);
        let region = image.region(dst.offset);
        // SAFETY: as above, the buffer written with TRANSFER_DST usage.
        unsafe {
            self.shared.device.cmd_copy_image_to_buffer(
                self.cmd,
                image.image,
                image.layout,
                dst.buffer.handle(),
                &[region],
            )
        };
    }
}
