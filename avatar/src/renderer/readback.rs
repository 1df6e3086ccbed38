//! Rendering in the renderer's own submissions and reading the planes back: the convenience a
//! program without its own command buffers uses ([`Renderer::render`] and its twins).

use engine::kernels::splat::composite::CompositeOutputs;
use engine::{Context, Readback, Recorder};

use super::{Avatar, DrivenInput, FrameInput, Renderer};
use crate::error::{AvatarError, Result};
use crate::flame::FlameDrive;

/// A frame's planes read back ([`Renderer::render_planes`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedPlanes {
    /// Planar `[3][H][W]` over the avatar's background ([`Renderer::image`]).
    pub image: Vec<f32>,
    /// Planar `[4][H][W]`: premultiplied RGB, then alpha ([`Renderer::rgba`]).
    pub rgba: Vec<f32>,
    /// `[H][W]` expected view depth, `+∞` where alpha is 0 ([`Renderer::depth`]).
    pub depth: Vec<f32>,
}

/// A frame's three planes recorded for download ([`PlaneDownloads::read`] after the wait).
pub(crate) struct PlaneDownloads {
    planes: [Readback<f32>; 3],
    pixels: usize,
}

impl PlaneDownloads {
    /// Records the downloads of `outputs`' baked image, RGBA and depth.
    pub fn record(rec: &mut Recorder, outputs: &CompositeOutputs) -> Result<Self> {
        let planes = [rec.download(&outputs.baked)?, rec.download(&outputs.rgba)?, rec.download(&outputs.depth)?];
        Ok(Self { planes, pixels: outputs.pixels })
    }

    /// The planes, once the submission completed.
    pub fn read(&self) -> RenderedPlanes {
        let [image, rgba, depth] = [0, 1, 2].map(|k| self.planes[k].read());
        let p = self.pixels;
        RenderedPlanes { image: image[..3 * p].to_vec(), rgba: rgba[..4 * p].to_vec(), depth: depth[..p].to_vec() }
    }
}

impl Renderer {
    /// Records, submits and waits for one frame (again once if it overflowed the bins) and
    /// returns its image `[3][H][W]`.
    pub fn render(&mut self, ctx: &Context, avatar: &Avatar, input: &FrameInput<'_>) -> Result<Vec<f32>> {
        self.render_with(ctx, |r, rec| r.record(rec, avatar, input))
    }

    /// [`Renderer::render`] of a frame posed by FLAME parameters ([`Renderer::record_driven`]).
    pub fn render_driven(
        &mut self,
        ctx: &Context,
        avatar: &Avatar,
        drive: &FlameDrive,
        input: &DrivenInput<'_>,
    ) -> Result<Vec<f32>> {
        self.render_with(ctx, |r, rec| r.record_driven(rec, avatar, drive, input))
    }

    /// [`Renderer::render`] with every output plane read back.
    pub fn render_planes(&mut self, ctx: &Context, avatar: &Avatar, input: &FrameInput<'_>) -> Result<RenderedPlanes> {
        self.render_planes_with(ctx, |r, rec| r.record(rec, avatar, input))
    }

    /// [`Renderer::render_driven`] with every output plane read back.
    pub fn render_driven_planes(
        &mut self,
        ctx: &Context,
        avatar: &Avatar,
        drive: &FlameDrive,
        input: &DrivenInput<'_>,
    ) -> Result<RenderedPlanes> {
        self.render_planes_with(ctx, |r, rec| r.record_driven(rec, avatar, drive, input))
    }

    fn render_with(
        &mut self,
        ctx: &Context,
        record: impl Fn(&mut Self, &mut Recorder) -> Result<()>,
    ) -> Result<Vec<f32>> {
        for _ in 0..2 {
            let mut rec = ctx.recorder()?;
            record(self, &mut rec)?;
            let image = rec.download(self.image())?;
            ctx.submit(rec)?.wait()?;
            if self.finish(ctx)? {
                let (w, h) = self.size;
                return Ok(image.read()[..3 * w as usize * h as usize].to_vec());
            }
        }
        Err(AvatarError::Input("the tile intersections overflowed twice".into()))
    }

    fn render_planes_with(
        &mut self,
        ctx: &Context,
        record: impl Fn(&mut Self, &mut Recorder) -> Result<()>,
    ) -> Result<RenderedPlanes> {
        for _ in 0..2 {
            let mut rec = ctx.recorder()?;
            record(self, &mut rec)?;
            let planes = PlaneDownloads::record(&mut rec, &self.outputs)?;
            ctx.submit(rec)?.wait()?;
            if self.finish(ctx)? {
                return Ok(planes.read());
            }
        }
        Err(AvatarError::Input("the tile intersections overflowed twice".into()))
    }
}
