//! The whole splatting pass — project, bin, rasterize — and its adjoint, recorded into a
//! caller's recorder with buffers sized once ([`SplatFrame`]).
//!
//! Overflow protocol: the intersection total stays on the GPU during the iteration
//! ([`Bins::intersections`]). After the submission the caller reads it (one word, when it
//! chooses) and, if [`SplatFrame::needs_growth`] says so, calls [`SplatFrame::grow`] before the
//! next iteration; the overflowed frame lacks its farthest intersections, nothing else.
//!
//! Antialiased ([`Splatter::antialiased`], gsplat's `rasterize_mode="antialiased"`): the
//! projection also writes each Gaussian's compensation, and the binning and the rasterizer read
//! the opacities times it ([`super::compensate`], into [`SplatFrame`]'s own buffer); the adjoint
//! takes the opacity gradient back through that product, and the compensation's through the
//! projection. The caller's scene and gradient buffers are the same in both modes.

use crate::buffer::{Buffer, MemoryKind};
use crate::kernels::fill::Fill;
use crate::recorder::Recorder;
use crate::{Context, Result};

use super::bin::{Bins, TileBinning};
use super::compensate::{Compensate, Factors};
use super::host_depth::HostDepthPlane;
use super::project::{Geometry, Project, ProjectMode, Projection, ProjectionGrad};
use super::rasterize::{
    RasterFormat, RasterGrads, RasterInputs, RasterOutputs, RasterPartials, RasterUpstream, Rasterize,
};
use super::ProjectCamera;

/// The 3D Gaussians of one render.
#[derive(Debug)]
pub struct SplatScene<'a> {
    /// Planar `[3][N]`.
    pub means: &'a Buffer<f32>,
    /// Planar `[6][N]`, `(xx, xy, xz, yy, yz, zz)`.
    pub covariances: &'a Buffer<f32>,
    /// Planar `[C][N]`.
    pub colors: &'a Buffer<f32>,
    /// `[N]`, in `[0, 1]`.
    pub opacities: &'a Buffer<f32>,
    /// `C` floats.
    pub background: &'a Buffer<f32>,
    /// Gaussians.
    pub n: usize,
}

impl<'a> SplatScene<'a> {
    /// What the projection reads of this scene.
    fn geometry(&self) -> Geometry<'a> {
        Geometry { means: self.means, covariances: self.covariances }
    }

    /// What the rasterizer composites of this scene in `frame`: over its projection, with its
    /// compensated opacities when the frame has them.
    fn raster_inputs(&self, frame: &'a SplatFrame) -> RasterInputs<'a> {
        RasterInputs {
            projection: &frame.projection,
            colors: self.colors,
            opacities: frame.antialiased.as_ref().map_or(self.opacities, |a| &a.opacities),
            background: self.background,
            n: self.n,
        }
    }
}

/// Gradient outputs of the whole pass (written, not accumulated).
#[derive(Debug)]
pub struct SplatGrads<'a> {
    /// Planar `[3][N]`.
    pub means: &'a Buffer<f32>,
    /// Planar `[6][N]`.
    pub covariances: &'a Buffer<f32>,
    /// Planar `[C][N]`.
    pub colors: &'a Buffer<f32>,
    /// `[N]`.
    pub opacities: &'a Buffer<f32>,
}

/// The pipelines of the pass.
#[derive(Debug)]
pub struct Splatter {
    /// EWA projection.
    pub project: Project,
    /// Tile binning.
    pub binning: TileBinning,
    /// Rasterization.
    pub rasterize: Rasterize,
    /// The antialiased mode's opacity product ([`Splatter::antialiased`]).
    compensate: Option<Compensate>,
    zero: Fill,
}

impl Splatter {
    /// Creates every pipeline for `format`.
    pub fn new(ctx: &Context, format: RasterFormat) -> Result<Self> {
        Self::with_rasterize(ctx, Rasterize::new(ctx, format)?)
    }

    /// Creates the projection and binning pipelines around `rasterize` (e.g. one with another
    /// number of pixels per invocation, [`Rasterize::with_rows`]).
    pub fn with_rasterize(ctx: &Context, rasterize: Rasterize) -> Result<Self> {
        Ok(Self {
            project: Project::new(ctx)?,
            binning: TileBinning::new(ctx)?,
            rasterize,
            compensate: None,
            zero: Fill::new(ctx)?,
        })
    }

    /// This splatter in the antialiased mode (module docs); frames for it must be made after.
    pub fn antialiased(self, ctx: &Context) -> Result<Self> {
        let project = Project::with_mode(ctx, ProjectMode::Antialiased)?;
        Ok(Self { project, compensate: Some(Compensate::new(ctx)?), ..self })
    }

    /// This splatter dilating by `eps2d` (finite, > 0; [`Project::with_eps2d`]).
    pub fn with_eps2d(self, eps2d: f32) -> Result<Self> {
        Ok(Self { project: self.project.with_eps2d(eps2d)?, ..self })
    }

    /// Classic or antialiased.
    pub fn mode(&self) -> ProjectMode {
        self.project.mode()
    }

    /// Records project → bin → rasterize into `frame`, with a timestamp scope per stage.
    pub fn record_forward(
        &self,
        rec: &mut Recorder,
        scene: &SplatScene<'_>,
        camera: &ProjectCamera,
        frame: &SplatFrame,
    ) {
        self.record_forward_behind(rec, scene, camera, frame, None);
    }

    /// [`Splatter::record_forward`] behind a host's depth plane (`Some`): Gaussians behind the
    /// host's surface at a pixel do not contribute there ([`Rasterize::record_behind`]; the
    /// rasterizer must be built [`Rasterize::with_occlusion`]). Forward only.
    pub fn record_forward_behind(
        &self,
        rec: &mut Recorder,
        scene: &SplatScene<'_>,
        camera: &ProjectCamera,
        frame: &SplatFrame,
        host: Option<&HostDepthPlane<'_>>,
    ) {
        assert_eq!(
            (camera.width, camera.height),
            (frame.outputs.width, frame.outputs.height),
            "the frame was sized for another image size"
        );
        frame.assert_mode(self.mode());
        rec.scope("splat.project", |rec| {
            self.project.record(rec, scene.geometry(), camera, &frame.projection, scene.n);
            if let (Some(compensate), Some(aa)) = (&self.compensate, &frame.antialiased) {
                let factors = Factors { opacities: scene.opacities, compensations: &frame.projection.compensations };
                compensate.record(rec, factors, &aa.opacities, scene.n);
            }
        });
        let inputs = scene.raster_inputs(frame);
        rec.scope("splat.bin", |rec| {
            self.binning.record(rec, &frame.projection, inputs.opacities, scene.n, &frame.bins)
        });
        rec.scope("splat.rasterize", |rec| {
            self.rasterize.record_behind(rec, &frame.bins, &inputs, &frame.outputs, host)
        });
    }

    /// Records the adjoint of [`Splatter::record_forward`] (same scene, camera and frame).
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        scene: &SplatScene<'_>,
        camera: &ProjectCamera,
        frame: &SplatFrame,
        upstream: &RasterUpstream<'_>,
        grads: &SplatGrads<'_>,
    ) {
        assert!(!frame.forward_only, "a forward-only SplatFrame has no adjoint scratch: make it with SplatFrame::new");
        frame.assert_mode(self.mode());
        let inputs = scene.raster_inputs(frame);
        let raster_grads = RasterGrads {
            means2d: &frame.d_means2d,
            conics: &frame.d_conics,
            colors: grads.colors,
            // Antialiased: the gradient of the compensated opacities, split below.
            opacities: frame.antialiased.as_ref().map_or(grads.opacities, |a| &a.d_opacities),
            depths: self.rasterize.format().depth.then_some(&frame.d_depths),
        };
        rec.scope("splat.rasterize_backward", |rec| {
            if !self.rasterize.format().depth {
                // Without a depth plane nothing reaches the depths.
                self.zero.record(rec, &frame.d_depths.cast::<u32>(), 0, scene.n, 0);
            }
            self.rasterize.record_backward(
                rec,
                &frame.bins,
                &inputs,
                &frame.outputs,
                upstream,
                &raster_grads,
                &frame.partials,
            );
        });
        if let (Some(compensate), Some(aa)) = (&self.compensate, &frame.antialiased) {
            rec.scope("splat.compensate_backward", |rec| {
                let factors = Factors { opacities: scene.opacities, compensations: &frame.projection.compensations };
                compensate.record_backward(
                    rec,
                    factors,
                    &aa.d_opacities,
                    [grads.opacities, &aa.d_compensations],
                    scene.n,
                );
            });
        }
        let projection_grad = ProjectionGrad {
            means2d: &frame.d_means2d,
            conics: &frame.d_conics,
            depths: &frame.d_depths,
            compensations: frame.antialiased.as_ref().map(|a| &a.d_compensations),
        };
        let d_geometry = Geometry { means: grads.means, covariances: grads.covariances };
        rec.scope("splat.project_backward", |rec| {
            let (forward, grad) = (&frame.projection, &projection_grad);
            self.project.record_backward(rec, scene.geometry(), camera, forward, grad, d_geometry, scene.n);
        });
    }
}

/// Every buffer one render and its adjoint use, for up to `max_gaussians` and one image size.
#[derive(Debug)]
pub struct SplatFrame {
    /// Projection outputs.
    pub projection: Projection,
    /// Binning outputs.
    pub bins: Bins,
    /// The adjoint's per-intersection partials, sized with the bins.
    pub partials: RasterPartials,
    /// Rendered planes.
    pub outputs: RasterOutputs,
    /// Intermediate gradients `[N][2]`, `[N][3]`, `[N]`.
    pub d_means2d: Buffer<f32>,
    /// See `d_means2d`.
    pub d_conics: Buffer<f32>,
    /// See `d_means2d`.
    pub d_depths: Buffer<f32>,
    /// The antialiased mode's buffers (`None` for a classic splatter's frame).
    antialiased: Option<AntialiasedBuffers>,
    format: RasterFormat,
    /// Made by [`SplatFrame::forward_only`]: no adjoint scratch.
    forward_only: bool,
}

/// `[N]` each: the compensated opacities, and in the adjoint their gradient and the
/// compensations' (`[1]` in a forward-only frame).
#[derive(Debug)]
struct AntialiasedBuffers {
    opacities: Buffer<f32>,
    d_opacities: Buffer<f32>,
    d_compensations: Buffer<f32>,
}

impl SplatFrame {
    /// Buffers for `max_gaussians`, `capacity` intersections and a `width × height` image.
    pub fn new(
        ctx: &Context,
        splatter: &Splatter,
        max_gaussians: usize,
        capacity: usize,
        width: u32,
        height: u32,
    ) -> Result<Self> {
        Self::with_adjoint(ctx, splatter, max_gaussians, capacity, width, height, true)
    }

    /// [`SplatFrame::new`] for forward renders only (a runtime): no per-intersection partials or
    /// intermediate gradients, which a forward-only frame would otherwise carry at about 80 bytes
    /// per intersection; [`Splatter::record_backward`] refuses it.
    pub fn forward_only(
        ctx: &Context,
        splatter: &Splatter,
        max_gaussians: usize,
        capacity: usize,
        width: u32,
        height: u32,
    ) -> Result<Self> {
        Self::with_adjoint(ctx, splatter, max_gaussians, capacity, width, height, false)
    }

    fn with_adjoint(
        ctx: &Context,
        splatter: &Splatter,
        max_gaussians: usize,
        capacity: usize,
        width: u32,
        height: u32,
        adjoint: bool,
    ) -> Result<Self> {
        let n = if adjoint { max_gaussians.max(1) } else { 1 };
        let format = splatter.rasterize.format();
        let capacity = capacity.min(splatter.binning.max_capacity());
        let scratch = |len: usize, name: &str| Buffer::new(ctx, len, MemoryKind::DeviceLocal, name);
        let antialiased = match splatter.mode() {
            ProjectMode::Classic => None,
            ProjectMode::Antialiased => Some(AntialiasedBuffers {
                opacities: scratch(max_gaussians.max(1), "splat compensated opacities")?,
                d_opacities: scratch(n, "splat d_compensated opacities")?,
                d_compensations: scratch(n, "splat d_compensations")?,
            }),
        };
        Ok(Self {
            projection: Projection::new(ctx, max_gaussians)?,
            bins: Bins::new(ctx, &splatter.binning, max_gaussians, capacity, width, height)?,
            partials: RasterPartials::new(ctx, format, if adjoint { capacity } else { 0 })?,
            outputs: RasterOutputs::new(ctx, format, width, height)?,
            d_means2d: Buffer::new(ctx, 2 * n, MemoryKind::DeviceLocal, "splat d_means2d")?,
            d_conics: Buffer::new(ctx, 3 * n, MemoryKind::DeviceLocal, "splat d_conics")?,
            d_depths: Buffer::new(ctx, n, MemoryKind::DeviceLocal, "splat d_depths")?,
            antialiased,
            format,
            forward_only: !adjoint,
        })
    }

    /// Whether the intersection total of the last render (read from
    /// [`Bins::intersections`]) did not fit.
    pub fn needs_growth(&self, total: u32) -> bool {
        self.bins.overflowed(total)
    }

    /// Replaces the bins with ones holding `total` intersections and 25 % headroom (capped
    /// at what one sort takes); `Err` names the limit when even that cannot hold `total`.
    pub fn grow(&mut self, ctx: &Context, splatter: &Splatter, total: u32) -> Result<()> {
        let limit = splatter.binning.max_capacity();
        if total as usize > limit {
            return Err(crate::Error::Limit(format!(
                "{total} tile intersections exceed the {limit} one sort takes on this device (maxStorageBufferRange)"
            )));
        }
        self.set_capacity(ctx, splatter, (total as usize + total as usize / 4).min(limit))
    }

    /// Replaces the bins (and the partials) with ones of exactly `capacity` intersections.
    pub fn set_capacity(&mut self, ctx: &Context, splatter: &Splatter, capacity: usize) -> Result<()> {
        let (width, height) = (self.outputs.width, self.outputs.height);
        self.bins = Bins::new(ctx, &splatter.binning, self.bins.max_gaussians(), capacity, width, height)?;
        if !self.forward_only {
            self.partials = RasterPartials::new(ctx, self.format, capacity)?;
        }
        Ok(())
    }

    /// The format the frame was sized for.
    pub fn format(&self) -> RasterFormat {
        self.format
    }

    /// The mode of the splatter the frame was made for.
    pub fn mode(&self) -> ProjectMode {
        if self.antialiased.is_some() {
            ProjectMode::Antialiased
        } else {
            ProjectMode::Classic
        }
    }

    #[track_caller]
    fn assert_mode(&self, mode: ProjectMode) {
        assert_eq!(self.mode(), mode, "the SplatFrame was made for a splatter of another mode");
    }
}
