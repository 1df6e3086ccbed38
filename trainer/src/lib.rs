//! `texavatars`: train and render TexAvatars head avatars on the engine.
//!
//! The model ([`model`]: configuration, texel tables, resident data, parameters) and the
//! training loop ([`train`]: one fused command buffer per iteration); a training job on a run
//! directory with its one resume policy ([`run`]: what `train`, `ablate` and `batch` run); the
//! paper's ablation study ([`ablate`]); the self-check; contact sheets, the kernel runner, the checkpoint format ([`checkpoint`]), the
//! 3DGS PLY export ([`export`]). The data side — the format ([`dataset`]), the built-in
//! synthetic head ([`synth`]), the CPU reference renderer ([`render_ref`]), FLAME and the
//! importers — lives in the `texavatars-data` crate (no Vulkan); playback and driving sequences
//! ([`play`], [`drive`]) and the [`progress`] reports live in the avatar runtime. Both are
//! re-exported here under their old paths.

pub mod ablate;
pub mod checkpoint;
pub mod contact_sheet;
pub mod error;
pub mod export;
pub mod model;
pub mod run;
pub mod train;

pub use avatar::play::drive;
pub use avatar::{camera, play, progress};
use data::parallel;
pub use data::{dataset, flame, import, npz, render_ref, synth};

pub use avatar::write_atomic;
pub use error::{Error, Result};
