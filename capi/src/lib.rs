//! The C ABI of the TexAvatars runtime. This text heads `include/texavatars.h`, which cbindgen
//! generates from the crate (its tests check that). A host that owns its Vulkan instance, device
//! and queue lends them (`txav_context_create`), loads avatar files, poses each renderer by a
//! tracked mesh (`txav_renderer_set_pose`) or by FLAME parameters
//! (`txav_context_load_flame`, `txav_renderer_set_flame`), places it in its world, sets a
//! camera and optionally its depth to render behind, and records the frame into its own
//! command buffer (`txav_renderer_record`, or several avatars at once with `txav_scene_record`);
//! after its fence it reports completion (`txav_*_completed`) and reads the planar float
//! buffers the `txav_*_buffer` calls name, or has the frame written into its own images
//! (`txav_*_set_color_target`, `txav_*_set_depth_target`).
//!
//! Conventions: every call returns a `TxavStatus` (or a plain value where it cannot fail); on
//! failure `txav_last_error` gives the message (UTF-8, valid until the next call on the same
//! thread). Nothing panics across the boundary: a panic becomes `TXAV_INTERNAL` (in a call
//! without a status, its 0 or nothing, with the message left for `txav_last_error`). Objects
//! are reference-counted inside, so they may be destroyed in any order; each `*_destroy`
//! accepts null. A refused call records nothing into the host's command buffer and changes
//! nothing. One frame in flight per renderer and per scene: after a record, call its
//! `*_completed` once the host's fence signalled, before the next record (a host with several
//! frames in flight makes a renderer per frame). Vulkan handles cross as their 64-bit values:
//! `VkBuffer`s returned as `uint64_t`, `VkImage`s passed as `(uint64_t)image`, `VkFormat` and
//! `VkImageLayout` as their `int32_t` values, the command buffer as a pointer.
//!
//! Buffers: every `txav_*_buffer` handle (image, RGBA, depth, host depth) is allocated once
//! and stays the same for the life of its renderer or scene, so a host may record its copies
//! from them once. Each frame's commands begin with a global memory barrier, so host commands
//! recorded before them in the same command buffer need no barrier against the frame; the
//! host's own barrier orders its reads after them.
//!
//! The host's queue: the engine submits its own uploads to `host->queue` and waits for them
//! in these calls only: `txav_avatar_load`, `txav_renderer_create`, `txav_scene_create`,
//! `txav_renderer_set_flame` (the first call for an avatar after a FLAME model was loaded, which
//! uploads the avatar's FLAME rig), and whichever destroy releases the last object made from a
//! context (it waits for the queue to be idle, `vkQueueWaitIdle`). `vkQueueSubmit` is
//! externally synchronized: a host that uses the queue from other threads must hold its own
//! queue lock around these calls (the engine serializes its submissions among themselves).
//! `txav_context_create`, `txav_context_load_flame`, the setters, getters, records and
//! completions never touch the queue.
//!
//! Threads: any call may be made from any thread, but objects are not internally
//! synchronized: calls on one renderer (or scene) must not overlap, and a scene's record and
//! completion use its renderers exclusively too. Different renderers may be used at once on
//! different threads, renderers of the same avatar included: each records into its own command
//! buffer (from a command pool that thread alone uses, as Vulkan requires). What renderers share
//! is internally synchronized or read-only: the context (allocator, frame pool, FLAME model),
//! the avatar's tables and its FLAME drive (baked once under a lock). `txav_last_error` is per
//! thread. A `*_destroy` must not overlap other calls on the object it destroys.

// The `unsafe` here is the boundary itself (raw pointers from C); the Vulkan work stays in the
// engine.

mod status;

mod context;

mod avatar;

mod renderer;

mod targets;

mod scene;

mod io;

use std::ffi::c_char;

pub use crate::avatar::*;
pub use crate::context::*;
pub use crate::io::{
    TxavDepthConvention, TXAV_DEPTH_LINEAR, TXAV_DEPTH_NONE, TXAV_DEPTH_REVERSED, TXAV_DEPTH_STANDARD,
};
pub use crate::renderer::*;
pub use crate::scene::*;
pub use crate::status::TxavStatus;
pub use crate::targets::*;

/// What a thread may be handed: the objects behind the handles move between threads (any call
/// from any thread), and what renderers share is used from several at once (the thread rules).
#[allow(dead_code)]
fn shared_across_threads() {
    fn send<T: Send>() {}
    fn send_sync<T: Send + Sync>() {}
    send::<TxavRenderer>();
    send::<TxavScene>();
    send_sync::<TxavContext>();
    send_sync::<TxavAvatar>();
}

/// The message of the last failed call on this thread ("" after a success); valid until the
/// next call on this thread.
#[no_mangle]
pub extern "C" fn txav_last_error() -> *const c_char {
    // Outside this thread's lifetime of thread-locals (a host's TLS destructor): "".
    status::last_error()
}

/// The library's version, packed as Vulkan packs versions: `major << 22 | minor << 12 | patch`
/// (`VK_API_VERSION_MAJOR` and friends decode it). The major version is the one in the shared
/// library's SONAME (`libtexavatars_capi.so.MAJOR`).
#[no_mangle]
pub extern "C" fn txav_version() -> u32 {
    VERSION
}

/// [`txav_version`], from the crate's version.
const VERSION: u32 = (number(env!("CARGO_PKG_VERSION_MAJOR")) << 22)
    | (number(env!("CARGO_PKG_VERSION_MINOR")) << 12)
    | number(env!("CARGO_PKG_VERSION_PATCH"));

/// A decimal number at compile time (the `CARGO_PKG_VERSION_*` parts).
const fn number(digits: &str) -> u32 {
    let (bytes, mut i, mut n) = (digits.as_bytes(), 0, 0);
    while i < bytes.len() {
        assert!(bytes[i].is_ascii_digit(), "a version part that is not a number");
        n = n * 10 + (bytes[i] - b'0') as u32;
        i += 1;
    }
    n
}
