//! What a renderer or scene exchanges with its host ([`HostIo`]): the host's depth plane a frame
//! is rendered behind and its convention (values uploaded, or the host's depth image read in),
//! and the frame's outputs written into the host's images ([`crate::Renderer::record_into_images`],
//! [`crate::Renderer::record_host_depth_image`] and the [`crate::Scene`] twins).
//!
//! - Colour: the premultiplied RGBA packed into `R8G8B8A8_UNORM` or `R16G16B16A16_SFLOAT` texels
//!   ([`engine::kernels::splat::pack_rgba`]) and copied into the image.
//! - Depth: the expected view depth copied into an `R32_SFLOAT` image as it is (`+∞` where
//!   nothing is). A `D32_SFLOAT` target is refused: a copy into a depth aspect must hold values
//!   in `[0, 1]`, and view depth is not.
//! - Host depth in: a `D32_SFLOAT` image's depth aspect or an `R32_SFLOAT` image, copied into the
//!   host-depth plane; its values mean what the frame's [`engine::kernels::splat::host_depth::DepthConvention`] says.
//!
//! The images must be of the frame's size; every check is made before anything is recorded.
//! The image side of each copy is the host's to order ([`engine::recorder`]'s host images).

use engine::ash::vk;
use engine::kernels::splat::composite::CompositeOutputs;
use engine::kernels::splat::host_depth::{DepthConvention, HostDepthPlane};
use engine::kernels::splat::pack_rgba::{PackRgba, PlanarImage, RgbaTexels};
use engine::{Buffer, Context, HostImage, MemoryKind, Recorder};

use crate::error::{AvatarError, Result};

/// The host's depth plane and its convention, the pack pipelines and the texel scratch of one
/// image size (module docs).
#[derive(Debug)]
pub(crate) struct HostIo {
    /// `[H][W]`, the host's depth in `occlusion`'s convention.
    host_depth: Buffer<f32>,
    occlusion: Option<DepthConvention>,
    pack: PackRgba,
    /// `[2·P]` words: the widest texels, two words per pixel.
    texels: Buffer<u32>,
    size: (u32, u32),
}

impl HostIo {
    pub fn new(ctx: &Context, size: (u32, u32)) -> Result<Self> {
        let pixels = size.0 as usize * size.1 as usize;
        Ok(Self {
            host_depth: Buffer::new(ctx, pixels.max(1), MemoryKind::DeviceLocal, "host depth")?,
            occlusion: None,
            pack: PackRgba::new(ctx)?,
            texels: Buffer::new(ctx, 2 * pixels.max(1), MemoryKind::DeviceLocal, "host image texels")?,
            size,
        })
    }

    /// The host's depth plane `[H][W]`.
    pub fn host_depth(&self) -> &Buffer<f32> {
        &self.host_depth
    }

    /// The convention frames are rendered behind the host's depth in, if any.
    pub fn occlusion(&self) -> Option<DepthConvention> {
        self.occlusion
    }

    /// Sets it (checked: a near plane not positive and finite, a far one not past it, refused).
    pub fn set_occlusion(&mut self, convention: Option<DepthConvention>) -> Result<()> {
        if let Some(c) = &convention {
            c.check().map_err(|bad| AvatarError::Input(bad.to_string()))?;
        }
        self.occlusion = convention;
        Ok(())
    }

    /// What the splatting renders behind, when occlusion is on.
    pub fn plane(&self) -> Option<HostDepthPlane<'_>> {
        self.occlusion.map(|convention| HostDepthPlane { depth: &self.host_depth, convention })
    }

    /// Records an upload of `values` (`[H][W]`) into the host depth plane.
    pub fn record_host_depth_values(&self, rec: &mut Recorder, values: &[f32]) -> Result<()> {
        let (w, h) = self.size;
        let pixels = w as usize * h as usize;
        if values.len() != pixels {
            return Err(AvatarError::Input(format!(
                "the host depth has {} values; the frame is {w}×{h} = {pixels} pixels",
                values.len()
            )));
        }
        rec.upload(&self.host_depth, 0, values)?;
        Ok(())
    }

    fn check_size(&self, image: &HostImage, what: &str) -> Result<()> {
        if image.size() != self.size {
            return Err(AvatarError::Input(format!(
                "the {what} image is {}×{}; the frame is {}×{}",
                image.size().0,
                image.size().1,
                self.size.0,
                self.size.1
            )));
        }
        Ok(())
    }

    /// Records `outputs` into the host's `color` and `depth` images (either may be absent).
    pub fn record(
        &self,
        rec: &mut Recorder,
        outputs: &CompositeOutputs,
        color: Option<&HostImage>,
        depth: Option<&HostImage>,
    ) -> Result<()> {
        let texels = match color {
            Some(image) => {
                self.check_size(image, "colour")?;
                let format = RgbaTexels::of(image.format()).ok_or_else(|| {
                    AvatarError::Input(format!(
                        "a colour image of {:?}: the avatar writes R8G8B8A8_UNORM or R16G16B16A16_SFLOAT",
                        image.format()
                    ))
                })?;
                Some((image, format))
            }
            None => None,
        };
        if let Some(image) = depth {
            self.check_size(image, "depth")?;
            if image.format() != vk::Format::R32_SFLOAT {
                return Err(AvatarError::Input(format!(
                    "a depth image of {:?}: the avatar writes view depth into R32_SFLOAT (a D32_SFLOAT copy must \
                     hold values in [0, 1])",
                    image.format()
                )));
            }
        }
        let pixels = outputs.pixels;
        if let Some((image, format)) = texels {
            rec.scope("target.colour", |rec| {
                self.pack.record(rec, PlanarImage { planes: &outputs.rgba, pixels }, format, &self.texels);
                rec.copy_buffer_to_host_image(self.texels.range(0, format.words_per_pixel() * pixels), image);
            });
        }
        if let Some(image) = depth {
            rec.scope("target.depth", |rec| rec.copy_buffer_to_host_image(outputs.depth.range(0, pixels), image));
        }
        Ok(())
    }

    /// Records the copy of the host's depth `image` (`D32_SFLOAT` or `R32_SFLOAT`) into the host
    /// depth plane.
    pub fn record_host_depth_image(&self, rec: &mut Recorder, image: &HostImage) -> Result<()> {
        self.check_size(image, "host depth")?;
        if !matches!(image.format(), vk::Format::D32_SFLOAT | vk::Format::R32_SFLOAT) {
            return Err(AvatarError::Input(format!(
                "a host depth image of {:?}: the avatar reads D32_SFLOAT or R32_SFLOAT",
                image.format()
            )));
        }
        let pixels = self.size.0 as usize * self.size.1 as usize;
        rec.copy_host_image_to_buffer(image, self.host_depth.range(0, pixels));
        Ok(())
    }
}
