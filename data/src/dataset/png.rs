//! PNG encoding and decoding of 8-bit images, and the conversion of a planar float render to
//! the interleaved bytes a PNG holds.
//!
//! Encoding is deterministic (fixed compression settings), so the same pixels give the
//! same bytes. Decoding accepts RGB, RGBA, grey and 16-bit PNGs and returns 8-bit RGB;
//! images with alpha are composited over `background` (`c·a + bg·(1 − a)`).

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::ImageEncoder;

/// A PNG that could not be encoded or decoded; the message is the codec's.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct PngError(pub String);

impl From<PngError> for String {
    fn from(e: PngError) -> String {
        e.0
    }
}

/// PNG bytes of a row-major 8-bit RGB image.
pub fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, PngError> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| PngError(e.to_string()))?;
    Ok(out)
}

/// Interleaved RGB8 from a planar `[3][h][w]` float image (clamped to `[0, 1]`).
pub fn rgb8_from_planar(planar: &[f32], width: usize, height: usize) -> Vec<u8> {
    let n = width * height;
    assert_eq!(planar.len(), 3 * n, "planar RGB of {width}×{height}");
    (0..n).flat_map(|p| (0..3).map(move |c| (planar[c * n + p].clamp(0.0, 1.0) * 255.0 + 0.5) as u8)).collect()
}

/// The most pixels a decoded image may have (4096², about twice a NeRSemble frame): the header's
/// size is checked before decoding, so a small file cannot ask for gigabytes.
pub const MAX_PIXELS: u64 = 1 << 24;

/// Decodes PNG bytes to (width, height, RGB), compositing alpha over `background`. Images over
/// [`MAX_PIXELS`] are refused, naming their size.
pub fn decode_png(bytes: &[u8], background: [f32; 3]) -> Result<(u32, u32, Vec<u8>), PngError> {
    let reader = || image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::Png);
    let (w, h) = reader().into_dimensions().map_err(|e| PngError(e.to_string()))?;
    if u64::from(w) * u64::from(h) > MAX_PIXELS {
        return Err(PngError(format!("a {w}×{h} image; at most {MAX_PIXELS} pixels are decoded")));
    }
    let img = reader().decode().map_err(|e| PngError(e.to_string()))?;
    let (w, h) = (img.width(), img.height());
    if img.color().has_alpha() {
        let rgba = img.into_rgba8();
        let bg = background.map(|c| c.clamp(0.0, 1.0) * 255.0);
        let mut rgb = Vec::with_capacity(w as usize * h as usize * 3);
        for px in rgba.pixels() {
            let a = px[3] as f32 / 255.0;
            for k in 0..3 {
                rgb.push((px[k] as f32 * a + bg[k] * (1.0 - a)).round().clamp(0.0, 255.0) as u8);
            }
        }
        Ok((w, h, rgb))
    } else {
        Ok((w, h, img.into_rgb8().into_raw()))
    }
}
