//! A renderer's buffers, the host's depth it renders behind and the host's images it writes
//! (the scene twins are in `scene.rs`; both go through the generic functions here, as do the
//! two camera setters).

use avatar::camera::Camera;

use crate::io::{convention, handle, host_camera, host_image, FrameIo, Role, Target, TxavDepthConvention};
use crate::renderer::TxavRenderer;
use crate::status::{guard, object_mut, quiet, Failure};
use crate::TxavStatus;

/// A renderer or a scene as its C setters reach it: the buffers, depth and image setters of the
/// two are the same steps on its [`Target`] and its [`FrameIo`], only the handle differs; the
/// camera setters differ only in the checks [`Host::keep_camera`] makes.
pub(crate) trait Host {
    /// The handle's argument name in a refusal.
    const NAME: &'static str;
    type Target: Target;
    fn target(&self) -> &Self::Target;
    fn parts(&mut self) -> (&mut Self::Target, &mut FrameIo);
    /// Checks a camera read at the target's size and keeps it for the next frames.
    fn keep_camera(&mut self, camera: Camera) -> Result<(), Failure>;
}

impl Host for TxavRenderer {
    const NAME: &'static str = "renderer";
    type Target = avatar::Renderer;
    fn target(&self) -> &avatar::Renderer {
        &self.renderer
    }
    fn parts(&mut self) -> (&mut avatar::Renderer, &mut FrameIo) {
        (&mut self.renderer, &mut self.io)
    }
    fn keep_camera(&mut self, camera: Camera) -> Result<(), Failure> {
        self.renderer.check_camera(&camera)?;
        self.camera = Some(camera);
        Ok(())
    }
}

/// The handle of buffer `which` ([`Target::buffers`]) of the renderer or scene `p`, 0 for null.
///
/// # Safety
/// `p` must be null or live.
pub(crate) unsafe fn plane<H: Host>(p: *const H, which: usize) -> u64 {
    // SAFETY: null or live, as the caller guarantees.
    quiet(0, || unsafe { p.as_ref() }.map_or(0, |h| handle(h.target().buffers()[which])))
}

/// `txav_renderer_set_camera` of any host.
///
/// # Safety
/// `p` must be live; `k` must hold 9 floats and `world_to_camera` 16.
pub(crate) unsafe fn set_camera<H: Host>(p: *mut H, k: *const f32, world_to_camera: *const f32) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live object used by no other call.
        let h = unsafe { object_mut(p, H::NAME)? };
        // SAFETY: the caller guarantees 9 and 16 readable floats.
        let camera = unsafe { host_camera(k, world_to_camera, h.target().size())? };
        h.keep_camera(camera)
    })
}

/// [`txav_renderer_set_depth_convention`] of any host.
///
/// # Safety
/// `p` must be live.
pub(crate) unsafe fn set_convention<H: Host>(p: *mut H, kind: TxavDepthConvention, near: f32, far: f32) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live object used by no other call.
        let (target, _) = unsafe { object_mut(p, H::NAME)? }.parts();
        target.set_occlusion(convention(kind, near, far)?)?;
        Ok(())
    })
}

/// [`txav_renderer_set_depth_values`] of any host.
///
/// # Safety
/// `p` must be live and `values` hold `count` readable floats.
pub(crate) unsafe fn set_depth_values<H: Host>(p: *mut H, values: *const f32, count: u32) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live object used by no other call.
        let (target, io) = unsafe { object_mut(p, H::NAME)? }.parts();
        // SAFETY: the caller guarantees `count` readable floats.
        unsafe { io.set_depth_values(target.size(), values, count) }
    })
}

/// [`txav_renderer_set_depth_image`] and the targets' setters of any host.
///
/// # Safety
/// `p` must be live; a non-null `image` must be what [`engine::HostImage::new`] requires while it
/// stays set.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn set_image<H: Host>(
    p: *mut H,
    role: Role,
    image: u64,
    format: i32,
    layout: i32,
    width: u32,
    height: u32,
) -> TxavStatus {
    guard(|| {
        // SAFETY: the caller guarantees a live object used by no other call.
        let (target, io) = unsafe { object_mut(p, H::NAME)? }.parts();
        // SAFETY: the caller vouches for a non-null image.
        let image = unsafe { host_image(role, target.size(), image, format, layout, (width, height))? };
        match role {
            Role::HostDepth => io.set_depth_image(image),
            _ => io.set_target(role, image),
        }
        Ok(())
    })
}

/// The `VkBuffer` (as its 64-bit handle) holding the last frame's image over the avatar's
/// background, planar `[3][H][W]` floats from offset 0 (0 for a null renderer). This and the
/// renderer's other buffers are allocated once: each handle stays the same for the renderer's
/// life, so a host may record copies from it once and reuse them.
///
/// # Safety
/// `renderer` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_image_buffer(renderer: *const TxavRenderer) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(renderer, 0) }
}

/// The `VkBuffer` holding the last frame without a background, planar `[4][H][W]` floats:
/// premultiplied RGB, then alpha `1 − T` (0 where no Gaussian reaches). A host composites
/// `rgb + (1 − alpha)·its colour`. Stable for the renderer's life; 0 for a null renderer.
///
/// # Safety
/// `renderer` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_rgba_buffer(renderer: *const TxavRenderer) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(renderer, 1) }
}

/// The `VkBuffer` holding the last frame's expected view depth `[H][W]` (floats, camera units
/// along z; `+inf` where alpha is 0). Stable for the renderer's life; 0 for a null renderer.
///
/// # Safety
/// `renderer` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_depth_buffer(renderer: *const TxavRenderer) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(renderer, 2) }
}

/// The `VkBuffer` of the host depth `[H][W]` (floats, row-major, in the convention set with
/// [`txav_renderer_set_depth_convention`]) the frames are rendered behind. A host may fill it
/// itself (`vkCmdCopyImageToBuffer` of a `D32_SFLOAT` depth aspect gives these floats), before
/// `txav_renderer_record` in the same command buffer (the frame's opening barrier orders it)
/// or in an earlier submission, while no frame of the renderer is pending and no depth values
/// or image are set (the frame's own upload or copy would overwrite it); its content stays for
/// later frames. Stable for the renderer's life; 0 for a null renderer.
///
/// # Safety
/// `renderer` must be null or live.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_host_depth_buffer(renderer: *const TxavRenderer) -> u64 {
    // SAFETY: as the caller guarantees.
    unsafe { plane(renderer, 3) }
}

/// Renders the next frames behind the host's depth (a Gaussian farther than the host's view
/// depth at a pixel does not contribute there; a NaN hides nothing) or over nothing:
/// `kind` is a `TXAV_DEPTH_*` value; `near` and `far` (`far` > `near` > 0, `far` may be
/// `INFINITY`) are read for the perspective ones only, whose cleared value (1 standard, 0
/// reversed) is the far plane. The depth itself comes from [`txav_renderer_set_depth_values`],
/// [`txav_renderer_set_depth_image`] or the host's own copy into
/// [`txav_renderer_host_depth_buffer`]. A refused call leaves the previous convention.
///
/// # Safety
/// `renderer` must be live.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_depth_convention(
    renderer: *mut TxavRenderer,
    kind: TxavDepthConvention,
    near: f32,
    far: f32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_convention(renderer, kind, near, far) }
}

/// The host depth as `count` floats (`width × height`, row-major, the renderer's size), copied
/// here and uploaded into [`txav_renderer_host_depth_buffer`] by the next recorded frame (then
/// kept there for later frames). Replaces a depth image set before.
///
/// # Safety
/// `renderer` must be live and `values` hold `count` readable floats.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_depth_values(
    renderer: *mut TxavRenderer,
    values: *const f32,
    count: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_depth_values(renderer, values, count) }
}

/// The host's depth image, copied into [`txav_renderer_host_depth_buffer`] at the start of every
/// recorded frame: `image` a `VkImage` (as its 64-bit handle: `(uint64_t)image`) of `format`
/// `VK_FORMAT_D32_SFLOAT` (its depth aspect) or `VK_FORMAT_R32_SFLOAT`, `width × height` (the
/// renderer's size), one mip level and layer, made with `VK_IMAGE_USAGE_TRANSFER_SRC_BIT`, in
/// `layout` (`TRANSFER_SRC_OPTIMAL` or `GENERAL`) whenever a recorded frame's copy runs (the
/// host's barriers order its writes before). Another size, format or layout is refused
/// (`TXAV_INVALID_ARGUMENT`, nothing recorded, the previous source kept). A null image (0) stops
/// the copies; values set with [`txav_renderer_set_depth_values`] and not yet uploaded are
/// replaced by an image.
///
/// # Safety
/// `renderer` must be live; a non-null `image` must be a live image of the context's device as
/// described, outliving every submission of a frame recorded while it is set.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_depth_image(
    renderer: *mut TxavRenderer,
    image: u64,
    format: i32,
    layout: i32,
    width: u32,
    height: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_image(renderer, Role::HostDepth, image, format, layout, width, height) }
}

/// The host's colour image the next frames' premultiplied RGBA is written into, after each
/// recorded frame in the same command buffer: `VK_FORMAT_R8G8B8A8_UNORM` (each channel
/// `clamp(x, 0, 1)·255` rounded) or `VK_FORMAT_R16G16B16A16_SFLOAT`, `width × height` (the
/// renderer's size), one mip level and layer, made with `VK_IMAGE_USAGE_TRANSFER_DST_BIT`, in
/// `layout` (`TRANSFER_DST_OPTIMAL` or `GENERAL`) when the frame's copy runs; `image` as its
/// 64-bit handle. The host's barrier (transfer writes → its reads) and layout transition follow
/// the frame. Refused (another size, format or layout) with the previous target kept; a null
/// image (0) clears the target.
///
/// # Safety
/// `renderer` must be live; a non-null `image` must be a live image of the context's device as
/// described, outliving every submission of a frame recorded while it is set.
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_color_target(
    renderer: *mut TxavRenderer,
    image: u64,
    format: i32,
    layout: i32,
    width: u32,
    height: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_image(renderer, Role::Color, image, format, layout, width, height) }
}

/// The host's `VK_FORMAT_R32_SFLOAT` image the next frames' expected view depth is written into
/// (`+inf` where nothing is; a `D32_SFLOAT` target is refused: a copy into a depth aspect must
/// hold values in [0, 1]), otherwise as [`txav_renderer_set_color_target`].
///
/// # Safety
/// As [`txav_renderer_set_color_target`].
#[no_mangle]
pub unsafe extern "C" fn txav_renderer_set_depth_target(
    renderer: *mut TxavRenderer,
    image: u64,
    format: i32,
    layout: i32,
    width: u32,
    height: u32,
) -> TxavStatus {
    // SAFETY: as the caller guarantees.
    unsafe { set_image(renderer, Role::Depth, image, format, layout, width, height) }
}
