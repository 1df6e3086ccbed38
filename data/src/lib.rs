//! TexAvatars data that needs no GPU: dataset format v1 (reader, writer, validation), the
//! built-in synthetic head, the CPU reference renderer, the importers (NeRSemble exports,
//! FLAME-parameter sequences), `.npz` files, and the FLAME head model (model files, float64
//! linear blend skinning, the float32 rig tables the engine's GPU skinning kernel consumes).
//!
//! This crate has no Vulkan dependency (Cargo enforces it: neither the engine nor the avatar
//! runtime is among its dependencies), so tools that only read, write or generate data —
//! importers, converters, the CPU references of tests — build and run without a driver.

pub mod camera;
pub mod dataset;
pub mod flame;
mod fsio;
pub mod import;
pub mod npz;
pub mod parallel;
pub mod render_ref;
pub mod synth;
pub mod template;

pub use fsio::write_atomic;
