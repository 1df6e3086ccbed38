//! Importers from other layouts into dataset v1 (DESIGN §8). They only write datasets;
//! nothing of the source layout leaks into the trainer.
//!
//! * [`nersemble`]: GaussianAvatars/VHAP NeRSemble exports (`transforms_*.json`,
//!   `flame_param/*.npz`, images) plus the user's FLAME model file.
//! * [`read_flame_sequence`]: a FLAME-parameter sequence (`.npz`, GaussianAvatars' tracked
//!   `flame_param.npz` layout) as the frames that drive an avatar (`play --drive`).
//!
//! Errors are [`ImportError`]s naming the file concerned (a transforms file, a parameter
//! file, an image, the model or template file) and what is wrong with it.

mod flame_params;
mod flame_sequence;
pub mod nersemble;
mod template_obj;
mod transforms;

pub use flame_params::{read_flame_params, VHAP_TEETH_VERTICES};
pub use flame_sequence::{parse_flame_sequence, read_flame_sequence};
pub use nersemble::{import_nersemble, ImportSummary, NersembleOptions};
pub use template_obj::parse_template_obj;
pub use transforms::{read_transforms, ExportFrame};

use std::path::PathBuf;

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{path}: {message}", path = .path.display())]
pub struct ImportError {
    pub path: PathBuf,
    pub message: String,
}

impl From<crate::npz::NpzError> for ImportError {
    fn from(e: crate::npz::NpzError) -> ImportError {
        let message = match e.entry {
            Some(k) => format!("array `{k}`: {}", e.message),
            None => e.message,
        };
        ImportError { path: e.path, message }
    }
}

impl From<crate::flame::FlameError> for ImportError {
    fn from(e: crate::flame::FlameError) -> ImportError {
        ImportError { path: e.path, message: e.message }
    }
}
