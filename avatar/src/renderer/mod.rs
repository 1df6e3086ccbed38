//! The forward-only runtime: an [`Avatar`] (a checked avatar file and its texel tables on the
//! GPU) and a [`Renderer`] per image size, with every buffer allocated once.
//!
//! Per frame ([`Renderer::record`], record only, into the caller's recorder):
//! 1. checks the [`FrameInput`] — the tracked mesh `[V][3]` in the template's topology, the
//!    expression / pose / emotion code, an OpenCV camera of the renderer's size — and records
//!    nothing when it is refused;
//! 2. writes the code `[243]`, the camera's Plücker map `[6][S][S]` and the mesh into the
//!    renderer's host-visible input buffer, and records their copies to the device;
//! 3. records the decoders (a forward-only stack: no gradient buffers), then lift and sample
//!    ([`crate::forward`]); with a [`Placement`] other than the identity, the sampled Gaussians
//!    are placed in the world ([`engine::kernels::model::place`] says why the Gaussians and not
//!    the mesh) and the Plücker map is taken in the avatar's frame;
//! 4. splatting with the depth plane, over background 0 and — after
//!    [`Renderer::set_occlusion`] — behind the host's depth in [`Renderer::host_depth`], then
//!    the composite ([`engine::kernels::splat::composite`]) and a copy of the intersection total.
//!
//! After the submission completes: [`Renderer::image`] is planar RGB `[3][H][W]` over the
//! avatar's background (what `play` and `render` write), [`Renderer::rgba`] planar premultiplied
//! `[4][H][W]` with alpha `1 − T`, and [`Renderer::depth`] the expected view depth `[H][W]`. Then
//! [`Renderer::finish`] reads the intersection total and grows the tile bins when the frame
//! overflowed them (that frame lacks its farthest intersections: record it again).
//! [`Renderer::render`] does all of it in its own submission and downloads the image.
//!
//! [`Renderer::record_driven`] takes FLAME parameters instead of a mesh ([`DrivenInput`]): the
//! packed frame goes through the same input buffer and the GPU skinning of a
//! [`FlameDrive`] writes the mesh in the same recording; the codes are the frame's expression
//! (its first 100 components) and its 15 joint rotations.
//!
//! One frame in flight per renderer: the input buffer is written while recording, so the
//! previous submission that used this renderer must have completed before the next
//! [`Renderer::record`], which is refused until [`Renderer::finish`] was called (a host engine
//! with several frames in flight makes a renderer per frame).

use engine::kernels::model::place::Place;
use engine::kernels::nn::stack::Stack;
use engine::kernels::splat::composite::{Composite, CompositeOutputs};
use engine::kernels::splat::host_depth::DepthConvention;
use engine::kernels::splat::rasterize::{RasterFormat, Rasterize};
use engine::kernels::splat::render::Splatter;
use engine::kernels::splat::ProjectCamera;
use engine::{Buffer, Context, HostImage, MemoryKind, Recorder};

use crate::camera::{plucker_map_placed, Camera};
use crate::error::{AvatarError, Result};
use crate::file::{stack_spec, AvatarFile};
use crate::flame::{FlameDrive, MAX_FLAME_FRAME};
use crate::forward::{Forward, ForwardSpec};
use crate::model::{frame_code, CODE_LEN, EXPRESSION_LEN};
use crate::placement::Placement;
use crate::targets::HostIo;
use crate::template::{uv_tables, TemplateTables};
use data::flame::FlameFrame;
use engine::kernels::texel::uv_raster::{SampleGrid, UvRaster};

mod checks;
pub(crate) mod readback;

pub(crate) use checks::check_image_size;
pub use readback::RenderedPlanes;

/// The largest image side a renderer takes (the splatting's tile grid and buffers stay well
/// inside every device's limits below it).
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// A loaded avatar: the file's contents and its texel tables on the GPU.
#[derive(Debug)]
pub struct Avatar {
    file: AvatarFile,
    tables: TemplateTables,
}

impl Avatar {
    /// Reads and checks the avatar file at `path` and uploads its tables.
    pub fn load(ctx: &Context, path: &std::path::Path) -> Result<Self> {
        let (file, raster, grid) = AvatarFile::read_with_tables(path)?;
        Self::with_tables(ctx, file, raster, grid)
    }

    /// Builds and uploads the tables of an avatar already in memory.
    pub fn from_file(ctx: &Context, file: AvatarFile) -> Result<Self> {
        let c = &file.config;
        let (raster, grid) = uv_tables(&file.template, c.model.r, c.g, c.min_coverage);
        Self::with_tables(ctx, file, raster, grid)
    }

    fn with_tables(ctx: &Context, file: AvatarFile, raster: UvRaster, grid: SampleGrid) -> Result<Self> {
        let c = &file.config;
        let tables = TemplateTables::upload(ctx, &file.template, raster, grid)?;
        if tables.gaussians() == 0 {
            return Err(AvatarError::Input(format!(
                "no sample of the {}² grid has coverage ≥ {} in the template's UV layout",
                c.g, c.min_coverage
            )));
        }
        Ok(Self { file, tables })
    }

    /// The file's contents.
    pub fn file(&self) -> &AvatarFile {
        &self.file
    }

    /// Vertices per mesh.
    pub fn vertices(&self) -> usize {
        self.file.template.positions.len()
    }

    /// Gaussians per frame.
    pub fn gaussians(&self) -> usize {
        self.tables.gaussians()
    }
}

/// One frame to render.
#[derive(Debug, Clone, Copy)]
pub struct FrameInput<'a> {
    /// The tracked mesh, the template's vertex count and order.
    pub vertices: &'a [[f32; 3]],
    /// FLAME expression ψ (up to 100; zero-padded).
    pub expression: &'a [f32],
    /// Pose θ (up to 15; zero-padded).
    pub pose: &'a [f32],
    /// Emotion code η (up to 128; zero-padded).
    pub emotion: &'a [f32],
    /// The camera: OpenCV intrinsics and world-to-camera pose, the renderer's image size.
    pub camera: &'a Camera,
}

/// One frame driven by FLAME parameters ([`Renderer::record_driven`]).
#[derive(Debug, Clone, Copy)]
pub struct DrivenInput<'a> {
    /// Expression, joint rotations and translation (the identity is the avatar's).
    pub flame: &'a FlameFrame,
    /// Emotion code η (up to 128; zero-padded).
    pub emotion: &'a [f32],
    /// The camera, as in [`FrameInput::camera`].
    pub camera: &'a Camera,
}

/// Where a frame's mesh comes from.
pub(crate) enum Mesh<'a> {
    Tracked(&'a [[f32; 3]]),
    Flame(&'a FlameDrive, Vec<f32>),
}

/// Buffers and kernels that render one avatar at one image size (module docs).
#[derive(Debug)]
pub struct Renderer {
    stack: Stack,
    fwd: Forward,
    /// `[code | Plücker map | mesh or packed FLAME frame]`, written while recording.
    inputs: Buffer<f32>,
    vertices: Buffer<f32>,
    flame_frame: Buffer<f32>,
    flame_scratch: Buffer<f32>,
    background: Buffer<f32>,
    /// Three zeros: the rasterizer renders over it (premultiplied colour); the composite adds
    /// `background` for [`Renderer::image`].
    zero_background: Buffer<f32>,
    composite: Composite,
    outputs: CompositeOutputs,
    place: Place,
    placement: Placement,
    /// Also keeps whether a frame was recorded and [`Renderer::finish`] not called since.
    pub(crate) host: HostIo,
    intersections: Buffer<u32>,
    size: (u32, u32),
    view_size: usize,
}

impl Renderer {
    /// Allocates everything for `avatar` at `width × height` and uploads its decoder
    /// parameters.
    pub fn new(ctx: &Context, avatar: &Avatar, width: u32, height: u32) -> Result<Self> {
        check_image_size(ctx, width, height, "image")?;
        let file = &avatar.file;
        let stack = Stack::forward_only(ctx, stack_spec(&file.config))?;
        stack.upload_params(ctx, &file.params)?;
        let spec = ForwardSpec {
            size: (width, height),
            intersections_per_gaussian: intersections_for_size(file, width, height),
            variant: file.config.variant(),
        };
        let mut fwd = Forward::forward_only(ctx, &avatar.tables, spec, runtime_splatter(ctx)?)?;
        if file.config.antialias.filter3d() {
            // The training cameras' rates, whatever this renderer's size: the avatar's Gaussians
            // are as large as the training pixels made them, at any size (the file's reader
            // refused a `mip` file without them).
            fwd.enable_filter3d(ctx, &file.filter_project_cameras(), file.config.filter3d_scale)?;
        }
        let pixels = width as usize * height as usize;
        let view_size = file.config.model_config(0.0, 0.0).view_size();
        let v = avatar.vertices();
        let inputs_len = CODE_LEN + 6 * view_size * view_size + (3 * v).max(MAX_FLAME_FRAME);
        Ok(Self {
            stack,
            fwd,
            inputs: Buffer::new(ctx, inputs_len, MemoryKind::Upload, "avatar frame inputs")?,
            vertices: Buffer::new(ctx, (3 * v).max(1), MemoryKind::DeviceLocal, "avatar vertices")?,
            flame_frame: Buffer::new(ctx, MAX_FLAME_FRAME, MemoryKind::DeviceLocal, "avatar FLAME frame")?,
            flame_scratch: Buffer::new(ctx, FlameDrive::SCRATCH, MemoryKind::DeviceLocal, "avatar FLAME scratch")?,
            background: Buffer::from_slice(ctx, &file.background, MemoryKind::DeviceLocal, "avatar background")?,
            zero_background: Buffer::from_slice(ctx, &[0.0; 3], MemoryKind::DeviceLocal, "avatar zero background")?,
            composite: Composite::new(ctx)?,
            outputs: CompositeOutputs::new(ctx, pixels)?,
            place: Place::new(ctx)?,
            placement: Placement::IDENTITY,
            host: HostIo::new(ctx, (width, height), "Renderer")?,
            intersections: Buffer::new(ctx, 1, MemoryKind::Readback, "avatar intersections readback")?,
            size: (width, height),
            view_size,
        })
    }

    /// Places the avatar in the world for the next frames (checked: [`Placement::check`]).
    pub fn set_placement(&mut self, placement: Placement) -> Result<()> {
        placement.check()?;
        self.placement = placement;
        Ok(())
    }

    /// The placement of the next frame.
    pub fn placement(&self) -> &Placement {
        &self.placement
    }

    /// The convention of the host depth the next frame is rendered behind, if any.
    pub fn occlusion(&self) -> Option<DepthConvention> {
        self.host.occlusion()
    }

    crate::targets::host_frame_methods!();

    /// Records one frame into `rec` (module docs); refused input records nothing.
    pub fn record(&mut self, rec: &mut Recorder, avatar: &Avatar, input: &FrameInput<'_>) -> Result<()> {
        let (codes, mesh) = self.tracked(avatar, input)?;
        self.record_frame(rec, avatar, codes, input.camera, mesh);
        Ok(())
    }

    /// Records one frame posed by FLAME parameters through `drive` (made for this `avatar`);
    /// refused input records nothing.
    pub fn record_driven(
        &mut self,
        rec: &mut Recorder,
        avatar: &Avatar,
        drive: &FlameDrive,
        input: &DrivenInput<'_>,
    ) -> Result<()> {
        let (expression, pose, mesh) = self.driven(avatar, drive, input)?;
        self.record_frame(rec, avatar, [&expression, &pose, input.emotion], input.camera, mesh);
        Ok(())
    }

    fn record_frame(&mut self, rec: &mut Recorder, avatar: &Avatar, codes: [&[f32]; 3], c: &Camera, mesh: Mesh<'_>) {
        self.record_gaussians(rec, avatar, codes, c, mesh);
        let camera = ProjectCamera::new(c.world_to_camera, c.fx, c.fy, c.cx, c.cy, c.width, c.height);
        self.fwd.record_splat_behind(rec, &self.zero_background, &camera, self.host.plane().as_ref());
        rec.scope("composite", |rec| {
            self.composite.record(rec, &self.fwd.b.frame.outputs, &self.background, &self.outputs)
        });
        rec.copy_buffer(self.fwd.b.frame.bins.intersections.range(0, 1), self.intersections.whole());
    }

    /// Records the frame's inputs, decoders, placement, lift and sample: the Gaussians land in
    /// [`Renderer::gaussians`]; nothing is splatted. Marks the renderer in flight.
    pub(crate) fn record_gaussians(
        &mut self,
        rec: &mut Recorder,
        avatar: &Avatar,
        codes: [&[f32]; 3],
        c: &Camera,
        mesh: Mesh<'_>,
    ) {
        let s = self.view_size;
        let (code_at, view_at, mesh_at) = (0, CODE_LEN, CODE_LEN + 6 * s * s);
        self.inputs.write(code_at, &frame_code(codes[0], codes[1], codes[2]));
        self.inputs.write(view_at, &plucker_map_placed(c, &self.placement, s));
        let mesh_floats = match &mesh {
            Mesh::Tracked(vertices) => {
                let flat: Vec<f32> = vertices.iter().flatten().copied().collect();
                self.inputs.write(mesh_at, &flat);
                flat.len()
            }
            Mesh::Flame(_, packed) => {
                self.inputs.write(mesh_at, packed);
                packed.len()
            }
        };
        let stack = &self.stack;
        rec.scope("inputs", |rec| {
            // Without the emotion code the stack's code is the `[ψ, θ]` prefix.
            let code = stack.tensor("code");
            rec.copy_buffer(self.inputs.range(code_at, code.len()), code.whole());
            rec.copy_buffer(self.inputs.range(view_at, 6 * s * s), stack.tensor("view").whole());
            let mesh_src = self.inputs.range(mesh_at, mesh_floats);
            match &mesh {
                Mesh::Tracked(_) if mesh_floats > 0 => rec.copy_buffer(mesh_src, self.vertices.whole()),
                Mesh::Tracked(_) => {}
                Mesh::Flame(drive, _) => {
                    rec.copy_buffer(mesh_src, self.flame_frame.range(0, mesh_floats));
                    rec.scope("flame", |rec| drive.record(rec, &self.flame_frame, &self.flame_scratch, &self.vertices));
                }
            }
        });
        rec.scope("decoders", |rec| stack.record_forward(rec));
        self.fwd.record_gaussians(rec, stack, &avatar.tables, &self.vertices);
        if !self.placement.is_identity() {
            let (b, m) = (&self.fwd.b, self.placement.matrix());
            rec.scope("place", |rec| self.place.record(rec, &b.means, &b.samples, self.fwd.n_gaussians, &m));
        }
        self.host.set_in_flight(true);
    }

    /// The forward pass's kernels and buffers: after a frame, its Gaussians (means `[3][N]`,
    /// the samples whose channels 0..6 are the covariances `[6][N]`, colours `[3][N]`,
    /// opacities `[N]`, all placed) and the splatting's planes.
    pub fn forward(&self) -> &Forward {
        &self.fwd
    }

    /// Checks a tracked frame for [`Renderer::record`] and gives its codes and mesh.
    pub(crate) fn tracked<'a>(&self, avatar: &Avatar, input: &FrameInput<'a>) -> Result<([&'a [f32]; 3], Mesh<'a>)> {
        self.host.ready()?;
        self.check(avatar, input)?;
        Ok(([input.expression, input.pose, input.emotion], Mesh::Tracked(input.vertices)))
    }

    /// Checks a FLAME-driven frame for [`Renderer::record_driven`] and gives its expression,
    /// pose code and packed frame.
    pub(crate) fn driven<'a>(
        &self,
        avatar: &Avatar,
        drive: &'a FlameDrive,
        input: &DrivenInput<'_>,
    ) -> Result<(Vec<f32>, Vec<f32>, Mesh<'a>)> {
        self.host.ready()?;
        if drive.vertices() != avatar.vertices() {
            return Err(AvatarError::Input(format!(
                "the FLAME drive poses {} vertices; the avatar's template has {}",
                drive.vertices(),
                avatar.vertices()
            )));
        }
        let packed = drive.pack(input.flame)?;
        let expression: Vec<f32> = input.flame.expr.iter().take(EXPRESSION_LEN).map(|&x| x as f32).collect();
        let pose = input.flame.pose_code();
        self.check_codes([&expression, &pose, input.emotion])?;
        self.check_camera(input.camera)?;
        Ok((expression, pose, Mesh::Flame(drive, packed)))
    }

    /// After the submission of a [`Renderer::record`] completed: grows the tile bins when that
    /// frame overflowed them. Returns whether the image is complete (`false`: record it again).
    pub fn finish(&mut self, ctx: &Context) -> Result<bool> {
        self.host.set_in_flight(false);
        let total = self.intersections.read()[0];
        Ok(!self.fwd.grow_if_needed(ctx, total)?)
    }
}

/// Tile intersections per Gaussian to start a `width × height` renderer with: the file's (sized
/// for its training images) times the ratio of this image's resolution to theirs when larger
/// (the square root of the area ratio). A Gaussian of radius `r` pixels covers about
/// `(r/8 + 1)²` tiles: constant while it is small, growing with the area once it is large; the
/// linear ratio sits between the two (measured: an avatar needing 1.55 per Gaussian at its
/// training size needs 2.4 at four times the resolution and 4.2 at eight, where this gives 6.2 and
/// 12.4), without allocating the area ratio's sixty-four-fold bins. A frame past it still grows
/// the bins (record it again).
pub(crate) fn intersections_for_size(file: &AvatarFile, width: u32, height: u32) -> f32 {
    let per_gaussian = file.config.intersections_per_gaussian;
    let Some((w, h)) = file.training_size().filter(|&(w, h)| w > 0 && h > 0) else { return per_gaussian };
    let ratio = ((f64::from(width) * f64::from(height)) / (f64::from(w) * f64::from(h))).sqrt();
    (f64::from(per_gaussian) * ratio.max(1.0)) as f32
}

/// The runtime's splatting: RGB with the depth plane (the composite's expected depth), able to
/// render behind a host's depth.
pub(crate) fn runtime_splatter(ctx: &Context) -> engine::Result<Splatter> {
    Splatter::with_rasterize(ctx, Rasterize::new(ctx, RasterFormat::RGB_DEPTH)?.with_occlusion(ctx)?)
}
