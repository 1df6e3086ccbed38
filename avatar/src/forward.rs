//! The forward pass of a TexAvatar after its decoders (DESIGN §5 steps 3–6), recorded into a
//! caller's recorder; shared by the trainer's iteration and the runtime [`crate::Renderer`], so
//! both render the same image from the same decoder outputs.
//!
//! Inputs: the decoder stack's outputs `geometry [11][R²]` and `appearance [3][R²]` (the stack
//! holds them after [`engine::kernels::nn::stack::Stack::record_forward`]), the frame's mesh
//! `[V][3]` (the template's topology), the template's [`TemplateTables`], a camera and a
//! background colour `[3]`.
//!
//! Steps and buffers (all allocated once, [`ForwardBuffers`]), for the paper's
//! [`Sampling::GlobalUv`]:
//! 1. `texel`: face frames `[F][9]` (the [`crate::model::Deformation`]'s kind), texel frames
//!    `[R²][12]`, lift of geometry channels 0..10 into payload channels 0..9, copies of RGB and
//!    opacity logit (payload `[13][R²]`: Σ 6, μ 3, rgb 3, opacity logit 1);
//! 2. `sample`: bilinear grid sample at the kept points (`samples [13][N]`), then means
//!    `[3][N]`, colours `[3][N]`, sigmoid opacities `[N]` (covariances stay in samples 0..6);
//! 3. `splat.*`: project, bin, rasterize over the background into the frame's image `[3][H][W]`.
//!
//! [`Sampling::LocalUv`] (the ablation) swaps lift and sample: `texel` writes the face frames,
//! the frames of the sample points (`sample_frames [12][N]`, each from the face the point lies
//! in, [`TemplateTables::sample_faces`]) and the local payload `[14][R²]` (geometry's 11
//! channels, then RGB); `sample` resamples it (`local_samples [14][N]`), lifts channels 0..10 of
//! each sample with its frame into samples 0..9 and copies RGB and opacity logit after them, so
//! `samples` has the same layout in both.
//!
//! The tile bins start at `intersections_per_gaussian · N` and grow on overflow: the host reads
//! the intersection total after the wait ([`Forward::grow_if_needed`]) and renders again.

use engine::kernels::model::gaussians::{GaussianInputs, Gaussians};
use engine::kernels::model::{GEOMETRY_CHANNELS, GEOMETRY_OPACITY, PAYLOAD_CHANNELS, PAYLOAD_OPACITY, PAYLOAD_RGB};
use engine::kernels::nn::stack::Stack;
use engine::kernels::splat::filter3d::{Filter3d, FilterCameras, FilterGaussians};
use engine::kernels::splat::host_depth::HostDepthPlane;
use engine::kernels::splat::rasterize::RasterFormat;
use engine::kernels::splat::render::{SplatFrame, SplatScene, Splatter};
use engine::kernels::splat::ProjectCamera;
use engine::kernels::texel::face_jacobian::FaceJacobians;
use engine::kernels::texel::grid_sample::{GridSample, MapShape, SampleInputs};
use engine::kernels::texel::lift::{Lift, LiftInputs};
use engine::kernels::texel::texel_frames::{FrameMesh, TexelCoverage, TexelFrames};
use engine::{Buffer, Context, MemoryKind, Recorder};

use crate::model::{Sampling, Variant};
use crate::template::TemplateTables;

/// Channels of the local payload of [`Sampling::LocalUv`]: geometry's 11, then RGB.
pub const LOCAL_PAYLOAD_CHANNELS: usize = GEOMETRY_CHANNELS + 3;
/// First RGB channel of the local payload.
pub const LOCAL_PAYLOAD_RGB: usize = GEOMETRY_CHANNELS;

/// The forward kernels.
#[derive(Debug)]
pub struct ForwardKernels {
    /// Face Jacobians.
    pub jacobians: FaceJacobians,
    /// Texel frames.
    pub frames: TexelFrames,
    /// Covariance and mean lift.
    pub lift: Lift,
    /// Grid sample (and its adjoint, for the trainer).
    pub sample: GridSample,
    /// Splatting inputs.
    pub gaussians: Gaussians,
    /// Project, bin, rasterize.
    pub splatter: Splatter,
}

/// The forward pass's work buffers (see the module docs for their shapes).
#[derive(Debug)]
pub struct ForwardBuffers {
    /// `[F][9]`.
    pub jacobians: Buffer<f32>,
    /// [`Sampling::GlobalUv`] only (one float otherwise): `[R²][12]`.
    pub frames: Buffer<f32>,
    /// [`Sampling::GlobalUv`] only: `[13][R²]`.
    pub payload: Buffer<f32>,
    /// `[13][N]`; covariances `(xx, xy, xz, yy, yz, zz)` in channels 0..6.
    pub samples: Buffer<f32>,
    /// `[3][N]`.
    pub means: Buffer<f32>,
    /// `[3][N]`.
    pub colors: Buffer<f32>,
    /// `[N]`, after the sigmoid.
    pub opacities: Buffer<f32>,
    /// [`Sampling::LocalUv`] only (one float otherwise): `[14][R²]`.
    pub local_payload: Buffer<f32>,
    /// [`Sampling::LocalUv`] only: `[14][N]`.
    pub local_samples: Buffer<f32>,
    /// [`Sampling::LocalUv`] only: `[12][N]`.
    pub sample_frames: Buffer<f32>,
    /// The render's buffers: image `[3][H][W]`, alpha, bins.
    pub frame: SplatFrame,
}

/// Kernels and buffers of the forward pass for one template and image size.
#[derive(Debug)]
pub struct Forward {
    /// The kernels.
    pub k: ForwardKernels,
    /// The buffers.
    pub b: ForwardBuffers,
    /// Texels `R²`.
    pub n_texels: usize,
    /// Kept Gaussians `N`.
    pub n_gaussians: usize,
    /// The sampling and deformation switches it was built for.
    pub variant: Variant,
    /// The 3D smoothing filter (`antialias = "mip"`, [`Forward::enable_filter3d`]).
    pub filter3d: Option<Filter3dPass>,
    r: usize,
}

/// The 3D smoothing filter of the forward pass: its kernels, the training cameras and, per kept
/// Gaussian, the sampling rate and the filtered covariances `[6][N]` and opacities `[N]` the
/// splatting reads.
#[derive(Debug)]
pub struct Filter3dPass {
    /// The kernels.
    pub kernels: Filter3d,
    /// The training cameras at training resolution.
    pub cameras: FilterCameras,
    /// `[N]`.
    pub rates: Buffer<f32>,
    /// `[6][N]`.
    pub covariances: Buffer<f32>,
    /// `[N]`.
    pub opacities: Buffer<f32>,
}

/// A device-local work buffer of `len` floats, one at least where the variant leaves it unused
/// (a Vulkan buffer cannot be empty); the trainer's pipeline allocates its gradients with it too.
pub fn device(ctx: &Context, len: usize, name: &str) -> engine::Result<Buffer<f32>> {
    Buffer::new(ctx, len.max(1), MemoryKind::DeviceLocal, name)
}

/// What a [`Forward`] is built for, the same for the trainer's and the runtime's.
#[derive(Debug, Clone, Copy)]
pub struct ForwardSpec {
    /// Images `(width, height)`.
    pub size: (u32, u32),
    /// Room for this many tile intersections per kept Gaussian to start with.
    pub intersections_per_gaussian: f32,
    /// The sampling and deformation switches.
    pub variant: Variant,
}

impl Forward {
    /// Creates the kernels and buffers of `spec.variant` for `tables` and images of `spec.size`.
    pub fn new(ctx: &Context, tables: &TemplateTables, spec: ForwardSpec) -> engine::Result<Self> {
        let splatter = Splatter::new(ctx, RasterFormat::RGB)?;
        Self::build(ctx, tables, spec, splatter, true)
    }

    /// [`Forward::new`] for forward renders only (the runtime), splatting with `splatter` (its
    /// own, with the depth plane and occlusion by a host's depth): no adjoint scratch
    /// ([`SplatFrame::forward_only`]).
    pub fn forward_only(
        ctx: &Context,
        tables: &TemplateTables,
        spec: ForwardSpec,
        splatter: Splatter,
    ) -> engine::Result<Self> {
        Self::build(ctx, tables, spec, splatter, false)
    }

    fn build(
        ctx: &Context,
        tables: &TemplateTables,
        spec: ForwardSpec,
        splatter: Splatter,
        adjoint: bool,
    ) -> engine::Result<Self> {
        let ForwardSpec { size, intersections_per_gaussian, variant } = spec;
        let splatter = variant.antialias.splatter(ctx, splatter)?;
        let k = ForwardKernels {
            jacobians: FaceJacobians::with_frame(ctx, variant.deformation.face_frame())?,
            frames: TexelFrames::new(ctx)?,
            lift: Lift::new(ctx)?,
            sample: GridSample::new(ctx)?,
            gaussians: Gaussians::new(ctx)?,
            splatter,
        };
        let (n, g) = (tables.texels(), tables.gaussians());
        let capacity = ((g as f64 * f64::from(intersections_per_gaussian)).ceil() as usize).max(1);
        let local = variant.sampling == Sampling::LocalUv;
        // Each sampling's buffers only: the other's are one float.
        let local_len = |len: usize| if local { len } else { 1 };
        let global_len = |len: usize| if local { 1 } else { len };
        let b = ForwardBuffers {
            jacobians: device(ctx, 9 * tables.faces.len() / 3, "face jacobians")?,
            frames: device(ctx, global_len(12 * n), "texel frames")?,
            payload: device(ctx, global_len(PAYLOAD_CHANNELS * n), "payload")?,
            samples: device(ctx, PAYLOAD_CHANNELS * g, "samples")?,
            means: device(ctx, 3 * g, "means")?,
            colors: device(ctx, 3 * g, "colors")?,
            opacities: device(ctx, g, "opacities")?,
            local_payload: device(ctx, local_len(LOCAL_PAYLOAD_CHANNELS * n), "local payload")?,
            local_samples: device(ctx, local_len(LOCAL_PAYLOAD_CHANNELS * g), "local samples")?,
            // One frame at least: the tables hold one placeholder sample face when none is kept.
            sample_frames: device(ctx, local_len(12 * g.max(1)), "sample frames")?,
            frame: if adjoint {
                SplatFrame::new(ctx, &k.splatter, g, capacity, size.0, size.1)?
            } else {
                SplatFrame::forward_only(ctx, &k.splatter, g, capacity, size.0, size.1)?
            },
        };
        Ok(Self { k, b, n_texels: n, n_gaussians: g, variant, filter3d: None, r: tables.raster.resolution })
    }

    /// Adds the 3D smoothing filter over the training cameras `cameras` (at training
    /// resolution) with variance scale `scale`: every later [`Forward::record_gaussians`] ends
    /// with it, and the splatting reads its outputs.
    pub fn enable_filter3d(&mut self, ctx: &Context, cameras: &[ProjectCamera], scale: f32) -> engine::Result<()> {
        let g = self.n_gaussians;
        self.filter3d = Some(Filter3dPass {
            kernels: Filter3d::new(ctx, scale)?,
            cameras: FilterCameras::new(ctx, cameras)?,
            rates: device(ctx, g, "filter3d rates")?,
            covariances: device(ctx, 6 * g, "filter3d covariances")?,
            opacities: device(ctx, g, "filter3d opacities")?,
        });
        Ok(())
    }

    /// What the splatting reads as covariances `[6][N]` and opacities `[N]`: the filtered ones
    /// with the 3D filter, else the Gaussians' own.
    pub fn splat_gaussians(&self) -> FilterGaussians<'_> {
        match &self.filter3d {
            Some(f) => FilterGaussians { covariances: &f.covariances, opacities: &f.opacities },
            None => FilterGaussians { covariances: &self.b.samples, opacities: &self.b.opacities },
        }
    }

    /// The payload's map shape `[13][R][R]`.
    pub fn payload_shape(&self) -> MapShape {
        MapShape { channels: PAYLOAD_CHANNELS, height: self.r, width: self.r }
    }

    /// The local payload's map shape `[14][R][R]` ([`Sampling::LocalUv`]).
    pub fn local_payload_shape(&self) -> MapShape {
        MapShape { channels: LOCAL_PAYLOAD_CHANNELS, height: self.r, width: self.r }
    }

    /// Whether it lifts after sampling ([`Sampling::LocalUv`]).
    pub fn samples_locally(&self) -> bool {
        self.variant.sampling == Sampling::LocalUv
    }

    /// The splatting scene over `background`.
    pub fn scene<'a>(&'a self, background: &'a Buffer<f32>) -> SplatScene<'a> {
        let FilterGaussians { covariances, opacities } = self.splat_gaussians();
        SplatScene {
            means: &self.b.means,
            covariances,
            colors: &self.b.colors,
            opacities,
            background,
            n: self.n_gaussians,
        }
    }

    /// The face Jacobians of `vertices`, then the frames of the texels `coverage` names.
    fn record_frames(
        &self,
        rec: &mut Recorder,
        vertices: &Buffer<f32>,
        tables: &TemplateTables,
        coverage: &TexelCoverage<'_>,
        frames: &Buffer<f32>,
    ) {
        let jacobians = &self.b.jacobians;
        self.k.jacobians.record(rec, vertices, &tables.faces, jacobians);
        self.k.frames.record(rec, FrameMesh { jacobians, vertices, faces: &tables.faces }, coverage, frames);
    }

    /// Records steps 1–2 (module docs) on `stack`'s outputs and the mesh `vertices`: the kept
    /// Gaussians land in the buffers (and through the 3D filter, when it is on); nothing is
    /// rendered.
    pub fn record_gaussians(&self, rec: &mut Recorder, stack: &Stack, tables: &TemplateTables, vertices: &Buffer<f32>) {
        self.record_unfiltered(rec, stack, tables, vertices);
        if let Some(f) = &self.filter3d {
            let (g, b) = (self.n_gaussians, &self.b);
            rec.scope("filter3d", |rec| {
                let input = FilterGaussians { covariances: &b.samples, opacities: &b.opacities };
                let out = FilterGaussians { covariances: &f.covariances, opacities: &f.opacities };
                f.kernels.record(rec, &b.means, &f.cameras, input, &f.rates, out, g);
            });
        }
    }

    fn record_unfiltered(&self, rec: &mut Recorder, stack: &Stack, tables: &TemplateTables, vertices: &Buffer<f32>) {
        let (n, g, b) = (self.n_texels, self.n_gaussians, &self.b);
        let (geometry, appearance) = (stack.tensor("geometry"), stack.tensor("appearance"));
        if self.samples_locally() {
            rec.scope("texel", |rec| {
                let coverage = TexelCoverage { faces: &tables.sample_faces, barycentrics: &tables.sample_barycentrics };
                self.record_frames(rec, vertices, tables, &coverage, &b.sample_frames);
                rec.copy_buffer(
                    geometry.range(0, GEOMETRY_CHANNELS * n),
                    b.local_payload.range(0, GEOMETRY_CHANNELS * n),
                );
                rec.copy_buffer(appearance.range(0, 3 * n), b.local_payload.range(LOCAL_PAYLOAD_RGB * n, 3 * n));
            });
            rec.scope("sample", |rec| {
                let shape = self.local_payload_shape();
                self.k.sample.record(
                    rec,
                    SampleInputs { map: &b.local_payload, shape, points: &tables.points, n: g },
                    &b.local_samples,
                );
                self.k.lift.record(
                    rec,
                    LiftInputs { local: &b.local_samples, frames: &b.sample_frames, n: g },
                    &b.samples,
                );
                let (from, to) = (&b.local_samples, &b.samples);
                rec.copy_buffer(from.range(LOCAL_PAYLOAD_RGB * g, 3 * g), to.range(PAYLOAD_RGB * g, 3 * g));
                rec.copy_buffer(from.range(GEOMETRY_OPACITY * g, g), to.range(PAYLOAD_OPACITY * g, g));
                let out = GaussianInputs { means: &b.means, colors: &b.colors, opacities: &b.opacities };
                self.k.gaussians.record(rec, &b.samples, &out, g);
            });
            return;
        }
        rec.scope("texel", |rec| {
            let coverage = TexelCoverage { faces: &tables.texel_faces, barycentrics: &tables.barycentrics };
            self.record_frames(rec, vertices, tables, &coverage, &b.frames);
            self.k.lift.record(rec, LiftInputs { local: geometry, frames: &b.frames, n }, &b.payload);
            rec.copy_buffer(appearance.range(0, 3 * n), b.payload.range(PAYLOAD_RGB * n, 3 * n));
            rec.copy_buffer(geometry.range(GEOMETRY_OPACITY * n, n), b.payload.range(PAYLOAD_OPACITY * n, n));
        });
        rec.scope("sample", |rec| {
            self.k.sample.record(
                rec,
                SampleInputs { map: &b.payload, shape: self.payload_shape(), points: &tables.points, n: g },
                &b.samples,
            );
            let out = GaussianInputs { means: &b.means, colors: &b.colors, opacities: &b.opacities };
            self.k.gaussians.record(rec, &b.samples, &out, g);
        });
    }

    /// Records step 3 (module docs): the image lands in `self.b.frame.outputs.image`.
    pub fn record_splat(&self, rec: &mut Recorder, background: &Buffer<f32>, camera: &ProjectCamera) {
        self.k.splatter.record_forward(rec, &self.scene(background), camera, &self.b.frame);
    }

    /// [`Forward::record_splat`] behind a host's depth plane when `host` is `Some`
    /// ([`Splatter::record_forward_behind`]).
    pub fn record_splat_behind(
        &self,
        rec: &mut Recorder,
        background: &Buffer<f32>,
        camera: &ProjectCamera,
        host: Option<&HostDepthPlane<'_>>,
    ) {
        self.k.splatter.record_forward_behind(rec, &self.scene(background), camera, &self.b.frame, host);
    }

    /// Grows the bins when a render's intersection `total` (read back after its wait)
    /// overflowed them; returns whether it grew (render again: the overflowed image lacks its
    /// farthest intersections).
    pub fn grow_if_needed(&mut self, ctx: &Context, total: u32) -> engine::Result<bool> {
        if !self.b.frame.needs_growth(total) {
            return Ok(false);
        }
        self.b.frame.grow(ctx, &self.k.splatter, total)?;
        Ok(true)
    }
}
