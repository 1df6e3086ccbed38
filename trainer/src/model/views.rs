//! Cameras and images at training resolution, and the Plücker view-embedding input
//! (DESIGN §7), all on the CPU.
//!
//! - Downscale by an integer `d`: image `⌊W/d⌋ × ⌊H/d⌋`, each pixel the rounded box mean of its
//!   `d × d` source pixels (kept as bytes: targets stay resident as RGB8); `fx, fy, cx, cy`
//!   divided by `d` (new pixel `j` covers source pixels
//!   `d·j .. d·j + d`, so its centre `j + ½` maps to `d·(j + ½)`: the pixel-centre convention
//!   is kept exactly).
//! - Pixels of a dataset image ([`image_rgb8`]): the loaded ones, or, for a dataset loaded
//!   without them (`LoadOptions::keep_images = false`), read and decoded from its file, which
//!   must still have the size the loader saw.
//! - Plücker map `[6][S][S]`: for the ray through the image point at the centre of cell
//!   `(i, j)` of an `S × S` grid over the image (`x = (j + ½)·W/S`, `y = (i + ½)·H/S`), the unit
//!   world direction `d` (channels 0..3) and the moment `o × d` with `o` the camera centre
//!   (channels 3..6). Evaluated directly at the `S²` cell centres rather than resizing a
//!   per-pixel map: the map is smooth, and this is exact at any image size.

use std::path::Path;

pub use avatar::camera::{plucker_map, project_camera};
pub use data::dataset::rgb8_from_planar;

use crate::dataset::{decode_png, FrameImage};

/// Interleaved RGB8 `⌊W/d⌋ × ⌊H/d⌋` from interleaved RGB8 `width × height`: each pixel the
/// rounded box mean of its `d × d` source pixels (`d = 1` copies).
pub fn downscale_rgb8(rgb: &[u8], width: u32, height: u32, d: u32) -> Vec<u8> {
    let (w, h, d) = (width as usize, height as usize, d as usize);
    assert_eq!(rgb.len(), 3 * w * h, "RGB8 image of {w}×{h}");
    if d == 1 {
        return rgb.to_vec();
    }
    let (ow, oh, area) = (w / d, h / d, (d * d) as u32);
    let mut out = vec![0u8; 3 * ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..d {
                    for dx in 0..d {
                        sum += u32::from(rgb[3 * ((y * d + dy) * w + x * d + dx) + c]);
                    }
                }
                out[3 * (y * ow + x) + c] = ((sum + area / 2) / area) as u8;
            }
        }
    }
    out
}

/// Interleaved RGB8 of `img` (of the dataset in `dir`, alpha over `background`) at downscale `d`;
/// errors name the file.
pub fn image_rgb8(dir: &Path, img: &FrameImage, background: [f32; 3], d: u32) -> crate::Result<Vec<u8>> {
    if !img.rgb.is_empty() {
        return Ok(downscale_rgb8(&img.rgb, img.width, img.height, d));
    }
    let path = dir.join(&img.path);
    let bytes = std::fs::read(&path).map_err(|e| crate::Error::io(&path, e))?;
    let (w, h, rgb) =
        decode_png(&bytes, background).map_err(|e| crate::Error::Input(format!("{}: {e}", path.display())))?;
    if (w, h) != (img.width, img.height) {
        return Err(crate::Error::Input(format!(
            "{}: {w}×{h}, but it was {}×{} when the dataset was loaded",
            path.display(),
            img.width,
            img.height
        )));
    }
    Ok(downscale_rgb8(&rgb, w, h, d))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use glam::Vec3;

    #[test]
    fn downscale_keeps_pixel_centres_and_averages() {
        let c = Camera::look_at("c", 8, 6, 10.0, 10.0, 4.0, 3.0, Vec3::new(0.0, 0.0, -2.0), Vec3::ZERO, Vec3::Y);
        let p = project_camera(&c, 2);
        assert_eq!((p.width, p.height, p.cx, p.fx), (4, 3, 2.0, 5.0));
        let rgb: Vec<u8> = (0..8 * 6).flat_map(|i| [(i % 8) as u8 * 10 + 1, 0, 255]).collect();
        let small = downscale_rgb8(&rgb, 8, 6, 2);
        assert_eq!(small.len(), 3 * 12);
        // Columns 0, 1 → (1 + 11)/2 = 6; columns 2, 3 → 26.
        assert_eq!(small[..6], [6, 0, 255, 26, 0, 255]);
        assert_eq!(downscale_rgb8(&rgb, 8, 6, 1), rgb);
        let small_ref = &small;
        let planar: Vec<f32> =
            (0..3).flat_map(|c| (0..12).map(move |p| f32::from(small_ref[3 * p + c]) / 255.0)).collect();
        assert_eq!(rgb8_from_planar(&planar, 4, 3), small);
    }

    #[test]
    fn plucker_rays_pass_through_the_camera_and_the_principal_point() {
        let eye = Vec3::new(0.3, -0.2, -2.0);
        let c = Camera::look_at("c", 64, 64, 80.0, 80.0, 32.0, 32.0, eye, Vec3::ZERO, Vec3::Y);
        let s = 8;
        let m = plucker_map(&c, s);
        for i in 0..s {
            for j in 0..s {
                let at = |k: usize| m[(k * s + i) * s + j];
                let (d, mo) = (Vec3::new(at(0), at(1), at(2)), Vec3::new(at(3), at(4), at(5)));
                assert!((d.length() - 1.0).abs() < 1e-5 && d.dot(mo).abs() < 1e-5);
                assert!((mo - eye.cross(d)).length() < 1e-5);
            }
        }
        // The centre cells straddle the principal point: their mean direction is the optical axis.
        let at = |k: usize, i: usize, j: usize| m[(k * s + i) * s + j];
        let mean = (0..4)
            .map(|q| Vec3::new(at(0, 3 + q / 2, 3 + q % 2), at(1, 3 + q / 2, 3 + q % 2), at(2, 3 + q / 2, 3 + q % 2)))
            .sum::<Vec3>()
            .normalize();
        assert!((mean - (-eye).normalize()).length() < 1e-4, "{mean} vs the optical axis");
    }
}
