//! A driving sequence read for an avatar: a dataset v1 directory (its tracked meshes and codes;
//! its images are validated, not decoded) or a FLAME-parameter `.npz`
//! ([`data::import::read_flame_sequence`]; timesteps `0..T`), and the mode it poses the avatar
//! in ([`super::drive`]).
//!
//! A dataset must have the avatar's topology (vertex count and faces). A FLAME `.npz` needs a
//! FLAME model file; with one, a dataset that carries FLAME parameters drives by them too, in
//! the avatar's own shape, when the avatar carries its FLAME identity.

use std::path::Path;

use data::camera::Camera;
use data::dataset::{load_with, Dataset, Frame, LoadOptions};
use data::flame::{FlameFile, FlameFrame};
use engine::Context;

use super::drive::{mode_for, DriveMode};
use super::error::{PlayError, Result};
use crate::{Avatar, FlameDrive, FrameInput};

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

/// The runtime's input for dataset frame `fr` (its tracked mesh and codes) seen by `camera`.
pub fn frame_input<'a>(fr: &'a Frame, camera: &'a Camera) -> FrameInput<'a> {
    FrameInput { vertices: &fr.vertices, expression: &fr.expression, pose: &fr.pose, emotion: &fr.emotion, camera }
}

/// The GPU skinning of `avatar`'s FLAME identity with the FLAME model file `flame`.
pub fn flame_drive(ctx: &Context, avatar: &Avatar, flame: &Path) -> Result<Box<FlameDrive>> {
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
) -> Result<(Sequence, DriveMode)> {
    let drive = |flame: &Path| flame_drive(ctx, avatar, flame);
    if path.is_file() {
        let flame = flame.ok_or_else(|| PlayError::NeedsFlameModel(path.to_path_buf()))?;
        let drive = drive(flame)?;
        let seq = data::import::read_flame_sequence(path, drive.expression_components())?;
        let frames = seq.into_iter().enumerate().map(|(t, f)| (t as u32, f, Vec::new())).collect();
        return Ok((Sequence::Flame { drive, frames }, DriveMode::FlameTransfer));
    }
    let driver = load_with(path, &LoadOptions { keep_images: false, threads: 0 })?;
    let t = &avatar.file().template;
    if driver.template.positions.len() != t.positions.len() || driver.template.faces != t.faces {
        return Err(PlayError::Topology {
            path: path.to_path_buf(),
            vertices: driver.template.positions.len(),
            faces: driver.template.faces.len(),
            avatar_vertices: t.positions.len(),
            avatar_faces: t.faces.len(),
        });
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
pub(super) fn sequence_frames(count: usize, ranges: &[(u32, u32)], path: &Path) -> Result<Vec<usize>> {
    let mut out: Vec<usize> = Vec::new();
    for &(a, b) in ranges {
        for t in a..=b {
            if t as usize >= count {
                return Err(PlayError::PastSequenceEnd { path: path.to_path_buf(), count, timestep: t });
            }
            if !out.contains(&(t as usize)) {
                out.push(t as usize);
            }
        }
    }
    Ok(out)
}
