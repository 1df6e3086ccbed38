//! Playback: an avatar file driven by a sequence, rendered to PNGs by the forward-only runtime
//! ([`crate::Renderer`]) — no checkpoint, trainer or training data (`texavatars play`); and the
//! driving sequences the viewer and the trainer's reenactment share.
//!
//! - The avatar: a file written by `texavatars export --avatar`.
//! - The driving sequence ([`sequence`]): a dataset v1 directory (its images are not decoded
//!   beyond validation and not used; its template must have the avatar's vertex count and
//!   faces), or a FLAME-parameter sequence file (`.npz`; timesteps `0..T`). With a FLAME model
//!   file (`flame`), an avatar that carries its FLAME identity is posed by the driver's FLAME
//!   parameters in its own shape, skinned on the GPU ([`crate::Renderer::record_driven`]); a
//!   dataset without them drives by its tracked meshes and codes ([`drive`];
//!   [`PlaySummary::mode`] says which ran).
//! - Cameras: ids of the avatar's training cameras (default: the first), at the training
//!   resolution; each distinct image size gets one renderer.
//! - Timesteps: as `render --frames` reads them ([`timesteps`]; default: every frame of the
//!   sequence).
//!
//! Output: `OUT/t{timestep:04}_{camera}.png`, 8-bit RGB, frame-major, each written atomically.
//! Everything asked for is checked before the first file is written.

pub mod drive;
pub mod error;
pub mod sequence;
pub mod timesteps;

use std::path::PathBuf;
use std::time::Instant;

use data::dataset::{encode_png, rgb8_from_planar};
use engine::Context;

pub use drive::DriveMode;
pub use error::{PlayError, Result};
use sequence::sequence_frames;
pub use sequence::{driving_sequence, flame_drive, frame_input, Sequence};
pub use timesteps::{file_name, parse_timesteps, resolve_frames};

use crate::progress::Progress;
use crate::{Avatar, DrivenInput, Renderer};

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

/// Plays (module docs), reporting one step per image.
pub fn play(ctx: &Context, opts: &PlayOptions, progress: &mut dyn Progress) -> Result<PlaySummary> {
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
        return Err(PlayError::NoFrames(opts.drive.clone()));
    }
    let ids: Vec<String> = match &opts.cameras[..] {
        [] => vec![avatar.file().cameras.first().ok_or(PlayError::NoCameras)?.id.clone()],
        ids => ids.to_vec(),
    };
    let mut cameras = Vec::new();
    for id in &ids {
        let camera = avatar.file().training_camera(id).ok_or_else(|| PlayError::UnknownCamera {
            id: id.clone(),
            known: avatar.file().cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", "),
        })?;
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
            .map_err(|e| PlayError::at_frame(format!("timestep {timestep} of {}", opts.drive.display()), e))?;
            render_seconds += t.elapsed().as_secs_f64();
            let (w, h) = (camera.width, camera.height);
            let png = encode_png(&rgb8_from_planar(&image, w as usize, h as usize), w, h)?;
            let path = opts.out.join(file_name(timestep, &camera.id));
            crate::write_atomic(&path, &png).map_err(|source| PlayError::Io { path, source })?;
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
