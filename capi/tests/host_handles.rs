//! `txav_context_create` on handles a Rust host makes itself with the validation layer on: a
//! Vulkan 1.0 host (whose device offers no 1.1 command) is refused with
//! `TXAV_INVALID_ARGUMENT` naming the field, not aborted by a stub the engine would call later;
//! a null handle among valid ones is refused naming its field; a Vulkan 1.1 host is accepted;
//! and the layer reports nothing, up to and including the host's vkDestroyDevice.

#[path = "common/host.rs"]
mod host;

use engine::ash::vk;
use host::{last_error, take_messages, Host};
use texavatars_capi::{txav_context_create, txav_context_destroy, TxavHostVulkan, TxavStatus};

/// `txav_context_create` on `host`: its status and message; the context made is destroyed.
fn create(host: &TxavHostVulkan) -> (TxavStatus, String) {
    let mut ctx = std::ptr::null_mut();
    // SAFETY: `host` holds a Host's live handles (or nulls); `ctx` is writable.
    let status = unsafe { txav_context_create(host, &mut ctx) };
    let message = last_error();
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
    let messages = take_messages();
    assert!(messages.is_empty(), "{} validation message(s):\n{}", messages.len(), messages.join("\n"));
}
