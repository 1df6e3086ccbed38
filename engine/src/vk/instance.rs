//! Instance creation for headless contexts, and the debug-utils messenger that turns validation
//! messages into data a test can assert on.
//!
//! Validation messages of severity warning or error are collected (and echoed to stderr when
//! asked); `Context::take_validation_messages` drains them. Info and verbose messages are ignored.

use std::ffi::{c_void, CStr};
use std::sync::{Arc, Mutex};

use ash::vk;

use crate::error::{Error, Result, VkContext};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// The severities every messenger of ours asks the layer for (a host that captures messages on
/// its own instance uses the same, so both see the same messages).
pub const MESSENGER_SEVERITIES: vk::DebugUtilsMessageSeverityFlagsEXT = vk::DebugUtilsMessageSeverityFlagsEXT::from_raw(
    vk::DebugUtilsMessageSeverityFlagsEXT::WARNING.as_raw() | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR.as_raw(),
);
/// The message types every messenger of ours asks the layer for.
pub const MESSENGER_TYPES: vk::DebugUtilsMessageTypeFlagsEXT = vk::DebugUtilsMessageTypeFlagsEXT::from_raw(
    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL.as_raw()
        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION.as_raw()
        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE.as_raw(),
);

/// One message from the validation layer (or the driver through debug utils).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ValidationMessage {
    /// `ERROR` or `WARNING`.
    pub severity: String,
    /// `VALIDATION`, `PERFORMANCE` or `GENERAL`.
    pub kind: String,
    /// The message id name, e.g. `VUID-vkDestroyBuffer-buffer-00922`.
    pub id: String,
    /// The full text.
    pub text: String,
}

impl ValidationMessage {
    /// What a debug-utils callback was given, as a message; `None` for a null `data`. One decoding
    /// for the engine's messenger and a host's own (hosts/wgpu captures on wgpu's instance).
    ///
    /// # Safety
    /// `data` must be null or the callback-data pointer the layer passed, used during the call.
    pub unsafe fn from_callback(
        severity: vk::DebugUtilsMessageSeverityFlagsEXT,
        kinds: vk::DebugUtilsMessageTypeFlagsEXT,
        data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    ) -> Option<Self> {
        // SAFETY: null or valid for the call, as the caller guarantees.
        let data = unsafe { data.as_ref() }?;
        // SAFETY: the layer gives NUL-terminated strings or null.
        let text = unsafe { data.message_as_c_str() }.map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        // SAFETY: as above.
        let id =
            unsafe { data.message_id_name_as_c_str() }.map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let kind = if kinds.contains(vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION) {
            "VALIDATION"
        } else if kinds.contains(vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE) {
            "PERFORMANCE"
        } else {
            "GENERAL"
        };
        let severity =
            if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) { "ERROR" } else { "WARNING" };
        Some(ValidationMessage { severity: severity.into(), kind: kind.into(), id, text })
    }
}

impl std::fmt::Display for ValidationMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{} {}] {}: {}", self.severity, self.kind, self.id, self.text)
    }
}

pub(crate) type MessageSink = Arc<Mutex<Vec<ValidationMessage>>>;

/// What the validation layer should check beyond its core checks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct ValidationChoice {
    pub enabled: bool,
    pub synchronization: bool,
    pub gpu_assisted: bool,
}

pub(crate) struct CreatedInstance {
    pub instance: ash::Instance,
    pub debug_utils: bool,
}

/// Creates the instance; `required` extensions (a window system's surface extensions) must all be
/// offered by the loader, or the error names the missing ones.
pub(crate) fn create_instance(
    entry: &ash::Entry,
    validation: ValidationChoice,
    required: &[&CStr],
) -> Result<CreatedInstance> {
    // SAFETY: plain enumeration calls on a loaded entry.
    let layers = unsafe { entry.enumerate_instance_layer_properties() }
        .vk_context(|| "vkEnumerateInstanceLayerProperties".into())?;
    let has_layer = layers.iter().any(|l| l.layer_name_as_c_str().is_ok_and(|name| name == VALIDATION_LAYER));
    if validation.enabled && !has_layer {
        return Err(Error::ValidationLayerMissing);
    }
    // SAFETY: enumeration on a loaded entry.
    let extensions = unsafe { entry.enumerate_instance_extension_properties(None) }
        .vk_context(|| "vkEnumerateInstanceExtensionProperties".into())?;
    let has_ext = |name: &CStr| extensions.iter().any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == name));
    let debug_utils = has_ext(ash::ext::debug_utils::NAME);

    let missing: Vec<String> =
        required.iter().filter(|name| !has_ext(name)).map(|name| name.to_string_lossy().into_owned()).collect();
    if !missing.is_empty() {
        return Err(Error::Present(format!(
            "the Vulkan loader does not offer the instance extension(s) {} that presenting to this window system needs",
            missing.join(", ")
        )));
    }
    let mut enabled_extensions: Vec<*const std::ffi::c_char> = required.iter().map(|name| name.as_ptr()).collect();
    if debug_utils {
        enabled_extensions.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    let mut features = Vec::new();
    if validation.synchronization {
        features.push(vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION);
    }
    if validation.gpu_assisted {
        features.push(vk::ValidationFeatureEnableEXT::GPU_ASSISTED);
        features.push(vk::ValidationFeatureEnableEXT::GPU_ASSISTED_RESERVE_BINDING_SLOT);
    }
    let mut layer_names = Vec::new();
    if validation.enabled {
        layer_names.push(VALIDATION_LAYER.as_ptr());
        if !features.is_empty() {
            enabled_extensions.push(ash::ext::validation_features::NAME.as_ptr());
        }
    }
    let app = vk::ApplicationInfo::default()
        .application_name(c"texavatars")
        .engine_name(c"texavatars-engine")
        .api_version(vk::API_VERSION_1_2);
    let mut validation_features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&features);
    let mut info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layer_names)
        .enabled_extension_names(&enabled_extensions);
    if validation.enabled && !features.is_empty() {
        info = info.push_next(&mut validation_features);
    }
    // SAFETY: every pointer in `info` refers to locals that outlive the call.
    let instance = unsafe { entry.create_instance(&info, None) }.map_err(|result| match result {
        vk::Result::ERROR_INCOMPATIBLE_DRIVER => Error::NoDevice(
            "no Vulkan driver is installed (Debian/Ubuntu: `apt-get install mesa-vulkan-drivers` \
             gives the lavapipe CPU driver)"
                .into(),
        ),
        other => Error::vk("vkCreateInstance", other),
    })?;
    Ok(CreatedInstance { instance, debug_utils })
}

/// Owns a debug-utils messenger and the sink its callback writes to.
pub(crate) struct Messenger {
    loader: ash::ext::debug_utils::Instance,
    handle: vk::DebugUtilsMessengerEXT,
    user_data: *const Mutex<Vec<ValidationMessage>>,
}

// SAFETY: the raw pointer is an `Arc` leaked for the callback; the pointee is a `Mutex`, which is
// `Sync`, and it is freed only in `destroy`, after the messenger is gone.
unsafe impl Send for Messenger {}
// SAFETY: see `Send`; no method mutates through the pointer without the mutex.
unsafe impl Sync for Messenger {}

impl Messenger {
    pub(crate) fn new(entry: &ash::Entry, instance: &ash::Instance, sink: &MessageSink, echo: bool) -> Result<Self> {
        let loader = ash::ext::debug_utils::Instance::new(entry, instance);
        let user_data = Arc::into_raw(Arc::clone(sink));
        let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(MESSENGER_SEVERITIES)
            .message_type(MESSENGER_TYPES)
            .pfn_user_callback(Some(if echo { gather_messages::<true> } else { gather_messages::<false> }))
            .user_data(user_data as *mut c_void);
        // SAFETY: `info` is fully initialised; `user_data` stays valid until `destroy`.
        let handle = unsafe { loader.create_debug_utils_messenger(&info, None) };
        match handle {
            Ok(handle) => Ok(Self { loader, handle, user_data }),
            Err(result) => {
                // SAFETY: the messenger was not created, so nothing else holds this pointer.
                drop(unsafe { Arc::from_raw(user_data) });
                Err(Error::vk("vkCreateDebugUtilsMessengerEXT", result))
            }
        }
    }

    /// Destroys the messenger; must run before the instance is destroyed.
    pub(crate) fn destroy(&mut self) {
        if self.handle == vk::DebugUtilsMessengerEXT::null() {
            return;
        }
        // SAFETY: the messenger belongs to this instance and is destroyed once (handle nulled).
        unsafe { self.loader.destroy_debug_utils_messenger(self.handle, None) };
        self.handle = vk::DebugUtilsMessengerEXT::null();
        // SAFETY: the callback can no longer run, so this is the last user of the leaked Arc.
        drop(unsafe { Arc::from_raw(self.user_data) });
    }
}

/// A debug-utils callback that keeps each message ([`ValidationMessage::from_callback`]) in the
/// `Mutex<Vec<ValidationMessage>>` its `user_data` points at, echoed to stderr when `ECHO`: the
/// engine's messenger, and a host's own on its instance (hosts/wgpu, the C ABI tests' host), so
/// every messenger keeps the same messages alike. A null `user_data` keeps nothing.
///
/// # Safety
/// Called by the layer with a valid callback-data pointer, and the `user_data` given at creation:
/// null or such a mutex, alive while the messenger exists.
pub unsafe extern "system" fn gather_messages<const ECHO: bool>(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    kinds: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user_data: *mut c_void,
) -> vk::Bool32 {
    if user_data.is_null() {
        return vk::FALSE;
    }
    // SAFETY: the layer's pointer, valid for the call.
    let Some(message) = (unsafe { ValidationMessage::from_callback(severity, kinds, data) }) else {
        return vk::FALSE;
    };
    if ECHO {
        eprintln!("vulkan: {message}");
    }
    // SAFETY: `user_data` is the mutex the messenger's creator keeps alive while it exists.
    let sink = unsafe { &*(user_data as *const Mutex<Vec<ValidationMessage>>) };
    sink.lock().unwrap_or_else(|e| e.into_inner()).push(message);
    vk::FALSE
}
