//! Per-run GPU-resident data, uploaded once before the first iteration: the deformed mesh of
//! every frame, the code `z = [ψ, θ, η]` of every frame, the Plücker map of every camera, the
//! target image of every training view, and the background colour. An iteration only binds
//! or copies from these; nothing is uploaded or allocated per iteration.
//!
//! - `vertices[f]`: `[V][3]` of frame `f` (dataset frame order).
//! - `codes`: `[frames][243]`; each part zero-padded (ψ to 100, θ to 15, η to 128) or
//!   truncated.
//! - `plucker[c]`: `[6][S][S]` of camera `c` (dataset camera order), `S` the model's view size.
//! - `targets`: training view `train_views[k] = (frame, camera)` at training resolution
//!   (all cameras share it) as interleaved RGB8 packed into u32 words — a quarter of the float
//!   size; the iteration unpacks the one it uses (`kernels::model::rgb8`). All resident when
//!   they fit [`TrainConfig::resident_targets_mib`], else streamed through a few host-visible
//!   slots ([`super::targets`]: the one exception to "uploaded once").
//!
//! Cross-reenactment ([`ResidentData::drive_with`]) swaps another dataset's meshes and codes in
//! for the frames, keeping the cameras; such data renders but has no training views.

use engine::kernels::model::rgb8::unpack_rgb8_cpu;
use engine::kernels::splat::ProjectCamera;
use engine::{Buffer, Context, MemoryKind};

use super::config::TrainConfig;
use super::targets::Targets;
use super::views::{image_rgb8, plucker_map, project_camera};
use crate::dataset::{Dataset, Frame, Template};

/// See the module docs.
#[derive(Debug)]
pub struct ResidentData {
    /// Training image `(width, height)`.
    pub size: (u32, u32),
    /// Cameras at training resolution.
    pub cameras: Vec<ProjectCamera>,
    /// Per camera `[6][S][S]`.
    pub plucker: Vec<Buffer<f32>>,
    /// Per frame `[V][3]`.
    pub vertices: Vec<Buffer<f32>>,
    /// `[frames][CODE_LEN]`.
    pub codes: Buffer<f32>,
    /// `(frame, camera)` of each training view.
    pub train_views: Vec<(usize, usize)>,
    /// The training views' targets, RGB8 packed into words.
    pub targets: Targets,
    /// `[3]`.
    pub background: Buffer<f32>,
}

pub use avatar::model::frame_code;

/// Per frame its mesh `[V][3]`, and all codes `[frames][CODE_LEN]` (one zero word when there
/// are no frames: buffers are never empty).
fn upload_frames(ctx: &Context, frames: &[Frame]) -> crate::Result<(Vec<Buffer<f32>>, Buffer<f32>)> {
    let vertices = frames
        .iter()
        .map(|f| {
            let flat: Vec<f32> = f.vertices.iter().flatten().copied().collect();
            Buffer::from_slice(ctx, &flat, MemoryKind::DeviceLocal, &format!("vertices t{}", f.timestep))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let codes: Vec<f32> = frames.iter().flat_map(|f| frame_code(&f.expression, &f.pose, &f.emotion)).collect();
    let codes = Buffer::from_slice(
        ctx,
        if codes.is_empty() { &[0.0] } else { &codes },
        MemoryKind::DeviceLocal,
        "frame codes",
    )?;
    Ok((vertices, codes))
}

impl ResidentData {
    /// The cameras of the training views, at training resolution, in dataset order: what the 3D
    /// filter's sampling rates are taken over (never a held-out camera).
    pub fn train_cameras(&self) -> Vec<ProjectCamera> {
        let mut used: Vec<usize> = self.train_views.iter().map(|&(_, c)| c).collect();
        used.sort_unstable();
        used.dedup();
        used.into_iter().map(|c| self.cameras[c]).collect()
    }

    /// Uploads everything for `ds` under `cfg`; errors name what does not fit (cameras of
    /// different sizes, a training view without its image).
    pub fn new(ctx: &Context, ds: &Dataset, cfg: &TrainConfig) -> crate::Result<Self> {
        let d = cfg.downscale;
        let cameras: Vec<ProjectCamera> = ds.cameras.iter().map(|c| project_camera(c, d)).collect();
        let size = cameras
            .first()
            .map(|c| (c.width, c.height))
            .ok_or_else(|| crate::Error::input("the dataset has no cameras"))?;
        if let Some(c) = ds.cameras.iter().zip(&cameras).find(|(_, p)| (p.width, p.height) != size) {
            return Err(crate::Error::Input(format!(
                "camera {} is {}×{}; the trainer needs one image size for all cameras ({}×{} at downscale {d})",
                c.0.id, c.0.width, c.0.height, size.0, size.1
            )));
        }
        if size.0 == 0 || size.1 == 0 {
            return Err(crate::Error::Input(format!("downscale {d} leaves no pixels")));
        }
        let s = cfg.model_config().view_size();
        let plucker = ds
            .cameras
            .iter()
            .map(|c| Buffer::from_slice(ctx, &plucker_map(c, s), MemoryKind::DeviceLocal, &format!("plucker {}", c.id)))
            .collect::<Result<Vec<_>, _>>()?;
        let (vertices, codes) = upload_frames(ctx, &ds.frames)?;
        let train_views = ds.views(&ds.splits.train);
        if train_views.is_empty() {
            return Err(crate::Error::input("the train split has no views"));
        }
        let targets = Targets::new(ctx, ds, cfg, &train_views, size)?;
        let background = Buffer::from_slice(ctx, &ds.background, MemoryKind::DeviceLocal, "background")?;
        Ok(Self { size, cameras, plucker, vertices, codes, train_views, targets, background })
    }

    /// Swaps in the frames of `other` (cross-reenactment): its meshes and codes become frames
    /// `0..other.frames.len()` of this data; cameras, Plücker maps and background stay.
    /// `template` is the avatar's: `other`'s must have as many vertices and the same faces, since
    /// the texel tables were built on the avatar's. The training views and targets are dropped
    /// (they index the avatar's frames): the data then renders only, it cannot train.
    pub fn drive_with(&mut self, ctx: &Context, template: &Template, other: &Dataset) -> crate::Result<()> {
        let (mine, theirs) = (template.positions.len(), other.template.positions.len());
        if mine != theirs {
            return Err(crate::Error::Input(format!(
                "the driving dataset {} has {theirs} template vertices; the avatar's template has {mine}",
                other.dir.display()
            )));
        }
        if other.template.faces != template.faces {
            return Err(crate::Error::Input(format!("the driving dataset {} has other faces than the avatar's template ({} vs {} triangles, or the same count in another order)", other.dir.display(), other.template.faces.len(), template.faces.len())));
        }
        (self.vertices, self.codes) = upload_frames(ctx, &other.frames)?;
        self.train_views.clear();
        self.targets = Targets::none();
        Ok(())
    }

    /// The interleaved RGB8 target of view `(frame, camera)` at downscale `d` (decoded from its
    /// file when `ds` was loaded without pixels).
    pub fn target_rgb8(ds: &Dataset, frame: usize, camera: usize, d: u32) -> crate::Result<Vec<u8>> {
        let (fr, cam) = (&ds.frames[frame], &ds.cameras[camera]);
        let img = fr
            .images
            .get(&cam.id)
            .ok_or_else(|| crate::Error::Input(format!("frame {} has no image for camera {}", fr.timestep, cam.id)))?;
        image_rgb8(&ds.dir, img, ds.background, d)
    }

    /// The same target as planar floats `[3][H][W]` (what the iteration unpacks it to).
    pub fn target_image(ds: &Dataset, frame: usize, camera: usize, d: u32) -> crate::Result<Vec<f32>> {
        Ok(unpack_rgb8_cpu(&Self::target_rgb8(ds, frame, camera, d)?))
    }
}
