//! Why a driving sequence could not be read or played. Each variant names the request or file
//! that was wrong; [`PlayError::is_device`] tells a failed GPU from bad input.

use std::path::PathBuf;

use crate::AvatarError;

/// See the module docs.
#[derive(Debug, thiserror::Error)]
pub enum PlayError {
    /// A timestep range of `--frames` whose end comes before its start.
    #[error("--frames: the range {item:?} runs backwards (write {last}-{first})")]
    BackwardsRange {
        /// The item as written.
        item: String,
        /// Its start, larger than `last`.
        first: u32,
        /// Its end.
        last: u32,
    },
    /// An item of `--frames` that is neither a timestep nor a range.
    #[error("--frames: {0:?} is neither a timestep (3) nor a range (10-20); expected a comma list like 0,3,10-20")]
    BadTimesteps(String),
    /// A timestep or camera a dataset does not have.
    #[error(transparent)]
    NotFound(#[from] data::dataset::NotFound),
    /// A timestep past the end of a FLAME-parameter sequence.
    #[error("the FLAME sequence {} has timesteps 0..{count}, not {timestep}", path.display())]
    PastSequenceEnd {
        /// The sequence file.
        path: PathBuf,
        /// Its frames.
        count: usize,
        /// The timestep asked for.
        timestep: u32,
    },
    /// The timesteps asked for select no frame.
    #[error("the driving sequence {} has no frames", .0.display())]
    NoFrames(PathBuf),
    /// No camera was named and the avatar file has none.
    #[error("the avatar file has no cameras; name one")]
    NoCameras,
    /// A camera id the avatar file does not have.
    #[error("the avatar has no camera {id:?} (its cameras: {known})")]
    UnknownCamera {
        /// The id asked for.
        id: String,
        /// The avatar's camera ids, comma-separated.
        known: String,
    },
    /// A FLAME-parameter sequence given without a FLAME model file to pose it with.
    #[error("{}: a FLAME-parameter sequence drives through a FLAME model file: pass --flame MODEL", .0.display())]
    NeedsFlameModel(PathBuf),
    /// A driving dataset of another topology than the avatar's template.
    #[error(
        "the driving sequence {} has {vertices} vertices and {faces} faces; the avatar's template has {avatar_vertices} and {avatar_faces} (or other faces): it drives avatars of its own topology only",
        path.display()
    )]
    Topology {
        /// The driving dataset.
        path: PathBuf,
        /// Its template's vertex count.
        vertices: usize,
        /// Its template's face count.
        faces: usize,
        /// The avatar template's vertex count.
        avatar_vertices: usize,
        /// The avatar template's face count.
        avatar_faces: usize,
    },
    /// A frame of a dataset with FLAME parameters that has no FLAME translation.
    #[error("timestep {0}: no FLAME translation")]
    NoFlameTranslation(u32),
    /// The runtime refused one frame's input (`at`: which frame).
    #[error("{at}: {source}")]
    Frame {
        /// The frame: its timestep, and the sequence.
        at: String,
        /// What the runtime refused.
        source: AvatarError,
    },
    /// The avatar runtime: the avatar file, a renderer, the GPU skinning or the device.
    #[error(transparent)]
    Avatar(#[from] AvatarError),
    /// A driving dataset did not load (every problem found, each naming its file).
    #[error(transparent)]
    Dataset(#[from] data::dataset::DatasetErrors),
    /// A FLAME-parameter sequence file.
    #[error(transparent)]
    Import(#[from] data::import::ImportError),
    /// A FLAME model file.
    #[error(transparent)]
    Flame(#[from] data::flame::FlameError),
    /// A render that could not be encoded as PNG.
    #[error(transparent)]
    Png(#[from] data::dataset::PngError),
    /// Writing an output file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
}

impl PlayError {
    /// The runtime's refusal of the input of the frame `at`; a device failure keeps its own
    /// message, which names the device already.
    pub fn at_frame(at: impl std::fmt::Display, error: AvatarError) -> Self {
        match error {
            input @ AvatarError::Input(_) => PlayError::Frame { at: at.to_string(), source: input },
            other => PlayError::Avatar(other),
        }
    }

    /// Whether the GPU itself failed (device lost, out of memory, driver errors): worth a
    /// retry on another device, not a fix of the input (an engine error about the caller's data,
    /// [`engine::Error::is_caller_input`], is not).
    pub fn is_device(&self) -> bool {
        matches!(self, PlayError::Avatar(AvatarError::Gpu(e)) if !e.is_caller_input())
    }
}

/// Results of [`crate::play`].
pub type Result<T, E = PlayError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_frame_names_it_and_a_device_failure_keeps_its_own_message() {
        let refused = PlayError::at_frame("timestep 3 of seq", AvatarError::Input("4 vertices, expected 5".into()));
        assert_eq!(refused.to_string(), "timestep 3 of seq: 4 vertices, expected 5");
        assert!(!refused.is_device());
        let lost = PlayError::at_frame("timestep 3 of seq", AvatarError::Gpu(engine::Error::NoDevice("lost".into())));
        assert!(matches!(lost, PlayError::Avatar(AvatarError::Gpu(_))) && lost.is_device(), "{lost:?}");
        assert!(!lost.to_string().contains("timestep 3"), "{lost}");
    }
}
