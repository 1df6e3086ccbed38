//! The engine's Vulkan plumbing: instance and messenger, device choice and capability checks, the
//! device profile the kernel families' per-device choices come from,
//! per-recording frames, hazard tracking for barriers, and in-flight submissions.

pub mod device;
pub mod device_profile;
pub(crate) mod frame;
pub(crate) mod hazard;
pub mod instance;
pub(crate) mod submit;
