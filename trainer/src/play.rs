//! `texavatars play`: an avatar file driven by a sequence, rendered to PNGs by the forward-only
//! runtime ([`avatar::Renderer`]) — no checkpoint, trainer or training data.
//!
//! - The avatar: a file written by `texavatars export --avatar`.
//! - The driving sequence: a dataset v1 directory (its images are not decoded beyond validation
//!   and not used; its template must have the avatar's vertex count and faces), or a
//!   FLAME-parameter sequence file (`.npz`, [`crate::import::read_flame_sequence`]; timesteps
//!   `0..T`). With a FLAME model file (`flame`), an avatar that carries its FLAME identity is
//!   posed by the driver's FLAME parameters in its own shape, skinned on the GPU
//!   ([`avatar::Renderer::record_driven`]); a dataset without them drives by its tracked meshes
//!   and codes ([`crate::drive`]; [`PlaySummary::mode`] says which ran).
//! - Cameras: ids of the avatar's training cameras (default: the first), at the training
//!   resolution; each distinct image size gets one renderer.
//! - Timesteps: as `render --frames` reads them (default: every frame of the sequence).
//!
//! Output: `OUT/t{timestep:04}_{camera}.png`, 8-bit RGB, frame-major, each written atomically.
//! Everything asked for is checked before the first file is written.

use std::path::{Path, PathBuf};
use std::time::Instant;

use avatar::{Avatar, DrivenInput, FlameDrive, FrameInput, Renderer};
use engine::Context;

use crate::camera::Camera;
use crate::dataset::{encode_png, load_with, Dataset, Frame, LoadOptions};
use crate::drive::{mode_for, DriveMode};
use crate::flame::{FlameFile, FlameFrame};
use crate::model::views::rgb8_from_planar;
use crate::progress::Progress;
use crate::train::render::{file_name, parse_timesteps, resolve_frames};

/// What to play.
#[derive(Debug, Clone)]
pub struct PlayOptions {
    /// The avatar file.
    pub avatar: PathBuf,
    /// The driving sequence (a dataset v1 directory or a FLAME-parameter `.npz`).
    pub drive: PathBuf,
    /// A FLAME model file: pose the avatar by the driver's FLAME parameters.
    pub flame: Option<PathBuf>,
    /// Timesteps of the sequence (`render --frames` syntax; default: all).
    pub frames: Option<String>,
    /// Training-camera ids of the avatar (empty: the first).
    pub cameras: Vec<String>,
    /// The output directory.
    pub out: PathBuf,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct PlaySummary {
    /// PNGs written.
    pub images: usize,
    /// Frames of the sequence played.
    pub frames: usize,
    /// Camera ids used.
    pub cameras: Vec<String>,
    /// Seconds in the renderer (GPU work and readback), and in the whole loop.
    pub render_seconds: f64,
    /// See `render_seconds`.
    pub seconds: f64,
    /// GPU memory the avatar and its renderers hold, bytes.
    pub gpu_bytes: u64,
    /// How the sequence posed the avatar.
    pub mode: DriveMode,
}

/// The driving frames, as meshes or as FLAME parameters.
#[derive(Debug)]
pub enum Sequence {
    /// A dataset's tracked meshes and codes.
    Meshes(Box<Dataset>),
    /// FLAME parameters posing the avatar through `drive`: `(timestep, frame, emotion code)`.
    Flame {
        /// The GPU skinning of the avatar's own shape.
        drive: Box<FlameDrive>,
        /// The frames, in order.
        frames: Vec<(u32, FlameFrame, Vec<f32>)>,
    },
}

impl Sequence {
    /// Frames in the sequence.
    pub fn len(&self) -> usize {
        match self {
            Sequence::Meshes(d) => d.frames.len(),
            Sequence::Flame { frames, .. } => frames.len(),
        }
    }

    /// True when the sequence has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The timestep of frame `f`.
    pub fn timestep(&self, f: usize) -> u32 {
        match self {
            Sequence::Meshes(d) => d.frames[f].timestep,
            Sequence::Flame { frames, .. } => frames[f].0,
        }
    }
}

/// Plays (module docs), reporting one step per image.
pub fn play(ctx: &Context, opts: &PlayOptions, progress: &mut dyn Progress) -> crate::Result<PlaySummary> {
    let ranges = opts.frames.as_deref().map(parse_timesteps).transpose()?;
    let before = ctx.allocated_bytes();
    let avatar = Avatar::load(ctx, &opts.avatar)?;
    let (sequence, mode) = driving_sequence(ctx, &avatar, &opts.drive, opts.flame.as_deref())?;
    let frames: Vec<usize> = match (&sequence, &ranges) {
        (Sequence::Meshes(driver), Some(r)) => resolve_frames(driver, r)?,
        (Sequence::Meshes(driver), None) => (0..driver.frames.len()).collect(),
        (Sequence::Flame { frames, .. }, Some(r)) => sequence_frames(frames.len(), r, &opts.drive)?,
        (Sequence::Flame { frames, .. }, None) => (0..frames.len()).collect(),
    };
    if frames.is_empty() {
        return Err(crate::Error::Input(format!("the driving sequence {} has no frames", opts.drive.display())));
    }
    let known = || avatar.file().cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ");
    let ids: Vec<String> = match &opts.cameras[..] {
        [] => vec![avatar.file().cameras.first().ok_or("the avatar file has no cameras; name one")?.id.clone()],
        ids => ids.to_vec(),
    };
    let mut cameras = Vec::new();
    for id in &ids {
        let camera = avatar
            .file()
            .training_camera(id)
            .ok_or_else(|| format!("the avatar has no camera {id:?} (its cameras: {})", known()))?;
        cameras.push(camera);
    }
    let mut renderers: Vec<Renderer> = Vec::new();
    for c in &cameras {
        if !renderers.iter().any(|r| r.size() == (c.width, c.height)) {
            renderers.push(Renderer::new(ctx, &avatar, c.width, c.height)?);
        }
    }
    let gpu_bytes = ctx.allocated_bytes().saturating_sub(before);
    let total = (frames.len() * cameras.len()) as u64;
    progress.start(total);
    progress.stage("images");
    let (t0, mut render_seconds) = (Instant::now(), 0.0);
    for &f in &frames {
        let timestep = sequence.timestep(f);
        for camera in &cameras {
            let renderer =
                renderers.iter_mut().find(|r| r.size() == (camera.width, camera.height)).expect("made above");
            let t = Instant::now();
            let image = match &sequence {
                Sequence::Meshes(driver) => renderer.render(ctx, &avatar, &frame_input(&driver.frames[f], camera)),
                Sequence::Flame { drive, frames } => {
                    let (_, flame, emotion) = &frames[f];
                    let input = DrivenInput { flame, emotion, camera };
                    renderer.render_driven(ctx, &avatar, drive, &input)
                }
            }
            .map_err(|e| crate::Error::from(e).at(format!("timestep {timestep} of {}", opts.drive.display())))?;
            render_seconds += t.elapsed().as_secs_f64();
            let (w, h) = (camera.width, camera.height);
            let png = encode_png(&rgb8_from_planar(&image, w as usize, h as usize), w, h)?;
            let path = opts.out.join(file_name(timestep, &camera.id));
            crate::write_atomic(&path, &png).map_err(|e| crate::Error::io(&path, e))?;
            progress.advance(1);
        }
    }
    Ok(PlaySummary {
        images: total as usize,
        frames: frames.len(),
        cameras: ids,
        render_seconds,
        seconds: t0.elapsed().as_secs_f64(),
        gpu_bytes,
        mode,
    })
}

/// The runtime's input for dataset frame `fr` (its tracked mesh and codes) seen by `camera`.
pub fn frame_input<'a>(fr: &'a Frame, camera: &'a Camera) -> FrameInput<'a> {
    FrameInput { vertices: &fr.vertices, expression: &fr.expression, pose: &fr.pose, emotion: &fr.emotion, camera }
}

/// The GPU skinning of `avatar`'s FLAME identity with the FLAME model file `flame`.
pub fn flame_drive(ctx: &Context, avatar: &Avatar, flame: &Path) -> crate::Result<Box<FlameDrive>> {
    let file = FlameFile::load(flame)?;
    Ok(Box::new(FlameDrive::new(ctx, avatar, &file)?))
}

/// The sequence at `path` (a dataset directory or a FLAME `.npz`) and the mode it poses
/// `avatar` in, through the FLAME model file `flame` when given (module docs).
pub fn driving_sequence(
    ctx: &Context,
    avatar: &Avatar,
    path: &Path,
    flame: Option<&Path>,
) -> crate::Result<(Sequence, DriveMode)> {
    let drive = |flame: &Path| flame_drive(ctx, avatar, flame);
    if path.is_file() {
        let flame = flame.ok_or_else(|| {
            format!(
                "{}: a FLAME-parameter sequence drives through a FLAME model file: pass --flame MODEL",
                path.display()
            )
        })?;
        let drive = drive(flame)?;
        let seq = crate::import::read_flame_sequence(path, drive.expression_components())?;
        let frames = seq.into_iter().enumerate().map(|(t, f)| (t as u32, f, Vec::new())).collect();
        return Ok((Sequence::Flame { drive, frames }, DriveMode::FlameTransfer));
    }
    let driver = load_with(path, &LoadOptions { keep_images: false, threads: 0 })?;
    let t = &avatar.file().template;
    if driver.template.positions.len() != t.positions.len() || driver.template.faces != t.faces {
        return Err(crate::Error::Input(format!(
            "the driving sequence {} has {} vertices and {} faces; the avatar's template has {} and {} (or other faces): it drives avatars of its own topology only",
            path.display(),
            driver.template.positions.len(),
            driver.template.faces.len(),
            t.positions.len(),
            t.faces.len()
        )));
    }
    let mode = mode_for(avatar.file().flame.as_ref(), &driver, flame);
    let (DriveMode::FlameTransfer, Some(flame)) = (&mode, flame) else {
        return Ok((Sequence::Meshes(Box::new(driver)), mode));
    };
    let drive = drive(flame)?;
    let frames = driver
        .frames
        .iter()
        .map(|fr| {
            let flame = fr.flame_frame().expect("a dataset with a flame block has every translation");
            (fr.timestep, flame, fr.emotion.clone())
        })
        .collect();
    Ok((Sequence::Flame { drive, frames }, mode))
}

/// Indices `0..count` of a FLAME sequence named by timestep ranges (each timestep once).
fn sequence_frames(count: usize, ranges: &[(u32, u32)], path: &Path) -> crate::Result<Vec<usize>> {
    let mut out: Vec<usize> = Vec::new();
    for &(a, b) in ranges {
        for t in a..=b {
            if t as usize >= count {
                return Err(crate::Error::Input(format!(
                    "the FLAME sequence {} has timesteps 0..{count}, not {t}",
                    path.display()
                )));
            }
            if !out.contains(&(t as usize)) {
                out.push(t as usize);
            }
        }
    }
    Ok(out)
}
