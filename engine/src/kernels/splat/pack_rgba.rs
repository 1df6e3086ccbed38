//! Pack of the composite's planar premultiplied RGBA `[4][H][W]` into the texels of a host's
//! image (`splat/pack_rgba.comp`), row-major and tightly packed, ready for a buffer-to-image copy
//! ([`crate::Recorder::copy_buffer_to_host_image`]).
//!
//! - [`RgbaTexels::Unorm8`] (`R8G8B8A8_UNORM`): one word per pixel, byte 0 red, each channel
//!   `uint(clamp(x, 0, 1)·255 + 0.5)`, NaN as 0 (the PNG writers' rounding; at exact ties the GPU
//!   may land one step away).
//! - [`RgbaTexels::Half`] (`R16G16B16A16_SFLOAT`): two words per pixel, `packHalf2x16(r, g)`,
//!   `packHalf2x16(b, a)` (the GLSL conversion; [`to_half`] rounds to nearest even, which a GPU
//!   may differ from by one unit in the last place).
//!
//! Forward only. One pixel per invocation, 256 per workgroup, tiled past 65,535 workgroups.

use ash::vk;

use crate::buffer::Buffer;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::super::{as_u32, PlanarKernel};

pub use super::super::PlanarImage;

pub use crate::kernels::generated::{PackRgbaParams, PACK_RGBA16F, PACK_RGBA8};

/// The texel formats a host's colour image may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RgbaTexels {
    /// `R8G8B8A8_UNORM`.
    Unorm8,
    /// `R16G16B16A16_SFLOAT`.
    Half,
}

impl RgbaTexels {
    /// The format of `format`, if it is one of these.
    pub fn of(format: vk::Format) -> Option<Self> {
        match format {
            vk::Format::R8G8B8A8_UNORM => Some(Self::Unorm8),
            vk::Format::R16G16B16A16_SFLOAT => Some(Self::Half),
            _ => None,
        }
    }

    /// 32-bit words per pixel.
    pub fn words_per_pixel(self) -> usize {
        match self {
            Self::Unorm8 => 1,
            Self::Half => 2,
        }
    }
}

fn to_byte(x: f32) -> u32 {
    if x.is_nan() {
        0
    } else {
        (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u32
    }
}

/// `x` as an IEEE half (round to nearest even; overflow to infinity, NaN kept).
pub fn to_half(x: f32) -> u16 {
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xff) as i32;
    let mant = bits & 0x7f_ffff;
    if exp == 0xff {
        return sign | 0x7c00 | if mant != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    if e <= 0 {
        // Subnormal half (or zero): shift the implicit-one mantissa into place, rounding.
        if e < -10 {
            return sign;
        }
        let m = mant | 0x80_0000;
        let shift = (14 - e) as u32;
        let half = 1u32 << (shift - 1);
        let rounded = (m + half - 1 + ((m >> shift) & 1)) >> shift;
        return sign | rounded as u16;
    }
    let rounded = mant + 0xfff + ((mant >> 13) & 1);
    if rounded & 0x80_0000 != 0 {
        // The mantissa rounded up into the exponent.
        let e = e + 1;
        return if e >= 0x1f { sign | 0x7c00 } else { sign | ((e as u16) << 10) };
    }
    sign | ((e as u16) << 10) | (rounded >> 13) as u16
}

/// CPU reference: the texel words of planar `rgba` (`4 · pixels` floats).
pub fn pack_rgba_cpu(rgba: &[f32], texels: RgbaTexels) -> Vec<u32> {
    assert_eq!(rgba.len() % 4, 0, "a planar RGBA image has 4 planes");
    let n = rgba.len() / 4;
    let mut out = Vec::with_capacity(n * texels.words_per_pixel());
    for p in 0..n {
        let [r, g, b, a] = [0, 1, 2, 3].map(|c| rgba[c * n + p]);
        match texels {
            RgbaTexels::Unorm8 => out.push(to_byte(r) | (to_byte(g) << 8) | (to_byte(b) << 16) | (to_byte(a) << 24)),
            RgbaTexels::Half => {
                out.push(u32::from(to_half(r)) | (u32::from(to_half(g)) << 16));
                out.push(u32::from(to_half(b)) | (u32::from(to_half(a)) << 16));
            }
        }
    }
    out
}

/// The pack pipelines (module docs).
#[derive(Debug, Clone)]
pub struct PackRgba {
    unorm8: PlanarKernel<PackRgbaParams>,
    half: PlanarKernel<PackRgbaParams>,
}

impl PackRgba {
    /// Creates both pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { unorm8: PlanarKernel::new(ctx, &PACK_RGBA8)?, half: PlanarKernel::new(ctx, &PACK_RGBA16F)? })
    }

    /// Records `texels[..] = pack(rgba)` for the pixels of the planar RGBA `rgba`.
    pub fn record(&self, rec: &mut Recorder, rgba: PlanarImage<'_>, format: RgbaTexels, texels: &Buffer<u32>) {
        let pixel_count = rgba.pixels;
        let words = format.words_per_pixel() * pixel_count;
        texels.assert_holds(words, format_args!("the texels of a pack of {pixel_count} pixels"));
        let kernel = match format {
            RgbaTexels::Unorm8 => &self.unorm8,
            RgbaTexels::Half => &self.half,
        };
        let params = |[_, green_offset, blue_offset, alpha_offset]: [u32; 4]| PackRgbaParams {
            pixel_count: as_u32(pixel_count, "packed pixels"),
            green_offset,
            blue_offset,
            alpha_offset,
        };
        kernel.record_pack(rec, rgba, bind("Texels", texels.range(0, words)), params);
    }
}
