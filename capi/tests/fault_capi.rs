//! The C ABI under injected GPU faults (`TEXAVATARS_FAULT`, which `txav_context_create` reads;
//! `engine::fault`), on a Rust host that owns its device with the validation layer on: a lost
//! device at a submission or a fence wait, an allocation failure and a timed-out fence each give
//! `TXAV_GPU` with the engine's message from the call they hit; the objects made so far are
//! destroyed, a context made again renders the frame bit for bit as one that never failed,
//! and the layer reports nothing up to and including the host's `vkDestroyDevice` (an engine
//! object leaked on the lent device would be reported there).
//!
//! One test, since it sets the process's environment.

mod common;
#[path = "common/fixture.rs"]
mod fixture;
#[path = "common/host.rs"]
mod host;

use std::ffi::CString;

use engine::ash::vk;
use host::{last_error, take_messages, Commands, Host, Readback};
use texavatars_capi::*;

/// The first call that did not return `TXAV_OK`: its name, status and message.
type Failed = (&'static str, TxavStatus, String);

fn check(call: &'static str, status: TxavStatus) -> Result<(), Failed> {
    if status == TxavStatus::TXAV_OK {
        Ok(())
    } else {
        Err((call, status, last_error()))
    }
}

/// Context, avatar and renderer on `host`, the fixture's first frame posed and rendered (the
/// host submits); every object made is destroyed, whatever failed.
fn render(host: &Host, fx: &fixture::Fixture) -> Result<Vec<f32>, Failed> {
    let camera = fx.file.training_camera(&fx.ds.cameras[0].id).unwrap();
    let pixels = (camera.width * camera.height) as usize;
    let (mut ctx, mut avatar, mut r) = (std::ptr::null_mut(), std::ptr::null_mut(), std::ptr::null_mut());
    let path = CString::new(fx.avatar.to_str().unwrap()).unwrap();
    let k = [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0];
    let fr = &fx.ds.frames[0];
    // SAFETY: live handles of `host`, writable outs, each pointer with its count of floats;
    // each object is destroyed once below (null ones are ignored).
    let image = unsafe {
        let made = (|| {
            check("txav_context_create", txav_context_create(&host.handles(), &mut ctx))?;
            check("txav_avatar_load", txav_avatar_load(ctx, path.as_ptr(), &mut avatar))?;
            check("txav_renderer_create", txav_renderer_create(avatar, camera.width, camera.height, &mut r))?;
            let w2c = camera.world_to_camera.as_flattened();
            check("txav_renderer_set_camera", txav_renderer_set_camera(r, k.as_ptr(), w2c.as_ptr()))?;
            check("txav_renderer_set_pose", host::set_tracked_pose(r, fr))?;
            let (cmds, image) = (Commands::new(host), Readback::new(host, 3 * pixels));
            for _ in 0..2 {
                cmds.begin();
                let recorded = txav_renderer_record(r, cmds.raw());
                if recorded != TxavStatus::TXAV_OK {
                    cmds.end();
                    return Err(("txav_renderer_record", recorded, last_error()));
                }
                cmds.copy(txav_renderer_image_buffer(r), &image);
                cmds.end();
                host.submit_and_wait(&[cmds.cmd]);
                let status = txav_renderer_completed(r);
                if status != TxavStatus::TXAV_INCOMPLETE {
                    check("txav_renderer_completed", status)?;
                    return Ok(image.read());
                }
            }
            panic!("the frame overflowed twice")
        })();
        txav_renderer_destroy(r);
        txav_avatar_destroy(avatar);
        txav_context_destroy(ctx);
        made
    };
    image
}

#[test]
fn each_injected_fault_is_txav_gpu_and_a_new_context_renders_as_before() {
    let dir = common::scratch("fault-capi");
    let fx = fixture::fixture(&dir);
    let host = Host::new(vk::API_VERSION_1_1);
    std::env::remove_var("TEXAVATARS_FAULT");
    let clean = render(&host, &fx).unwrap_or_else(|f| panic!("{f:?}"));
    assert!(clean.iter().any(|&v| v != clean[0]), "a constant image");

    for (fault, call, says) in [
        ("submit=1", "txav_avatar_load", "device has been lost"),
        ("wait=2", "txav_avatar_load", "device has been lost"),
        ("timeout=1", "txav_avatar_load", "no signal within"),
        ("alloc=1", "txav_avatar_load", "Out of memory"),
    ] {
        std::env::set_var("TEXAVATARS_FAULT", fault);
        let (at, status, message) = render(&host, &fx).err().unwrap_or_else(|| panic!("{fault} injected nothing"));
        std::env::remove_var("TEXAVATARS_FAULT");
        assert_eq!((at, status), (call, TxavStatus::TXAV_GPU), "{fault}: {message}");
        assert!(message.contains(says), "{fault}: want {says:?} in {message:?}");
        let again = render(&host, &fx).unwrap_or_else(|f| panic!("after {fault}: {f:?}"));
        assert!(fixture::same_bits(&again, &clean), "after {fault}: a new context renders another image");
    }
    drop(host);
    let messages = take_messages();
    assert!(messages.is_empty(), "{} validation message(s):\n{}", messages.len(), messages.join("\n"));
}
