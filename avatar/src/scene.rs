//! Several avatars in one frame: each member's [`Renderer`] records its decoders, placement,
//! lift and sample, their Gaussians are gathered into one set, and that set goes through
//! **one** projection, binning, sort and rasterization, so heads that interpenetrate overlap
//! per pixel by depth. The outputs are a [`Renderer`]'s: premultiplied RGBA and expected depth,
//! and the image over the scene's background; the scene can render behind a host's depth.
//!
//! Per frame ([`Scene::record`], record only): every member is checked before anything is
//! recorded (its renderer of the scene's size, not in flight; its pose; the scene's camera);
//! then each member's Gaussians are recorded and copied into the scene's planar buffers at the
//! member's offset (members in the order given), then the splatting and the composite. After
//! the submission completed, [`Scene::finish`] grows the bins when the frame overflowed them and
//! releases the members' renderers.
//!
//! One splatting means one antialiasing for every member: a scene splats as
//! [`crate::model::Antialias::None`] unless set otherwise ([`Scene::set_antialias`]), and refuses a member
//! whose avatar was trained with another (its Gaussians' sizes were fitted to that filter).

use engine::kernels::splat::composite::{Composite, CompositeOutputs};
use engine::kernels::splat::host_depth::DepthConvention;
use engine::kernels::splat::render::{SplatFrame, SplatScene, Splatter};
use engine::kernels::splat::ProjectCamera;
use engine::{Buffer, Context, HostImage, MemoryKind, Recorder};

use crate::camera::Camera;
use crate::error::{AvatarError, Result};
use crate::flame::FlameDrive;
use crate::model::Antialias;
use crate::renderer::readback::PlaneDownloads;
use crate::renderer::{check_image_size, runtime_splatter, Avatar, DrivenInput, FrameInput, RenderedPlanes, Renderer};
use crate::targets::HostIo;
use data::flame::FlameFrame;

/// What poses one member.
#[derive(Debug, Clone, Copy)]
pub enum Pose<'a> {
    /// A tracked mesh and codes, as in [`FrameInput`].
    Tracked {
        /// `[V][3]`, the template's order.
        vertices: &'a [[f32; 3]],
        /// FLAME expression ψ (≤ 100).
        expression: &'a [f32],
        /// Pose θ (≤ 15).
        pose: &'a [f32],
        /// Emotion η (≤ 128).
        emotion: &'a [f32],
    },
    /// FLAME parameters through a drive made for the member's avatar, as in [`DrivenInput`].
    Driven {
        /// The drive.
        drive: &'a FlameDrive,
        /// The parameters.
        flame: &'a FlameFrame,
        /// Emotion η (≤ 128).
        emotion: &'a [f32],
    },
}

/// One avatar of a scene's frame: its renderer (placed with [`Renderer::set_placement`]) and pose.
#[derive(Debug)]
pub struct Member<'a> {
    /// The avatar.
    pub avatar: &'a Avatar,
    /// Its renderer, of the scene's size.
    pub renderer: &'a mut Renderer,
    /// Its pose this frame.
    pub pose: Pose<'a>,
}

/// One splatting of several avatars' Gaussians (module docs).
#[derive(Debug)]
pub struct Scene {
    antialias: Antialias,
    splatter: Splatter,
    frame: SplatFrame,
    composite: Composite,
    outputs: CompositeOutputs,
    /// Planar `[3][N]`, `[6][N]`, `[3][N]`, `[N]` over every member's Gaussians.
    means: Buffer<f32>,
    covariances: Buffer<f32>,
    colors: Buffer<f32>,
    opacities: Buffer<f32>,
    zero_background: Buffer<f32>,
    background: Buffer<f32>,
    host: HostIo,
    intersections: Buffer<u32>,
    size: (u32, u32),
    max_gaussians: usize,
}

impl Scene {
    /// A scene of `width × height` for up to `max_gaussians` Gaussians in all (the sum of its
    /// members' [`Avatar::gaussians`]), its image over `background`; its tile bins start at
    /// `intersections_per_gaussian · max_gaussians` and grow on overflow.
    pub fn new(
        ctx: &Context,
        width: u32,
        height: u32,
        max_gaussians: usize,
        intersections_per_gaussian: f32,
        background: [f32; 3],
    ) -> Result<Self> {
        check_image_size(ctx, width, height, "scene")?;
        if !(intersections_per_gaussian.is_finite() && intersections_per_gaussian > 0.0) {
            return Err(AvatarError::Input(format!(
                "intersections per Gaussian {intersections_per_gaussian} must be finite and positive"
            )));
        }
        if background.iter().any(|x| !x.is_finite()) {
            return Err(AvatarError::Input(format!("the background {background:?} must be finite")));
        }
        let limit = (ctx.caps().max_storage_buffer_range / 4 / 6) as usize;
        if max_gaussians == 0 || max_gaussians > limit {
            return Err(AvatarError::Input(format!(
                "a scene of {max_gaussians} Gaussians: this device's buffers hold 1..={limit} (maxStorageBufferRange)"
            )));
        }
        let splatter = runtime_splatter(ctx)?;
        let capacity = ((max_gaussians as f64 * f64::from(intersections_per_gaussian)).ceil() as usize).max(1);
        let frame = SplatFrame::forward_only(ctx, &splatter, max_gaussians, capacity, width, height)?;
        let pixels = width as usize * height as usize;
        let device = |len: usize, name: &str| Buffer::new(ctx, len, MemoryKind::DeviceLocal, name);
        Ok(Self {
            antialias: Antialias::None,
            splatter,
            frame,
            composite: Composite::new(ctx)?,
            outputs: CompositeOutputs::new(ctx, pixels)?,
            means: device(3 * max_gaussians, "scene means")?,
            covariances: device(6 * max_gaussians, "scene covariances")?,
            colors: device(3 * max_gaussians, "scene colours")?,
            opacities: device(max_gaussians, "scene opacities")?,
            zero_background: Buffer::from_slice(ctx, &[0.0; 3], MemoryKind::DeviceLocal, "scene zero background")?,
            background: Buffer::from_slice(ctx, &background, MemoryKind::DeviceLocal, "scene background")?,
            host: HostIo::new(ctx, (width, height), "Scene")?,
            intersections: Buffer::new(ctx, 1, MemoryKind::Readback, "scene intersections readback")?,
            size: (width, height),
            max_gaussians,
        })
    }

    crate::targets::host_frame_methods!();

    /// Splats with `antialias` from now on (its members' avatars must have been trained with
    /// it); refused while a frame is in flight.
    pub fn set_antialias(&mut self, ctx: &Context, antialias: Antialias) -> Result<()> {
        self.host.ready()?;
        if antialias != self.antialias {
            let splatter = antialias.splatter(ctx, runtime_splatter(ctx)?)?;
            let bins = &self.frame.bins;
            let (capacity, (width, height)) = (bins.capacity(), self.size);
            self.frame = SplatFrame::forward_only(ctx, &splatter, self.max_gaussians, capacity, width, height)?;
            (self.splatter, self.antialias) = (splatter, antialias);
        }
        Ok(())
    }

    /// How this scene filters its Gaussians against the pixel grid.
    pub fn antialias(&self) -> Antialias {
        self.antialias
    }

    /// Records one frame of `members` seen by `camera` (module docs); refused input records
    /// nothing.
    pub fn record(&mut self, rec: &mut Recorder, camera: &Camera, members: &mut [Member<'_>]) -> Result<()> {
        self.host.ready()?;
        let total: usize = members.iter().map(|m| m.avatar.gaussians()).sum();
        if total > self.max_gaussians {
            return Err(AvatarError::Input(format!(
                "the members have {total} Gaussians; this scene was made for {}",
                self.max_gaussians
            )));
        }
        // Every member checked before anything is recorded.
        let mut checked = Vec::with_capacity(members.len());
        for (k, m) in members.iter().enumerate() {
            let member = |e: AvatarError| AvatarError::Input(format!("scene member {k}: {e}"));
            let trained = m.avatar.file().config.antialias;
            if trained != self.antialias {
                return Err(member(AvatarError::Input(format!(
                    "its avatar was trained with antialias = {}, this scene splats with {} (Scene::set_antialias)",
                    trained.word(),
                    self.antialias.word()
                ))));
            }
            if m.renderer.size() != self.size {
                return Err(member(AvatarError::Input(format!(
                    "its renderer is {:?}, the scene {:?}",
                    m.renderer.size(),
                    self.size
                ))));
            }
            let prepared = match m.pose {
                Pose::Tracked { vertices, expression, pose, emotion } => {
                    let input = FrameInput { vertices, expression, pose, emotion, camera };
                    let (codes, mesh) = m.renderer.tracked(m.avatar, &input).map_err(member)?;
                    (codes.map(<[f32]>::to_vec), mesh)
                }
                Pose::Driven { drive, flame, emotion } => {
                    let input = DrivenInput { flame, emotion, camera };
                    let (expression, pose, mesh) = m.renderer.driven(m.avatar, drive, &input).map_err(member)?;
                    ([expression, pose, emotion.to_vec()], mesh)
                }
            };
            checked.push(prepared);
        }
        let mut at = 0;
        for (m, (codes, mesh)) in members.iter_mut().zip(checked) {
            let codes = [&codes[0][..], &codes[1][..], &codes[2][..]];
            m.renderer.record_gaussians(rec, m.avatar, codes, camera, mesh);
            let (n, fwd) = (m.avatar.gaussians(), m.renderer.forward());
            // The Gaussians as splatted: through the member's 3D filter when it has one.
            let (b, splat) = (&fwd.b, fwd.splat_gaussians());
            rec.scope("scene.gather", |rec| {
                let big = self.max_gaussians;
                for c in 0..3 {
                    rec.copy_buffer(b.means.range(c * n, n), self.means.range(c * big + at, n));
                    rec.copy_buffer(b.colors.range(c * n, n), self.colors.range(c * big + at, n));
                }
                for c in 0..6 {
                    rec.copy_buffer(splat.covariances.range(c * n, n), self.covariances.range(c * big + at, n));
                }
                rec.copy_buffer(splat.opacities.range(0, n), self.opacities.range(at, n));
            });
            at += n;
        }
        // Past the members' Gaussians the planes hold whatever an earlier frame left; the
        // splatting reads only the first `total` of each.
        let scene = SplatScene {
            means: &self.means,
            covariances: &self.covariances,
            colors: &self.colors,
            opacities: &self.opacities,
            background: &self.zero_background,
            n: total,
        };
        let c = camera;
        let project = ProjectCamera::new(c.world_to_camera, c.fx, c.fy, c.cx, c.cy, c.width, c.height);
        self.splatter.record_forward_behind(rec, &scene, &project, &self.frame, self.host.plane().as_ref());
        rec.scope("composite", |rec| self.composite.record(rec, &self.frame.outputs, &self.background, &self.outputs));
        rec.copy_buffer(self.frame.bins.intersections.range(0, 1), self.intersections.whole());
        self.host.set_in_flight(true);
        Ok(())
    }

    /// After the submission of a [`Scene::record`] completed: releases the members' renderers
    /// and grows the bins when the frame overflowed them. Returns whether the frame is complete
    /// (`false`: record it again).
    pub fn finish(&mut self, ctx: &Context, renderers: &mut [&mut Renderer]) -> Result<bool> {
        self.host.set_in_flight(false);
        for r in renderers.iter_mut() {
            r.host.set_in_flight(false);
        }
        let total = self.intersections.read()[0];
        if !self.frame.needs_growth(total) {
            return Ok(true);
        }
        self.frame.grow(ctx, &self.splatter, total)?;
        Ok(false)
    }

    /// Records, submits and waits for one frame (again once if it overflowed the bins) and reads
    /// back its planes.
    pub fn render(&mut self, ctx: &Context, camera: &Camera, members: &mut [Member<'_>]) -> Result<RenderedPlanes> {
        for _ in 0..2 {
            let mut rec = ctx.recorder()?;
            self.record(&mut rec, camera, members)?;
            let planes = PlaneDownloads::record(&mut rec, &self.outputs)?;
            ctx.submit(rec)?.wait()?;
            let mut renderers: Vec<&mut Renderer> = members.iter_mut().map(|m| &mut *m.renderer).collect();
            if self.finish(ctx, &mut renderers)? {
                return Ok(planes.read());
            }
        }
        Err(AvatarError::Input("the tile intersections overflowed twice".into()))
    }
}
