//! `texavatars`: train and render TexAvatars head avatars on the engine.
//!
//! The model ([`model`]: configuration, texel tables, resident data, parameters) and the
//! training loop ([`train`]: one fused command buffer per iteration, `texavatars train`); the
//! self-check; contact sheets, the kernel runner, the checkpoint format ([`checkpoint`]), the
//! 3DGS PLY export ([`export`]) and driving ([`drive`], [`play`]). The data side — the format
//! ([`dataset`]), the built-in synthetic head ([`synth`]), the CPU reference renderer
//! ([`render_ref`]), FLAME and the importers — lives in the `texavatars-data` crate (no Vulkan)
//! and is re-exported here under its old paths.

pub mod ablate;
pub use avatar::camera;
pub mod checkpoint;
pub mod contact_sheet;
pub use data::dataset;
pub mod drive;
pub mod error;
pub mod export;
pub use data::flame;
pub use data::import;
pub mod model;
pub use data::npz;
use data::parallel;
pub mod play;
pub mod progress;
pub use data::render_ref;
pub use data::synth;
pub mod run;
pub mod train;

pub use avatar::write_atomic;
pub use error::{Error, Result};
