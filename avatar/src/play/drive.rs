//! How a driving sequence poses an avatar: its tracked meshes, or FLAME transfer.
//!
//! FLAME transfer runs when a FLAME model file is given (`--flame`), the avatar carries its
//! subject's FLAME identity (its dataset had a `flame` block) and the driver carries FLAME
//! parameters (a dataset with a `flame` block, or a FLAME-parameter sequence file): the
//! driver's expression, jaw, neck, eyes, global rotation and translation, skinned on the GPU
//! in the avatar's own shape ([`FlameDrive`]). Otherwise a driving dataset's tracked meshes are
//! used as tracked — they carry the driver's head shape — and [`DriveMode`] says why transfer
//! did not run, so the commands can say which mode ran.

use std::fmt;
use std::path::Path;

use data::dataset::Dataset;
use data::flame::{FlameFile, FlameIdentity};
use engine::Context;

use super::error::{PlayError, Result};
use crate::template::Template;
use crate::FlameDrive;

/// Which way the frames pose the avatar.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DriveMode {
    /// The driver's tracked meshes; `reason`: why not FLAME transfer, when it was asked for.
    Meshes { reason: Option<String> },
    /// The driver's FLAME parameters on the avatar's own shape.
    FlameTransfer,
}

impl fmt::Display for DriveMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DriveMode::FlameTransfer => write!(
                f,
                "FLAME transfer (the driver's expression, jaw, neck, eyes, rotation and translation on the avatar's own shape)"
            ),
            DriveMode::Meshes { reason: None } => {
                write!(f, "tracked meshes (the driver's meshes as tracked, its head shape included)")
            }
            DriveMode::Meshes { reason: Some(r) } => write!(f, "tracked meshes, not FLAME transfer: {r}"),
        }
    }
}

/// The mode for an avatar with identity `avatar` driven by dataset `driver`, with the FLAME
/// model file `flame` when one was given.
pub fn mode_for(avatar: Option<&FlameIdentity>, driver: &Dataset, flame: Option<&Path>) -> DriveMode {
    let reason = if flame.is_none() {
        if avatar.is_some() && driver.flame.is_some() {
            Some("both sides carry FLAME parameters; pass --flame MODEL to transfer".to_string())
        } else {
            None
        }
    } else if avatar.is_none() {
        Some("the avatar's dataset has no FLAME identity (no `flame` block)".into())
    } else if driver.flame.is_none() {
        Some(format!("the driving dataset {} has no FLAME parameters (no `flame` block)", driver.dir.display()))
    } else {
        return DriveMode::FlameTransfer;
    };
    DriveMode::Meshes { reason }
}

/// Loads the FLAME model file and bakes the identity `id` on `template` into it on the GPU.
pub fn flame_drive(ctx: &Context, template: &Template, id: &FlameIdentity, flame: &Path) -> Result<FlameDrive> {
    let file = FlameFile::load(flame)?;
    Ok(FlameDrive::for_template(ctx, template, id, &file)?)
}

/// Replaces every frame's mesh of `driver` by its FLAME parameters skinned on the GPU in the
/// identity baked into `drive` (the meshes a trainer's renderer then takes).
pub fn transfer_meshes(ctx: &Context, drive: &FlameDrive, driver: &mut Dataset) -> Result<()> {
    let mut packed = Vec::with_capacity(driver.frames.len());
    for fr in &driver.frames {
        let frame = fr.flame_frame().ok_or(PlayError::NoFlameTranslation(fr.timestep))?;
        packed.push(drive.pack(&frame).map_err(|e| PlayError::at_frame(format!("timestep {}", fr.timestep), e))?);
    }
    // One submission for the whole sequence.
    for (fr, mesh) in driver.frames.iter_mut().zip(drive.skin_packed(ctx, &packed)?) {
        fr.vertices = mesh;
    }
    Ok(())
}
