//! `texavatars-engine`: a small, explicit Vulkan compute engine on raw `ash`.
//!
//! - [`Context`] owns or borrows (from a host engine) the instance, device and queue, checks the
//!   features the kernels need, and collects validation messages and GPU profiles.
//! - [`Buffer`] is RAII over a `VkBuffer` and its gpu-allocator memory; destruction of a buffer
//!   an in-flight submission uses is deferred until its fence signals.
//! - [`Kernel`] is a compute pipeline from embedded SPIR-V whose bindings and push constants are
//!   declared once in Rust and checked against the SPIR-V.
//! - [`Recorder`] records dispatches with the barriers they need, labelled timestamp scopes,
//!   staged uploads and readbacks; [`Context::submit`] submits it with one fence.
//! - [`kernels`] holds the kernel families; each only records into a caller's recorder and
//!   takes caller-sized scratch.
//! - `present` (cargo feature `present`, off by default): a `Context::for_window` context and
//!   a `Presenter` show the compute render in a window; without the feature the engine builds
//!   none of the window-system crates, for hosts that embed it headless.
//!
//! `unsafe` lives in this crate's Vulkan layer (`context`, `buffer`, `kernel`, `recorder`, `vk`, `present`);
//! kernel families are safe code on top of it.

pub mod buffer;
pub mod context;
pub mod error;
pub mod fault;
mod host_vulkan;
pub mod kernel;
pub mod kernels;
mod pipelines;
#[cfg(feature = "present")]
pub mod present;
pub mod profile;
pub mod recorder;
pub mod reflect;
pub mod rng;
pub mod vk;
mod window;

pub use ash;
pub use buffer::{Buffer, BufferRange, MemoryKind, RawBuffer, TexelFormat};
pub use context::{Context, ContextOptions, HostHandleProblem, HostVulkan, ValidationLog};
pub use error::{Error, Result};
pub use fault::{FaultPlan, FAULT_ENV, FENCE_TIMEOUT_ENV};
pub use kernel::{Access, BindingDecl, Kernel, KernelDecl, PushConstants};
#[cfg(feature = "present")]
pub use present::{PresentFrame, PresentTarget, Presenter, PresenterOptions, Screenshot};
pub use profile::{LabelStats, Profiler, TimedScope};
pub use recorder::{bind, bind_texels, texels_fit, Bind, HostBuffer, HostImage, HostRecording, Readback, Recorder};
pub use rng::SplitMix64;
pub use vk::device::Capabilities;
pub use vk::device_profile::{DeviceProfile, LoadPath, DEVICE_PROFILE_ENV};
pub use vk::instance::{ValidationMessage, MESSENGER_SEVERITIES, MESSENGER_TYPES};
pub use vk::submit::Submission;
