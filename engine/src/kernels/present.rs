//! Present pack: a planar RGB float image `[3][H][W]` (the renderers' output) to one 8-bit
//! word per pixel `[H][W]` in a swapchain image's byte order, ready for a buffer-to-image copy
//! (the presenter's, `engine::present` with the `present` feature; the kernel itself is always
//! built, so its tests need no window system).
//!
//! Each channel becomes `uint(clamp(x, 0, 1) · 255 + 0.5)` — the rounding the PNG writers use,
//! so a presented frame and a written render agree to the last bit but for ties the GPU may
//! round differently (at most 1/255) — with NaN as 0; alpha is 255. Byte 0 is red
//! ([`ByteOrder::Rgba`], `R8G8B8A8` formats) or blue ([`ByteOrder::Bgra`], `B8G8R8A8`).
//! Forward-only: nothing trains through it, so it has no adjoint. One pixel per invocation,
//! 256 per workgroup, tiled past 65,535 workgroups; each plane is bound on its own, so an image
//! whose three planes together pass `maxStorageBufferRange` still packs.

use crate::buffer::Buffer;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::{as_u32, PlanarKernel};

pub use super::PlanarImage;

pub use crate::kernels::generated::{PackParams, PRESENT_PACK};

/// Which channel is byte 0 of a packed pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    /// Red, green, blue, alpha (`R8G8B8A8_*`).
    Rgba,
    /// Blue, green, red, alpha (`B8G8R8A8_*`).
    Bgra,
}

fn to_byte(x: f32) -> u32 {
    if x.is_nan() {
        0
    } else {
        (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u32
    }
}

/// CPU reference: the packed pixels of the planar image `image` (`3 · pixels` floats).
pub fn pack_cpu(image: &[f32], order: ByteOrder) -> Vec<u32> {
    assert_eq!(image.len() % 3, 0, "a planar RGB image has 3 planes");
    let n = image.len() / 3;
    (0..n)
        .map(|p| {
            let (r, g, b) = (to_byte(image[p]), to_byte(image[n + p]), to_byte(image[2 * n + p]));
            let (first, third) = if order == ByteOrder::Bgra { (b, r) } else { (r, b) };
            first | (g << 8) | (third << 16) | (255 << 24)
        })
        .collect()
}

/// The red, green and blue bytes of packed pixels, row-major (an 8-bit RGB image).
pub fn unpack_rgb8(pixels: &[u32], order: ByteOrder) -> Vec<u8> {
    pixels
        .iter()
        .flat_map(|&p| {
            let [first, g, third, _] = p.to_le_bytes();
            if order == ByteOrder::Bgra {
                [third, g, first]
            } else {
                [first, g, third]
            }
        })
        .collect()
}

/// The pack kernel (module docs).
#[derive(Debug, Clone)]
pub struct PresentPack {
    kernel: PlanarKernel<PackParams>,
}

impl PresentPack {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: PlanarKernel::new(ctx, &PRESENT_PACK)? })
    }

    /// Records `pixels[..n] = pack(image)` for the `n = image.pixels` pixels of the planar RGB
    /// `image` (`3n` floats read from its start).
    pub fn record(&self, rec: &mut Recorder, image: PlanarImage<'_>, order: ByteOrder, pixels: &Buffer<u32>) {
        let pixel_count = image.pixels;
        pixels.assert_holds(pixel_count, format_args!("the words of a present pack of {pixel_count} pixels"));
        // Each plane is its own binding (module docs), starting at the aligned element at or
        // before it.
        let params = |[_, green_offset, blue_offset]: [u32; 3]| PackParams {
            pixel_count: as_u32(pixel_count, "present pack pixels"),
            blue_first: u32::from(order == ByteOrder::Bgra),
            green_offset,
            blue_offset,
        };
        self.kernel.record_pack(rec, image, bind("Pixels", pixels), params);
    }
}
