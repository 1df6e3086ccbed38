//! The engine's error type: what a caller cannot anticipate (no device, missing feature, device
//! lost, out of memory, a shader that does not match its declaration). Caller bugs — a count larger
//! than the buffer it was sized for, unbalanced timestamp scopes — panic with a message instead.

use ash::vk;

/// Result alias used across the engine.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything the engine reports as a recoverable error.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The Vulkan loader library could not be opened.
    #[error(
        "the Vulkan loader could not be loaded ({0}); install it (Debian/Ubuntu: \
         `apt-get install libvulkan1 mesa-vulkan-drivers`)"
    )]
    Loader(String),
    /// A Vulkan call failed; `what` names the call and its object.
    #[error("{what} failed: {result}")]
    Vk {
        /// The failing operation, e.g. `vkCreateBuffer(\"scan block sums\")`.
        what: String,
        /// The result code Vulkan returned.
        result: vk::Result,
    },
    /// No physical device is usable, or the requested one is absent.
    #[error("no usable Vulkan device: {0}")]
    NoDevice(String),
    /// The chosen device lacks something the engine needs.
    #[error("Vulkan device \"{device}\" lacks a required feature: {feature}")]
    MissingFeature {
        /// The device's name.
        device: String,
        /// What is missing, in words a user can search for.
        feature: String,
    },
    /// Validation was requested but the Khronos layer is not installed.
    #[error(
        "validation was requested but VK_LAYER_KHRONOS_validation is not installed \
         (Debian/Ubuntu: `apt-get install vulkan-validationlayers`)"
    )]
    ValidationLayerMissing,
    /// A kernel's SPIR-V is corrupt or does not match its Rust declaration.
    #[error("kernel \"{kernel}\": {problem}")]
    Kernel {
        /// The kernel's declared name.
        kernel: String,
        /// The mismatch or corruption, naming the binding or push-constant member.
        problem: String,
    },
    /// A size exceeds what this device (or a 32-bit index) supports.
    #[error("{0}")]
    Limit(String),
    /// Memory allocation failed.
    #[error("allocating {size} bytes for \"{name}\" failed: {reason}")]
    Allocation {
        /// The buffer's debug name.
        name: String,
        /// The requested size in bytes.
        size: u64,
        /// The allocator's message.
        reason: String,
    },
    /// A data file (e.g. network weights) is missing, corrupt or not the expected one.
    #[error("{path}: {problem}")]
    BadFile {
        /// The file.
        path: String,
        /// What is wrong, and what to do about it.
        problem: String,
    },
    /// Caller data a kernel cannot take (e.g. a table of the wrong length), found before
    /// anything was recorded or uploaded.
    #[error("{what}: {problem}")]
    Input {
        /// The argument concerned.
        what: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The engine cannot present to the window it was given: the loader lacks the window
    /// system's surface extension, no queue family of a usable device both computes and
    /// presents to the surface, the device lacks `VK_KHR_swapchain`, or the surface offers no
    /// format and usage the engine can write.
    #[error("cannot present to the window: {0}")]
    Present(String),
}

impl Error {
    pub(crate) fn vk(what: impl Into<String>, result: vk::Result) -> Self {
        Error::Vk { what: what.into(), result }
    }

    /// True when the caller's data is at fault (a file the engine reads, a table of the wrong
    /// length, an unknown setting), not the device or its driver: fixing the input helps,
    /// another device would not.
    pub fn is_caller_input(&self) -> bool {
        matches!(self, Error::Input { .. } | Error::BadFile { .. })
    }

    /// True when the device was lost: nothing on it can be trusted any more.
    pub fn is_device_lost(&self) -> bool {
        matches!(self, Error::Vk { result: vk::Result::ERROR_DEVICE_LOST, .. })
    }
}

/// Attaches a description of the failing call to a raw `vk::Result`.
pub(crate) trait VkContext<T> {
    fn vk_context(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T> VkContext<T> for std::result::Result<T, vk::Result> {
    fn vk_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|result| Error::vk(what(), result))
    }
}
