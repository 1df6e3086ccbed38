//! The avatar runtime (`avatar::Avatar`, `avatar::Renderer`) under injected GPU faults
//! (`engine::fault`), in one process with the validation layer on: loading an avatar, making a
//! renderer and rendering a frame is run with the fault at its first, every 6th and its last
//! submission, fence wait and allocation in turn (about 90 of each), and with a timed-out fence
//! at its first and last waits. Each fault gives
//! `AvatarError::Gpu` carrying the engine's error of that kind; the context is destroyed
//! whole (no validation message, nothing kept alive); a new context then renders the frame bit
//! for bit as one that never failed.

mod common;

use std::path::Path;

use avatar::{Avatar, AvatarError, Renderer};
use engine::ash::vk;
use engine::{Context, ContextOptions, FaultPlan};
use texavatars_tests::{gpu_with, test_options, Gpu};

/// Loads `path`, makes a renderer and renders the first frame from the first camera.
fn render(ctx: &Context, path: &Path, ds: &texavatars::dataset::Dataset) -> Result<Vec<f32>, AvatarError> {
    let avatar = Avatar::load(ctx, path)?;
    let camera = avatar.file().training_camera(&ds.cameras[0].id).unwrap();
    let mut renderer = Renderer::new(ctx, &avatar, camera.width, camera.height)?;
    renderer.render(ctx, &avatar, &texavatars::play::frame_input(&ds.frames[0], &camera))
}

/// The sweep's step: every 6th call of a kind and its last one fail in turn (every call would
/// take minutes on lavapipe: about 90 of each kind).
const STRIDE: u64 = 6;

fn faulty(plan: &str) -> Gpu {
    gpu_with(ContextOptions { fault: FaultPlan::parse(plan).unwrap(), ..test_options() })
}

/// Drops `gpu` (its guard fails on a validation message) and checks that the device went.
fn close(gpu: Gpu) {
    let log = gpu.validation_log();
    drop(gpu);
    assert!(log.context_destroyed(), "the context outlived its last handle (its submissions leaked)");
}

/// The flow under `plan`: `None` when it succeeded (the fault was past its last call of that
/// kind), else the engine's error, checked to be `AvatarError::Gpu` satisfying `kind`.
fn under(
    plan: &str,
    path: &Path,
    ds: &texavatars::dataset::Dataset,
    kind: fn(&engine::Error) -> bool,
) -> Option<String> {
    let gpu = faulty(plan);
    let result = render(&gpu, path, ds);
    close(gpu);
    match result {
        Ok(_) => None,
        Err(AvatarError::Gpu(e)) if kind(&e) => Some(e.to_string()),
        Err(e) => panic!("{plan}: want the injected GPU failure, got: {e:?}"),
    }
}

#[test]
fn every_submission_wait_and_allocation_of_the_runtime_can_fail_cleanly() {
    let (_, path) = common::exported("fault-runtime", "avatar.safetensors");
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let clean = {
        let gpu = texavatars_tests::gpu();
        let image = render(&gpu, path, &ds).unwrap();
        close(gpu);
        image
    };
    assert!(clean.iter().any(|&v| v != clean[0]), "a constant image");

    let lost: fn(&engine::Error) -> bool = engine::Error::is_device_lost;
    let out_of_memory: fn(&engine::Error) -> bool = |e| matches!(e, engine::Error::Allocation { .. });
    let timed_out: fn(&engine::Error) -> bool = |e| matches!(e, engine::Error::Vk { result: vk::Result::TIMEOUT, .. });
    let mut counts = Vec::new();
    for (kind, check) in [("submit", lost), ("wait", lost), ("alloc", out_of_memory)] {
        let fails = |n: u64| under(&format!("{kind}={n}"), path, &ds, check).is_some();
        assert!(fails(1), "{kind}=1 injected nothing: the flow makes no {kind} call?");
        let mut n = 1;
        while fails(n + STRIDE) {
            n += STRIDE;
            assert!(n < 1000, "{kind}: still failing at 1000 (a fault that never clears?)");
        }
        // The last call of the kind (the frame's own, not the setup's) fails cleanly too.
        while fails(n + 1) {
            n += 1;
        }
        counts.push((kind, n));
    }
    let waits = counts[1].1;
    for at in [1, waits] {
        let said = under(&format!("timeout={at}"), path, &ds, timed_out).expect("a timeout at a wait the flow makes");
        assert!(said.contains("vkWaitForFences") && said.contains("no signal within"), "{said}");
    }
    let fresh = texavatars_tests::gpu();
    let again = render(&fresh, path, &ds).unwrap();
    close(fresh);
    assert!(again.iter().map(|x| x.to_bits()).eq(clean.iter().map(|x| x.to_bits())), "after the faults: {counts:?}");
    eprintln!("the flow's calls, each failed in turn: {counts:?}");
}
