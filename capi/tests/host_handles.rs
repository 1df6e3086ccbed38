//! `txav_context_create` on handles a Rust host makes itself with the validation layer on: a
//! Vulkan 1.0 host (whose device offers no 1.1 command) is refused with
//! `TXAV_INVALID_ARGUMENT` naming the field, not aborted by a stub the engine would call later;
//! a null handle among valid ones is refused naming its field; a Vulkan 1.1 host is accepted;
//! and the layer reports nothing, up to and including the host's vkDestroyDevice.

use std::ffi::{c_void, CStr};
use std::sync::Mutex;

use engine::ash::{self, vk, vk::Handle};
use texavatars_capi::{txav_context_create, txav_context_destroy, txav_last_error, TxavHostVulkan, TxavStatus};

static MESSAGES: Mutex<Vec<String>> = Mutex::new(Vec::new());

unsafe extern "system" fn gather(
    _severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid callback data for the duration of the call.
    let text = unsafe { data.as_ref().and_then(|d| d.message_as_c_str()) }
        .map_or_else(|| "(no message)".to_string(), |m| m.to_string_lossy().into_owned());
    MESSAGES.lock().unwrap_or_else(|e| e.into_inner()).push(text);
    vk::FALSE
}

/// A host's instance (apiVersion `api`, validation layer and a messenger), physical device
/// (`TEXAVATARS_DEVICE`'s) and device with one queue of its first compute family.
struct Host {
    entry: ash::Entry,
    instance: ash::Instance,
    messenger: (ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT),
    pd: vk::PhysicalDevice,
    device: ash::Device,
    family: u32,
}

impl Host {
    fn new(api: u32) -> Self {
        // SAFETY: the system loader; every call below follows its create-info's rules.
        unsafe {
            let entry = ash::Entry::load().expect("the Vulkan loader");
            let app = vk::ApplicationInfo::default().api_version(api);
            let layers = [c"VK_LAYER_KHRONOS_validation".as_ptr()];
            let extensions = [ash::ext::debug_utils::NAME.as_ptr()];
            let mut report = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::WARNING | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(gather));
            let info = vk::InstanceCreateInfo::default()
                .application_info(&app)
                .enabled_layer_names(&layers)
                .enabled_extension_names(&extensions)
                .push_next(&mut report);
            let instance = entry.create_instance(&info, None).expect("an instance with the validation layer");
            let utils = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let messenger = utils.create_debug_utils_messenger(&report, None).unwrap();
            let want = std::env::var("TEXAVATARS_DEVICE").unwrap_or_default();
            let pd = *instance
                .enumerate_physical_devices()
                .unwrap()
                .iter()
                .find(|&&pd| {
                    let props = instance.get_physical_device_properties(pd);
                    props.device_name_as_c_str().is_ok_and(|n| n.to_string_lossy().contains(&want))
                })
                .expect("the TEXAVATARS_DEVICE device");
            let family = instance
                .get_physical_device_queue_family_properties(pd)
                .iter()
                .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE) && f.timestamp_valid_bits > 0)
                .expect("a compute queue family with timestamps") as u32;
            let priority = [1.0];
            let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priority)];
            let device = instance.create_device(pd, &vk::DeviceCreateInfo::default().queue_create_infos(&queues), None);
            Self { entry, instance, messenger: (utils, messenger), pd, device: device.unwrap(), family }
        }
    }

    fn handles(&self) -> TxavHostVulkan {
        // SAFETY: queue 0 of `family` was created with the device.
        let queue = unsafe { self.device.get_device_queue(self.family, 0) };
        TxavHostVulkan {
            get_instance_proc_addr: self.entry.static_fn().get_instance_proc_addr as *const c_void,
            instance: self.instance.handle().as_raw() as *mut c_void,
            physical_device: self.pd.as_raw() as *mut c_void,
            device: self.device.handle().as_raw() as *mut c_void,
            queue_family_index: self.family,
            queue: queue.as_raw() as *mut c_void,
        }
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        // SAFETY: every context made on these handles was destroyed; children go first.
        unsafe {
            self.device.destroy_device(None);
            self.messenger.0.destroy_debug_utils_messenger(self.messenger.1, None);
            self.instance.destroy_instance(None);
        }
    }
}

/// `txav_context_create` on `host`: its status and message; the context made is destroyed.
fn create(host: &TxavHostVulkan) -> (TxavStatus, String) {
    let mut ctx = std::ptr::null_mut();
    // SAFETY: `host` holds a Host's live handles (or nulls); `ctx` is writable.
    let status = unsafe { txav_context_create(host, &mut ctx) };
    // SAFETY: a NUL-terminated string valid until the next call on this thread.
    let message = unsafe { CStr::from_ptr(txav_last_error()) }.to_string_lossy().into_owned();
    assert_eq!(ctx.is_null(), status != TxavStatus::TXAV_OK, "{status:?} and the context written disagree");
    // SAFETY: null or the context just made.
    unsafe { txav_context_destroy(ctx) };
    (status, message)
}

#[test]
fn host_handles_are_checked_before_the_engine_uses_them() {
    {
        let old = Host::new(vk::API_VERSION_1_0);
        let (status, message) = create(&old.handles());
        assert_eq!(status, TxavStatus::TXAV_INVALID_ARGUMENT, "{message}");
        assert!(message.starts_with("host->device lacks ") && message.contains("Vulkan 1.0/1.1"), "{message}");
    }
    let host = Host::new(vk::API_VERSION_1_1);
    let valid = host.handles();
    type Clear = fn(&mut TxavHostVulkan);
    let nulls: [(&str, Clear); 5] = [
        ("host->get_instance_proc_addr", |h| h.get_instance_proc_addr = std::ptr::null()),
        ("host->instance", |h| h.instance = std::ptr::null_mut()),
        ("host->physical_device", |h| h.physical_device = std::ptr::null_mut()),
        ("host->device", |h| h.device = std::ptr::null_mut()),
        ("host->queue", |h| h.queue = std::ptr::null_mut()),
    ];
    for (field, clear) in nulls {
        let mut h = TxavHostVulkan { ..valid };
        clear(&mut h);
        let (status, message) = create(&h);
        assert_eq!(
            (status, message.as_str()),
            (TxavStatus::TXAV_INVALID_ARGUMENT, &*format!("argument `{field}` is null"))
        );
    }
    let (status, message) = create(&TxavHostVulkan { queue_family_index: 1000, ..valid });
    assert_eq!(status, TxavStatus::TXAV_INVALID_ARGUMENT, "{message}");
    assert!(message.starts_with("host->queue_family_index is 1000 but host->physical_device has "), "{message}");
    assert_eq!(create(&valid), (TxavStatus::TXAV_OK, String::new()));
    drop(host);
    let messages = std::mem::take(&mut *MESSAGES.lock().unwrap());
    assert!(messages.is_empty(), "{} validation message(s):\n{}", messages.len(), messages.join("\n"));
}
