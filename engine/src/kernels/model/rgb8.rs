//! Interleaved RGB8 → planar float `[3][P]` in `[0, 1]` (`glsl/model/unpack_rgb8.comp`), so
//! training targets can stay resident as bytes (a quarter of the float size) and be unpacked
//! once per iteration.
//!
//! - Input: `packed`, the image's `3P` bytes (row-major, `r g b` per pixel) packed
//!   little-endian into `⌈3P/4⌉` u32 words ([`pack_rgb8`]).
//! - Output: `image [3][P]`, `image[c·P + i] = byte(3i + c)/255`.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, dispatch_elementwise};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

pub use crate::kernels::generated::{UnpackParams, MODEL_UNPACK_RGB8};

/// Packs bytes little-endian into words (the last word zero-padded).
pub fn pack_rgb8(bytes: &[u8]) -> Vec<u32> {
    bytes.chunks(4).map(|c| c.iter().enumerate().fold(0u32, |w, (k, &b)| w | (u32::from(b) << (8 * k)))).collect()
}

/// CPU reference: planar `[3][P]` from `3P` interleaved bytes.
pub fn unpack_rgb8_cpu(bytes: &[u8]) -> Vec<f32> {
    assert!(bytes.len().is_multiple_of(3), "RGB8 is 3 bytes per pixel");
    let p = bytes.len() / 3;
    (0..3).flat_map(|c| (0..p).map(move |i| f32::from(bytes[3 * i + c]) * (1.0 / 255.0))).collect()
}

/// The unpack kernel.
#[derive(Debug, Clone)]
pub struct UnpackRgb8 {
    kernel: Kernel<UnpackParams>,
}

impl UnpackRgb8 {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: Kernel::new(ctx, &MODEL_UNPACK_RGB8)? })
    }

    /// Records the unpack of `pixels` pixels.
    pub fn record(&self, rec: &mut Recorder, packed: &Buffer<u32>, image: &Buffer<f32>, pixels: usize) {
        packed.assert_holds((3 * pixels).div_ceil(4), format_args!("the packed bytes of {pixels} pixels"));
        image.assert_holds(3 * pixels, format_args!("the unpacked floats of {pixels} pixels"));
        let binds = [bind("Packed", packed), bind("Image", image)];
        dispatch_elementwise(rec, &self.kernel, &binds, &UnpackParams { pixels: as_u32(pixels, "pixels") }, pixels);
    }
}
