//! `texavatars`: train and render TexAvatars head avatars on the engine.
//!
//! For now this crate holds the self-check (the README's main job until the trainer lands)
//! and the dataset tooling: the format ([`dataset`]), the built-in synthetic head
//! ([`synth`]), the CPU reference renderer ([`render_ref`]) and contact sheets.

pub mod camera;
pub mod contact_sheet;
pub mod dataset;
pub mod flame;
mod fsio;
pub mod kernel_runner;
pub mod model;
pub mod import;
pub mod npz;
pub mod render_ref;
pub mod selfcheck;
pub mod train;
pub mod synth;

pub use fsio::write_atomic;
