//! `texavatars`: train and render TexAvatars head avatars on the engine.
//!
//! The model ([`model`]: configuration, texel tables, resident data, parameters) and the
//! training loop ([`train`]: one fused command buffer per iteration, `texavatars train`); the
//! self-check; and the dataset tooling: the format ([`dataset`]), the built-in synthetic head
//! ([`synth`]), the CPU reference renderer ([`render_ref`]), contact sheets, FLAME and the
//! NeRSemble importer, the kernel runner, the checkpoint format ([`checkpoint`]) and the 3DGS
//! PLY export ([`export`]).

pub use avatar::camera;
pub mod checkpoint;
pub mod contact_sheet;
pub mod dataset;
pub mod demo;
pub mod drive;
pub mod export;
/// The CPU FLAME model, from the data crate (kept at this path for the trainer's callers).
pub use data::flame;
pub mod import;
pub mod kernel_runner;
pub mod model;
pub mod npz;
mod parallel;
pub mod play;
pub mod render_ref;
pub mod selfcheck;
pub mod synth;
pub mod train;

pub use avatar::write_atomic;
