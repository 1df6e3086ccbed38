//! A frame's outputs written into a host's images, and a host's depth image read into the plane
//! a frame is rendered behind ([`crate::Renderer::record_into_images`],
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
use engine::kernels::splat::pack_rgba::{PackRgba, RgbaTexels};
use engine::{Buffer, Context, HostImage, MemoryKind, Recorder};

use crate::error::{AvatarError, Result};

/// The pack pipelines and the texel scratch of one image size.
#[derive(Debug)]
pub(crate) struct Targets {
    pack: PackRgba,
    /// `[2·P]` words: the widest texels, two words per pixel.
    texels: Buffer<u32>,
    size: (u32, u32),
}

impl Targets {
    pub fn new(ctx: &Context, size: (u32, u32)) -> Result<Self> {
        let pixels = size.0 as usize * size.1 as usize;
        Ok(Self {
            pack: PackRgba::new(ctx)?,
            texels: Buffer::new(ctx, 2 * pixels.max(1), MemoryKind::DeviceLocal, "host image texels")?,
            size,
        })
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
                self.pack.record(rec, &outputs.rgba, pixels, format, &self.texels);
                rec.copy_buffer_to_host_image(self.texels.range(0, format.words_per_pixel() * pixels), image);
            });
        }
        if let Some(image) = depth {
            rec.scope("target.depth", |rec| rec.copy_buffer_to_host_image(outputs.depth.range(0, pixels), image));
        }
        Ok(())
    }

    /// Records the copy of the host's depth `image` (`D32_SFLOAT` or `R32_SFLOAT`) into `plane`.
    pub fn record_host_depth(&self, rec: &mut Recorder, image: &HostImage, plane: &Buffer<f32>) -> Result<()> {
        self.check_size(image, "host depth")?;
        if !matches!(image.format(), vk::Format::D32_SFLOAT | vk::Format::R32_SFLOAT) {
            return Err(AvatarError::Input(format!(
                "a host depth image of {:?}: the avatar reads D32_SFLOAT or R32_SFLOAT",
                image.format()
            )));
        }
        let pixels = self.size.0 as usize * self.size.1 as usize;
        rec.copy_host_image_to_buffer(image, plane.range(0, pixels));
        Ok(())
    }
}
