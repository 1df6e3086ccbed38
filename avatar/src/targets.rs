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
//!
//! [`HostIo`] also keeps whether its owner's frame is in flight: the host depth is refused while
//! one is (the plane is the frame's input), the outputs until one was recorded. Both owners write
//! the same public methods over it ([`host_frame_methods`]).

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
    /// A frame was recorded and its owner's `finish` not called since.
    in_flight: bool,
    /// `Renderer` or `Scene`, for the errors.
    owner: &'static str,
}

impl HostIo {
    pub fn new(ctx: &Context, size: (u32, u32), owner: &'static str) -> Result<Self> {
        let pixels = size.0 as usize * size.1 as usize;
        Ok(Self {
            host_depth: Buffer::new(ctx, pixels.max(1), MemoryKind::DeviceLocal, "host depth")?,
            occlusion: None,
            pack: PackRgba::new(ctx)?,
            texels: Buffer::new(ctx, 2 * pixels.max(1), MemoryKind::DeviceLocal, "host image texels")?,
            size,
            in_flight: false,
            owner,
        })
    }

    /// Refuses a new frame (or host depth) while the last one is in flight.
    pub fn ready(&self) -> Result<()> {
        if self.in_flight {
            return Err(AvatarError::Input(format!(
                "the previous {0} frame was recorded and not finished: call {0}::finish once its submission completed",
                self.owner
            )));
        }
        Ok(())
    }

    /// Marks a frame recorded (`true`) or its submission finished (`false`).
    pub fn set_in_flight(&mut self, in_flight: bool) {
        self.in_flight = in_flight;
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
        self.ready()?;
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
        if !self.in_flight {
            return Err(AvatarError::Input(format!("no frame was recorded: call {}::record first", self.owner)));
        }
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
        self.ready()?;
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

/// The public methods a [`crate::Renderer`] and a [`crate::Scene`] both have over their
/// [`HostIo`] (`host`), composite outputs (`outputs`) and `size`: inherent methods, so each
/// type's callers need no trait in scope.
macro_rules! host_frame_methods {
    () => {
        /// `(width, height)`.
        pub fn size(&self) -> (u32, u32) {
            self.size
        }

        /// The rendered image over the background, planar RGB `[3][H][W]` (valid after the
        /// submission completed).
        pub fn image(&self) -> &Buffer<f32> {
            &self.outputs.baked
        }

        /// The rendered image without a background, planar `[4][H][W]`: premultiplied RGB, then
        /// alpha `1 − T` (0 where no Gaussian reaches). A host composites `rgba + (1 − α)·its colour`.
        pub fn rgba(&self) -> &Buffer<f32> {
            &self.outputs.rgba
        }

        /// The expected view depth `[H][W]` of what each pixel shows (`Σ wz / α`; `+∞` where alpha
        /// is 0), in the camera's units ([`engine::kernels::splat::composite`] says why this
        /// estimator).
        pub fn depth(&self) -> &Buffer<f32> {
            &self.outputs.depth
        }

        /// The host's depth plane `[H][W]` (device-local floats) that frames are rendered behind
        /// after `set_occlusion`: the host copies its depth into it before the frame's commands (a
        /// `D32_SFLOAT` image's depth aspect copies as these floats) with its own barrier to
        /// compute-shader reads, or `record_host_depth` uploads it.
        pub fn host_depth(&self) -> &Buffer<f32> {
            self.host.host_depth()
        }

        /// Renders the next frames behind the host's depth in `host_depth` (`Some`, in that
        /// convention) or over nothing (`None`).
        pub fn set_occlusion(&mut self, convention: Option<DepthConvention>) -> Result<()> {
            self.host.set_occlusion(convention)
        }

        /// Records an upload of `values` (`[H][W]`, this size) into `host_depth`; refused while a
        /// frame is in flight.
        pub fn record_host_depth(&mut self, rec: &mut Recorder, values: &[f32]) -> Result<()> {
            self.host.record_host_depth_values(rec, values)
        }

        /// Records the copy of the host's depth `image` (`D32_SFLOAT` or `R32_SFLOAT`, this size)
        /// into `host_depth`; refused while a frame is in flight.
        pub fn record_host_depth_image(&mut self, rec: &mut Recorder, image: &HostImage) -> Result<()> {
            self.host.record_host_depth_image(rec, image)
        }

        /// Records the last recorded frame's outputs into the host's images, after `record` in the
        /// same recording (or a later one before `finish`): premultiplied RGBA into `color`
        /// (`R8G8B8A8_UNORM` or `R16G16B16A16_SFLOAT`), view depth into `depth` (`R32_SFLOAT`), each
        /// of this size ([`crate::targets`]).
        pub fn record_into_images(
            &self,
            rec: &mut Recorder,
            color: Option<&HostImage>,
            depth: Option<&HostImage>,
        ) -> Result<()> {
            self.host.record(rec, &self.outputs, color, depth)
        }
    };
}
pub(crate) use host_frame_methods;
