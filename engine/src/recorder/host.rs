//! Copies between the engine's buffers and a host's images and buffers, recorded into a
//! [`Recorder`]: the composite's packed RGBA or its depth into the host's colour images or
//! buffers, and the host's depth into a buffer the rasterizer reads.
//!
//! The host owns the image or buffer, its memory and (for an image) its layout. The recorder
//! orders the *engine's* side against its own work (as every copy); the host's side is the
//! host's: an image must be in the layout it names when the copy runs (`TRANSFER_DST_OPTIMAL` or
//! `GENERAL` to be written, `TRANSFER_SRC_OPTIMAL` or `GENERAL` to be read), made with
//! `TRANSFER_DST` / `TRANSFER_SRC` usage (a buffer too), and the host's own barriers order its
//! earlier and later accesses to it (stage `TRANSFER`, access `TRANSFER_WRITE` /
//! `TRANSFER_READ`). A recording's first barrier orders everything before it in the command
//! buffer against the engine's commands; after the recording, the host orders its reads.

use ash::vk;

use super::Recorder;
use crate::buffer::BufferRange;
use crate::vk::hazard::BufferAccess;

/// A host's buffer of `size` bytes (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostBuffer {
    buffer: vk::Buffer,
    size: u64,
}

impl HostBuffer {
    /// The host's `buffer` of `size` bytes. `Err` for a null handle.
    ///
    /// # Safety
    /// `buffer` must be a live buffer of the device the recordings run on, at least `size`
    /// bytes, with `TRANSFER_DST` usage (written) or `TRANSFER_SRC` usage (read), not used by
    /// other commands while the copies may run except as the host's barriers order it, and
    /// outliving the submissions that copy it.
    pub unsafe fn new(buffer: vk::Buffer, size: u64) -> crate::Result<Self> {
        if buffer == vk::Buffer::null() {
            return Err(crate::Error::Input {
                what: "host buffer".into(),
                problem: "the buffer handle is null".into(),
            });
        }
        Ok(Self { buffer, size })
    }

    /// Bytes.
    pub fn size(&self) -> u64 {
        self.size
    }

    fn check(&self, offset: u64, bytes: u64, what: &str) {
        assert!(
            offset.checked_add(bytes).is_some_and(|end| end <= self.size),
            "{what}: {bytes} bytes at {offset} pass the host buffer's {} bytes",
            self.size
        );
    }
}

/// A host's 2D image, one mip level and one layer (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostImage {
    image: vk::Image,
    format: vk::Format,
    layout: vk::ImageLayout,
    width: u32,
    height: u32,
}

/// The formats the engine copies into or out of ([`HostImage::new`]), with their bytes per texel.
pub const HOST_IMAGE_FORMATS: [(vk::Format, u64); 4] = [
    (vk::Format::R8G8B8A8_UNORM, 4),
    (vk::Format::R16G16B16A16_SFLOAT, 8),
    (vk::Format::R32_SFLOAT, 4),
    (vk::Format::D32_SFLOAT, 4),
];

impl HostImage {
    /// The host's `image` of `format` and `width × height` texels, in `layout` whenever a
    /// recording's copy touches it. `Err` names a format the engine does not copy, a zero size,
    /// or a layout a copy cannot use.
    ///
    /// # Safety
    /// `image` must be a live 2D image of the device the recordings run on, of that format and
    /// size, with `TRANSFER_DST` usage (written) or `TRANSFER_SRC` usage (read), in `layout`
    /// when the copies run, and not used by other commands while they may run except as the
    /// host's own barriers order it; it must outlive the submissions that copy it.
    pub unsafe fn new(
        image: vk::Image,
        format: vk::Format,
        layout: vk::ImageLayout,
        width: u32,
        height: u32,
    ) -> crate::Result<Self> {
        let bad = |problem: String| Err(crate::Error::Input { what: "host image".into(), problem });
        if image == vk::Image::null() {
            return bad("the image handle is null".into());
        }
        if !HOST_IMAGE_FORMATS.iter().any(|&(f, _)| f == format) {
            let formats: Vec<vk::Format> = HOST_IMAGE_FORMATS.iter().map(|&(f, _)| f).collect();
            return bad(format!("{format:?} is not one of {formats:?}"));
        }
        if width == 0 || height == 0 {
            return bad(format!("{width}×{height} has no texels"));
        }
        let layouts =
            [vk::ImageLayout::GENERAL, vk::ImageLayout::TRANSFER_DST_OPTIMAL, vk::ImageLayout::TRANSFER_SRC_OPTIMAL];
        if !layouts.contains(&layout) {
            return bad(format!("layout {layout:?}: a copy needs one of {layouts:?}"));
        }
        Ok(Self { image, format, layout, width, height })
    }

    /// The format.
    pub fn format(&self) -> vk::Format {
        self.format
    }

    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Bytes per texel ([`HOST_IMAGE_FORMATS`]; `new` admits no other format).
    pub fn texel_bytes(&self) -> u64 {
        HOST_IMAGE_FORMATS.iter().find(|&&(f, _)| f == self.format).map_or(0, |&(_, bytes)| bytes)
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
    pub fn bytes(&self) -> u64 {
        self.texel_bytes() * u64::from(self.width) * u64::from(self.height)
    }

    fn region(&self, buffer_offset: u64) -> vk::BufferImageCopy {
        vk::BufferImageCopy::default()
            .buffer_offset(buffer_offset)
            .image_subresource(vk::ImageSubresourceLayers::default().aspect_mask(self.aspect()).layer_count(1))
            .image_extent(vk::Extent3D { width: self.width, height: self.height, depth: 1 })
    }

    fn check(&self, range: &BufferRange<'_>, what: &str, written: bool) {
        let layout =
            if written { vk::ImageLayout::TRANSFER_DST_OPTIMAL } else { vk::ImageLayout::TRANSFER_SRC_OPTIMAL };
        assert!(
            self.layout == layout || self.layout == vk::ImageLayout::GENERAL,
            "{what}: the image is in {:?}, a copy needs {layout:?} or GENERAL",
            self.layout
        );
        let bytes = self.bytes();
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
    /// Orders the engine's side of a copy with the host (`write`: the copy writes it) against
    /// this recording's other work and keeps its buffer alive until the fence.
    fn engine_side(&mut self, range: &BufferRange<'_>, write: bool) {
        let access = if write { vk::AccessFlags::TRANSFER_WRITE } else { vk::AccessFlags::TRANSFER_READ };
        self.track(&[BufferAccess {
            buffer: range.buffer.handle(),
            write,
            stage: vk::PipelineStageFlags::TRANSFER,
            access,
        }]);
        self.keep_buffer(range.buffer);
    }

    /// Checks a copy between `range` and the host's `image` (into the image when `into_image`)
    /// and tracks the engine's side of it: the copy's region, `None` for an empty range.
    fn image_copy(
        &mut self,
        range: &BufferRange<'_>,
        image: &HostImage,
        what: &str,
        into_image: bool,
    ) -> Option<vk::BufferImageCopy> {
        image.check(range, what, into_image);
        if range.bytes == 0 {
            return None;
        }
        self.engine_side(range, !into_image);
        Some(image.region(range.offset))
    }

    /// Copies `src` (the image's texels, row-major, tightly packed) into the host's `image`
    /// (whose creation vouched for it: [`HostImage::new`]).
    pub fn copy_buffer_to_host_image(&mut self, src: BufferRange<'_>, image: &HostImage) {
        let Some(region) = self.image_copy(&src, image, "copy into a host image", true) else { return };
        // SAFETY: the buffer is alive (kept) with TRANSFER_SRC usage and the range was checked
        // against the image's size; HostImage::new's caller vouched for the image, its usage and
        // its layout.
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
    pub fn copy_host_image_to_buffer(&mut self, image: &HostImage, dst: BufferRange<'_>) {
        let Some(region) = self.image_copy(&dst, image, "copy from a host image", false) else { return };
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

    /// Copies `src` into the host's buffer `dst` at byte `dst_offset`.
    pub fn copy_to_host_buffer(&mut self, src: BufferRange<'_>, dst: &HostBuffer, dst_offset: u64) {
        dst.check(dst_offset, src.bytes, "copy into a host buffer");
        if src.bytes == 0 {
            return;
        }
        self.engine_side(&src, false);
        let region = vk::BufferCopy { src_offset: src.offset, dst_offset, size: src.bytes };
        // SAFETY: the source is alive (kept) with TRANSFER_SRC usage; the destination range was
        // checked against the size HostBuffer::new's caller vouched for.
        unsafe { self.shared.device.cmd_copy_buffer(self.cmd, src.buffer.handle(), dst.buffer, &[region]) };
    }

    /// Copies `dst.bytes` bytes of the host's buffer `src` from byte `src_offset` into `dst`.
    pub fn copy_from_host_buffer(&mut self, src: &HostBuffer, src_offset: u64, dst: BufferRange<'_>) {
        src.check(src_offset, dst.bytes, "copy from a host buffer");
        if dst.bytes == 0 {
            return;
        }
        self.engine_side(&dst, true);
        let region = vk::BufferCopy { src_offset, dst_offset: dst.offset, size: dst.bytes };
        // SAFETY: as above, the engine's buffer written with TRANSFER_DST usage.
        unsafe { self.shared.device.cmd_copy_buffer(self.cmd, src.buffer, dst.buffer.handle(), &[region]) };
    }
}
