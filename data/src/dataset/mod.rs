//! Dataset format version 1 (DESIGN §8): types, reader and writer.
//!
//! A dataset is a directory with `dataset.json` (see [`Manifest`]), a template OBJ that
//! fixes topology and per-corner UVs, one OBJ per frame with the tracked vertices in the
//! template's vertex order, and PNG images (RGB, or RGBA composited over `background`).
//!
//! * [`load`] validates everything (files, meshes, cameras, images, splits) before
//!   returning, and reports *all* problems at once as [`DatasetErrors`], each naming its file.
//! * [`write`] writes a whole [`Dataset`]; [`DatasetWriter`] writes one incrementally
//!   (template, then frames and images as they are produced, `dataset.json` last, so a
//!   half-written dataset is recognisably incomplete). Every file is written atomically.
//!
//! Optional FLAME parameters: a manifest `flame` block (the subject's shape and static offset)
//! and a `translation` per frame; the frames' `expression` and `pose` are then FLAME's, so
//! each frame can be re-posed on another identity (expression transfer).
//!
//! Conventions: cameras as in DESIGN §6 ([`Camera`]); after loading, `expression` has
//! [`EXPRESSION_DIM`] entries, `pose` [`POSE_DIM`], `emotion` [`EMOTION_DIM`] (zero-padded);
//! images are 8-bit RGB, row 0 at the top; vertex order is the template's.

mod error;
mod format;
mod load;
pub mod obj;
mod png;
mod write;

pub use crate::camera::Camera;
pub use crate::template::Template;
pub use error::{DatasetError, DatasetErrors};
pub use format::{FlameJson, FrameJson, Manifest, SplitJson, SplitsJson};
pub use load::{load, load_with, LoadOptions};
pub use png::{decode_png, encode_png, rgb8_from_planar, PngError};
pub use write::{image_path, manifest_of, mesh_path, write, DatasetWriter};

use std::collections::BTreeMap;
use std::path::PathBuf;

pub const FORMAT_VERSION: u32 = 1;
pub const MANIFEST: &str = "dataset.json";
pub const EXPRESSION_DIM: usize = 100;
pub const POSE_DIM: usize = 15;
pub const EMOTION_DIM: usize = 128;

/// An 8-bit RGB image as stored (after compositing alpha over the background).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameImage {
    /// Path relative to the dataset directory.
    pub path: String,
    pub width: u32,
    pub height: u32,
    /// Row-major RGB; empty when loaded with `keep_images: false`.
    pub rgb: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub timestep: u32,
    /// Mesh path relative to the dataset directory.
    pub mesh: String,
    pub vertices: Vec<[f32; 3]>,
    pub expression: Vec<f32>,
    pub pose: Vec<f32>,
    pub emotion: Vec<f32>,
    /// Images by camera id.
    pub images: BTreeMap<String, FrameImage>,
    /// FLAME's translation, present exactly when the dataset has a [`Dataset::flame`] identity.
    pub translation: Option<[f64; 3]>,
}

impl Frame {
    /// The frame's FLAME parameters, when the dataset carries them.
    pub fn flame_frame(&self) -> Option<crate::flame::FlameFrame> {
        Some(crate::flame::FlameFrame::from_codes(&self.expression, &self.pose, self.translation?))
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Split {
    pub timesteps: Vec<u32>,
    pub cameras: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Splits {
    pub train: Split,
    pub novel_view: Split,
    pub novel_expression: Split,
}

impl Splits {
    pub fn named(&self) -> [(&'static str, &Split); 3] {
        [("train", &self.train), ("novel_view", &self.novel_view), ("novel_expression", &self.novel_expression)]
    }
}

/// A timestep or camera id the dataset does not have; the message names the dataset and
/// what it has.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct NotFound(pub String);

impl From<NotFound> for String {
    fn from(e: NotFound) -> String {
        e.0
    }
}

/// A loaded, validated dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    pub dir: PathBuf,
    pub background: [f32; 3],
    /// Template path relative to `dir`.
    pub template_path: String,
    pub template: Template,
    pub cameras: Vec<Camera>,
    pub frames: Vec<Frame>,
    pub splits: Splits,
    /// The subject's FLAME identity when its meshes are FLAME fits (then every frame has a
    /// translation and its expression / pose codes are FLAME's).
    pub flame: Option<crate::flame::FlameIdentity>,
}

impl Dataset {
    pub fn camera(&self, id: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.id == id)
    }

    pub fn frame(&self, timestep: u32) -> Option<&Frame> {
        self.frames.iter().find(|f| f.timestep == timestep)
    }

    /// The index of the frame with `timestep`; the error names the dataset and its timesteps
    /// (`0..=4` when they are consecutive).
    pub fn frame_index(&self, timestep: u32) -> Result<usize, NotFound> {
        self.frames.iter().position(|f| f.timestep == timestep).ok_or_else(|| {
            let ts: Vec<u32> = self.frames.iter().map(|f| f.timestep).collect();
            NotFound(format!(
                "dataset {} has no frame with timestep {timestep} (its timesteps: {})",
                self.dir.display(),
                timestep_list(&ts)
            ))
        })
    }

    /// The index of camera `id`; the error names the dataset and its cameras.
    pub fn camera_index(&self, id: &str) -> Result<usize, NotFound> {
        self.cameras.iter().position(|c| c.id == id).ok_or_else(|| {
            NotFound(format!(
                "dataset {} has no camera {id:?} (its cameras: {})",
                self.dir.display(),
                self.cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ")
            ))
        })
    }

    /// The (frame index, camera index) pairs of a split, timestep-major.
    pub fn views(&self, split: &Split) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for t in &split.timesteps {
            let Some(fi) = self.frames.iter().position(|f| f.timestep == *t) else { continue };
            for id in &split.cameras {
                if let Some(ci) = self.cameras.iter().position(|c| &c.id == id) {
                    out.push((fi, ci));
                }
            }
        }
        out
    }
}

/// `a..=b` for consecutive timesteps, else the list.
fn timestep_list(ts: &[u32]) -> String {
    match ts {
        [] => "none".into(),
        [a] => a.to_string(),
        _ if ts.windows(2).all(|w| w[1] == w[0] + 1) => format!("{}..={}", ts[0], ts[ts.len() - 1]),
        _ => ts.iter().map(u32::to_string).collect::<Vec<_>>().join(", "),
    }
}
