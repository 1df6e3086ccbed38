//! A debug messenger of our own on wgpu's Vulkan instance: every warning and error the
//! validation layer reports about wgpu's work or the engine's (they share the device) is kept,
//! with the same filter as the engine's own messenger (`engine::MESSENGER_SEVERITIES`: warning and
//! error; `engine::MESSENGER_TYPES`: general, validation and performance) and its callback
//! (`engine::vk::instance::gather_messages`).
//!
//! wgpu has a messenger too, but it forwards to the `log` crate, only asks the layer for errors
//! unless a logger at `Warn` is installed before the instance exists, and drops a few message ids
//! it considers false positives; this one sees everything the layer says after it is created.

use std::ffi::c_void;
use std::sync::{Arc, Mutex};

use ash::vk;
use engine::ValidationMessage;

type Sink = Mutex<Vec<ValidationMessage>>;

/// The messenger and what it gathered. Destroyed (before the instance) when dropped.
pub(crate) struct Capture {
    loader: ash::ext::debug_utils::Instance,
    messenger: vk::DebugUtilsMessengerEXT,
    sink: Arc<Sink>,
}

impl std::fmt::Debug for Capture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Capture").field("messenger", &self.messenger).finish_non_exhaustive()
    }
}

impl Capture {
    /// A messenger on `instance`, which must have `VK_EXT_debug_utils` enabled.
    ///
    /// # Safety
    /// `entry` and `instance` must be the loader and a live instance it created; the capture must
    /// be dropped before the instance is destroyed.
    pub(crate) unsafe fn new(entry: &ash::Entry, instance: &ash::Instance) -> Result<Self, vk::Result> {
        let loader = ash::ext::debug_utils::Instance::new(entry, instance);
        let sink: Arc<Sink> = Arc::default();
        let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(engine::MESSENGER_SEVERITIES)
            .message_type(engine::MESSENGER_TYPES)
            .pfn_user_callback(Some(engine::vk::instance::gather_messages::<false>))
            .user_data(Arc::as_ptr(&sink) as *mut c_void);
        // SAFETY: the caller vouches for the instance; `user_data` points at the sink, which this
        // struct keeps alive until the messenger is destroyed in `drop`.
        let messenger = unsafe { loader.create_debug_utils_messenger(&info, None) }?;
        Ok(Self { loader, messenger, sink })
    }

    /// Drains the messages gathered so far.
    pub(crate) fn take(&self) -> Vec<ValidationMessage> {
        std::mem::take(&mut *self.sink.lock().unwrap_or_else(|e| e.into_inner()))
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        // SAFETY: the messenger was created on this instance, which `Capture::new`'s caller keeps
        // alive until after this drop; no callback runs once it is destroyed.
        unsafe { self.loader.destroy_debug_utils_messenger(self.messenger, None) };
    }
}
