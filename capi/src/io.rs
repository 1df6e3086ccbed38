//! What a frame reads besides its pose and writes besides its buffers, for renderers and scenes
//! alike: the host camera, the host's depth (convention, values or image) and the host's
//! colour and depth images written after the frame. Each is checked when it is set, so a
//! record never fails on them after it began writing into the host's command buffer.

use avatar::camera::Camera;
use avatar::{DepthConvention, Renderer, Scene};
use engine::ash::vk::{self, Handle};
use engine::{Buffer, HostImage, Recorder};

use crate::status::{array, floats, invalid, Failure};

/// How the host's depth values relate to view depth (camera-space z): a `TXAV_DEPTH_*` value.
pub type TxavDepthConvention = u32;
/// No occlusion: frames are rendered over nothing (the default).
pub const TXAV_DEPTH_NONE: TxavDepthConvention = 0;
/// The host's values are view depth itself, in the camera's units.
pub const TXAV_DEPTH_LINEAR: TxavDepthConvention = 1;
/// A Vulkan perspective depth buffer, `near` → 0 and `far` → 1 (`far` may be `INFINITY`).
pub const TXAV_DEPTH_STANDARD: TxavDepthConvention = 2;
/// A reversed-Z perspective depth buffer, `near` → 1 and `far` → 0 (`far` may be `INFINITY`).
pub const TXAV_DEPTH_REVERSED: TxavDepthConvention = 3;

/// The convention `kind` names (`near` and `far` only for the perspective ones).
pub(crate) fn convention(kind: TxavDepthConvention, near: f32, far: f32) -> Result<Option<DepthConvention>, Failure> {
    Ok(match kind {
        TXAV_DEPTH_NONE => None,
        TXAV_DEPTH_LINEAR => Some(DepthConvention::LinearViewDepth),
        TXAV_DEPTH_STANDARD => Some(DepthConvention::Perspective { near, far, reversed: false }),
        TXAV_DEPTH_REVERSED => Some(DepthConvention::Perspective { near, far, reversed: true }),
        other => {
            return Err(invalid(format!("depth convention {other}: one of TXAV_DEPTH_NONE … TXAV_DEPTH_REVERSED")))
        }
    })
}

/// The camera of `k` and `world_to_camera` (as `txav_renderer_set_camera` documents)
/// for an image of `size`: its layout checked, its values by the caller.
///
/// # Safety
/// `k` must be null or hold 9 readable floats, `world_to_camera` null or 16.
pub(crate) unsafe fn host_camera(
    k: *const f32,
    world_to_camera: *const f32,
    size: (u32, u32),
) -> Result<Camera, Failure> {
    // SAFETY: the caller guarantees 9 and 16 readable floats.
    let (k, m) = unsafe { (array::<9>(k, "k")?, array::<16>(world_to_camera, "world_to_camera")?) };
    if [k[1], k[3], k[6], k[7], k[8] - 1.0].iter().any(|&x| x != 0.0) {
        return Err(invalid(format!("k = {k:?} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")));
    }
    // The renderer reads only the top three rows; a projective last row would be ignored
    // silently, which is how a transposed (column-major) matrix would slip through.
    if m[12..] != [0.0, 0.0, 0.0, 1.0] {
        return Err(invalid(format!(
            "world_to_camera's last row is {:?}; it must be exactly [0, 0, 0, 1] (a row-major rigid transform)",
            &m[12..]
        )));
    }
    let mut w2c = [[0.0; 4]; 4];
    (0..16).for_each(|i| w2c[i / 4][i % 4] = m[i]);
    let (width, height) = size;
    Ok(Camera { id: "host".into(), width, height, fx: k[0], fy: k[4], cx: k[2], cy: k[5], world_to_camera: w2c })
}

/// What the host's images are for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    /// The premultiplied RGBA written after the frame.
    Color,
    /// The view depth written after the frame.
    Depth,
    /// The host's depth read before the frame.
    HostDepth,
}

impl Role {
    fn what(self) -> &'static str {
        match self {
            Role::Color => "colour target",
            Role::Depth => "depth target",
            Role::HostDepth => "host depth",
        }
    }

    fn formats(self) -> &'static [vk::Format] {
        match self {
            Role::Color => &[vk::Format::R8G8B8A8_UNORM, vk::Format::R16G16B16A16_SFLOAT],
            // A copy into a depth aspect must hold values in [0, 1], and view depth does not.
            Role::Depth => &[vk::Format::R32_SFLOAT],
            Role::HostDepth => &[vk::Format::D32_SFLOAT, vk::Format::R32_SFLOAT],
        }
    }

    fn layouts(self) -> [vk::ImageLayout; 2] {
        match self {
            Role::Color | Role::Depth => [vk::ImageLayout::TRANSFER_DST_OPTIMAL, vk::ImageLayout::GENERAL],
            Role::HostDepth => [vk::ImageLayout::TRANSFER_SRC_OPTIMAL, vk::ImageLayout::GENERAL],
        }
    }
}

/// The host's image for `role` in a frame of `size`, checked (`None` for a null handle).
///
/// # Safety
/// A non-null `image` must be what [`HostImage::new`] requires for as long as it stays set.
pub(crate) unsafe fn host_image(
    role: Role,
    size: (u32, u32),
    image: u64,
    format: i32,
    layout: i32,
    extent: (u32, u32),
) -> Result<Option<HostImage>, Failure> {
    if image == 0 {
        return Ok(None);
    }
    let what = role.what();
    let (format, layout) = (vk::Format::from_raw(format), vk::ImageLayout::from_raw(layout));
    if extent != size {
        return Err(invalid(format!(
            "the {what} image is {}×{}; the frame is {}×{}",
            extent.0, extent.1, size.0, size.1
        )));
    }
    if !role.formats().contains(&format) {
        return Err(invalid(format!("a {what} image of {format:?}: it must be one of {:?}", role.formats())));
    }
    if !role.layouts().contains(&layout) {
        return Err(invalid(format!("a {what} image in {layout:?}: its copy needs one of {:?}", role.layouts())));
    }
    // SAFETY: the caller vouches for the image, its usage, size and layout.
    Ok(Some(unsafe { HostImage::new(vk::Image::from_raw(image), format, layout, extent.0, extent.1)? }))
}

/// A renderer or a scene, as the frame's inputs and outputs reach it.
pub(crate) trait Target {
    fn set_occlusion(&mut self, convention: Option<DepthConvention>) -> avatar::error::Result<()>;
    fn record_host_depth(&mut self, rec: &mut Recorder, values: &[f32]) -> avatar::error::Result<()>;
    fn record_host_depth_image(&mut self, rec: &mut Recorder, image: &HostImage) -> avatar::error::Result<()>;
    fn record_into_images(
        &self,
        rec: &mut Recorder,
        color: Option<&HostImage>,
        depth: Option<&HostImage>,
    ) -> avatar::error::Result<()>;
    /// `[image, rgba, depth, host depth]`.
    fn buffers(&self) -> [&Buffer<f32>; 4];
    /// The frame's `(width, height)`.
    fn size(&self) -> (u32, u32);
}

macro_rules! target {
    ($t:ty) => {
        impl Target for $t {
            fn set_occlusion(&mut self, convention: Option<DepthConvention>) -> avatar::error::Result<()> {
                <$t>::set_occlusion(self, convention)
            }
            fn record_host_depth(&mut self, rec: &mut Recorder, values: &[f32]) -> avatar::error::Result<()> {
                <$t>::record_host_depth(self, rec, values)
            }
            fn record_host_depth_image(&mut self, rec: &mut Recorder, image: &HostImage) -> avatar::error::Result<()> {
                <$t>::record_host_depth_image(self, rec, image)
            }
            fn record_into_images(
                &self,
                rec: &mut Recorder,
                color: Option<&HostImage>,
                depth: Option<&HostImage>,
            ) -> avatar::error::Result<()> {
                <$t>::record_into_images(self, rec, color, depth)
            }
            fn buffers(&self) -> [&Buffer<f32>; 4] {
                [self.image(), self.rgba(), self.depth(), self.host_depth()]
            }
            fn size(&self) -> (u32, u32) {
                <$t>::size(self)
            }
        }
    };
}
target!(Renderer);
target!(Scene);

/// Where the next frames' host depth comes from.
#[derive(Debug)]
enum DepthIn {
    /// Uploaded by the next recorded frame, then kept in the host-depth buffer.
    Values(Vec<f32>),
    /// Copied at every recorded frame.
    Image(HostImage),
}

/// The host's depth source and output images of a renderer or scene.
#[derive(Debug, Default)]
pub(crate) struct FrameIo {
    depth_in: Option<DepthIn>,
    color: Option<HostImage>,
    depth: Option<HostImage>,
}

impl FrameIo {
    /// `count` host depth values for a frame of `size`, uploaded by the next recorded frame.
    ///
    /// # Safety
    /// `values` must hold `count` readable floats.
    pub unsafe fn set_depth_values(&mut self, size: (u32, u32), values: *const f32, count: u32) -> Result<(), Failure> {
        let pixels = u64::from(size.0) * u64::from(size.1);
        if u64::from(count) != pixels {
            return Err(invalid(format!(
                "{count} host depth values; the frame is {}×{} = {pixels} pixels",
                size.0, size.1
            )));
        }
        // SAFETY: the caller guarantees `count` readable floats.
        let values = unsafe { floats(values, count, "values")? };
        self.depth_in = Some(DepthIn::Values(values.to_vec()));
        Ok(())
    }

    /// The host depth image copied at every recorded frame (`None` stops the copies).
    pub fn set_depth_image(&mut self, image: Option<HostImage>) {
        // A null image clears an image source only: values not yet uploaded stay pending.
        match image {
            Some(image) => self.depth_in = Some(DepthIn::Image(image)),
            None if matches!(self.depth_in, Some(DepthIn::Image(_))) => self.depth_in = None,
            None => {}
        }
    }

    /// The images written after each recorded frame.
    pub fn set_target(&mut self, role: Role, image: Option<HostImage>) {
        match role {
            Role::Color => self.color = image,
            _ => self.depth = image,
        }
    }

    /// Records the host depth's upload or copy, before the frame.
    pub fn record_inputs(&self, target: &mut impl Target, rec: &mut Recorder) -> Result<(), Failure> {
        match &self.depth_in {
            Some(DepthIn::Values(values)) => target.record_host_depth(rec, values)?,
            Some(DepthIn::Image(image)) => target.record_host_depth_image(rec, image)?,
            None => {}
        }
        Ok(())
    }

    /// Records the copies into the host's images, after the frame.
    pub fn record_outputs(&self, target: &impl Target, rec: &mut Recorder) -> Result<(), Failure> {
        if self.color.is_some() || self.depth.is_some() {
            target.record_into_images(rec, self.color.as_ref(), self.depth.as_ref())?;
        }
        Ok(())
    }

    /// After a frame was recorded: uploaded values are not uploaded again.
    pub fn recorded(&mut self) {
        if matches!(self.depth_in, Some(DepthIn::Values(_))) {
            self.depth_in = None;
        }
    }
}

/// The 64-bit handle of `buffer`.
pub(crate) fn handle(buffer: &Buffer<f32>) -> u64 {
    buffer.raw().handle().as_raw()
}
