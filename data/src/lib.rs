//! TexAvatars data that needs no GPU: today the FLAME head model (model files, float64 linear
//! blend skinning, and the float32 rig tables the engine's GPU skinning kernel consumes).
//!
//! This crate has no Vulkan dependency, so tools that only read or write data (importers,
//! converters, the CPU references of tests) build without a driver.

pub mod flame;
