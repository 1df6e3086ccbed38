//! The C ABI's scenes and thread rules, called from a Rust host that owns its device (validation
//! layer on; any message fails the test):
//!
//! - a scene of two renderers of one avatar, one posed by a tracked mesh and one by FLAME
//!   parameters at a placement that pushes it into the first, is `avatar::Scene::render` of the
//!   same members bit for bit; its members refuse records of their own until the scene's frame
//!   is completed, and wrong member lists are refused before anything is recorded;
//! - two renderers of one avatar (sharing its tables and its FLAME drive) record into two command
//!   buffers on two threads at once, and both images equal their single-threaded renders.

mod common;
#[path = "common/fixture.rs"]
mod fixture;
#[path = "common/host.rs"]
mod host;

use std::ffi::CString;
use std::sync::Barrier;

use avatar::camera::Camera;
use avatar::{Avatar, FlameDrive, Member, Placement, Pose, Renderer, Scene};
use data::flame::{FlameFile, FlameFrame};
use engine::ash::vk;
use fixture::{same_bits, Fixture};
use host::{ok, refused, take_messages, Commands, Host, Readback};
use texavatars::dataset::Frame;
use texavatars_capi::*;

/// A pointer handed to another thread (the C ABI's objects may be used from any thread, one call
/// at a time: each test gives a renderer to one thread at a time).
#[derive(Clone, Copy)]
struct Handle<T>(*mut T);
// SAFETY: the objects behind the handles are `Send` (the library asserts it) and each is used by
// one thread at a time here.
unsafe impl<T> Send for Handle<T> {}

/// The library's context and avatar on `host`, with the fixture's FLAME model loaded.
fn open(host: &Host, fx: &Fixture) -> (*mut TxavContext, *mut TxavAvatar) {
    let (mut ctx, mut avatar) = (std::ptr::null_mut(), std::ptr::null_mut());
    let (path, flame) = (CString::new(fx.avatar.to_str().unwrap()), CString::new(fx.flame.to_str().unwrap()));
    // SAFETY: live handles of `host`, C strings, writable outs.
    unsafe {
        ok(txav_context_create(&host.handles(), &mut ctx));
        ok(txav_avatar_load(ctx, path.unwrap().as_ptr(), &mut avatar));
        ok(txav_context_load_flame(ctx, flame.unwrap().as_ptr()));
    }
    (ctx, avatar)
}

fn renderer(avatar: *mut TxavAvatar, camera: &Camera) -> *mut TxavRenderer {
    let mut r = std::ptr::null_mut();
    let k = [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0];
    // SAFETY: a live avatar, a writable out, 9 and 16 floats.
    unsafe {
        ok(txav_renderer_create(avatar, camera.width, camera.height, &mut r));
        ok(txav_renderer_set_camera(r, k.as_ptr(), camera.world_to_camera.as_flattened().as_ptr()));
    }
    r
}

fn set_tracked(r: *mut TxavRenderer, fr: &Frame) {
    // SAFETY: a live renderer of this test's, used by no other call.
    ok(unsafe { host::set_tracked_pose(r, fr) });
}

fn set_driven(r: *mut TxavRenderer, f: &FlameFrame) {
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let (expr, rot, neck, jaw, eyes, t) =
        (f32s(&f.expr), f32s(&f.rotation), f32s(&f.neck), f32s(&f.jaw), f32s(&f.eyes), f32s(&f.translation));
    // SAFETY: a live renderer; each pointer holds its count of floats.
    ok(unsafe {
        txav_renderer_set_flame(
            r,
            expr.as_ptr(),
            expr.len() as u32,
            rot.as_ptr(),
            neck.as_ptr(),
            jaw.as_ptr(),
            eyes.as_ptr(),
            t.as_ptr(),
            std::ptr::null(),
            0,
        )
    });
}

fn set_placement(r: *mut TxavRenderer, p: &Placement) {
    // SAFETY: a live renderer; 9 and 3 floats.
    ok(unsafe { txav_renderer_set_placement(r, p.rotation.as_flattened().as_ptr(), p.translation.as_ptr(), p.scale) });
}

fn turn(angle: f32) -> [[f32; 3]; 3] {
    let (s, c) = angle.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// Records `r`'s frame alone (again after an overflow) and reads its image back.
fn render(host: &Host, r: *mut TxavRenderer, pixels: usize) -> Vec<f32> {
    let (cmds, image) = (Commands::new(host), Readback::new(host, 3 * pixels));
    for _ in 0..2 {
        cmds.begin();
        // SAFETY: a live renderer and a recording command buffer of the host's device.
        ok(unsafe { txav_renderer_record(r, cmds.raw()) });
        // SAFETY: a live renderer.
        cmds.copy(unsafe { txav_renderer_image_buffer(r) }, &image);
        cmds.end();
        host.submit_and_wait(&[cmds.cmd]);
        // SAFETY: the submission completed.
        let status = unsafe { txav_renderer_completed(r) };
        if status != TxavStatus::TXAV_INCOMPLETE {
            ok(status);
            return image.read();
        }
    }
    panic!("the frame overflowed twice")
}

fn close(ctx: *mut TxavContext, avatar: *mut TxavAvatar, renderers: &[*mut TxavRenderer]) {
    // SAFETY: live objects (no frame pending), destroyed once.
    unsafe {
        renderers.iter().for_each(|&r| txav_renderer_destroy(r));
        txav_avatar_destroy(avatar);
        txav_context_destroy(ctx);
    }
}

#[test]
fn a_scene_of_c_abi_renderers_is_the_runtimes_scene() {
    let dir = common::scratch("scene");
    let fx = fixture::fixture(&dir);
    let camera = fx.file.training_camera(&fx.ds.cameras[0].id).unwrap();
    let (w, h, n) = (camera.width, camera.height, (camera.width * camera.height) as usize);
    let (flame, fr) = (fixture::flame_frame(11), &fx.ds.frames[0]);
    let pushed = Placement { rotation: turn(0.5), translation: [0.01, 0.0, 0.01], scale: 1.0 };

    let host = Host::new(vk::API_VERSION_1_1);
    let (ctx, avatar) = open(&host, &fx);
    let (a, b, posed_not) = (renderer(avatar, &camera), renderer(avatar, &camera), renderer(avatar, &camera));
    set_tracked(a, fr);
    set_driven(b, &flame);
    set_placement(b, &pushed);
    let mut scene = std::ptr::null_mut();
    let k = [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0];
    // SAFETY: live objects, 3 / 9 / 16 floats, writable outs, counts matching the arrays.
    let gaussians = unsafe {
        let gaussians = txav_avatar_gaussian_count(avatar);
        ok(txav_scene_create(ctx, w, h, 2 * gaussians, fx.file.background.as_ptr(), &mut scene));
        let cmds = Commands::new(&host);
        cmds.begin();
        refused(txav_scene_record(scene, [a, b].as_ptr(), 2, cmds.raw()), "no camera");
        ok(txav_scene_set_camera(scene, k.as_ptr(), camera.world_to_camera.as_flattened().as_ptr()));
        refused(txav_scene_record(scene, [a, a].as_ptr(), 2, cmds.raw()), "renderers[1] is renderers[0] again");
        refused(txav_scene_record(scene, [a].as_ptr(), 0, cmds.raw()), "no renderers");
        refused(txav_scene_record(scene, [a, posed_not].as_ptr(), 2, cmds.raw()), "renderers[1]: no pose");
        refused(txav_scene_completed(scene, [a].as_ptr(), 1), "nothing pending");
        refused(txav_scene_set_depth_values(scene, k.as_ptr(), 9), "9 host depth values");
        cmds.end();
        gaussians as usize
    };

    let (cmds, planes) = (Commands::new(&host), [3, 4, 1].map(|c| Readback::new(&host, c * n)));
    let mut status = TxavStatus::TXAV_INCOMPLETE;
    for _ in 0..2 {
        if status != TxavStatus::TXAV_INCOMPLETE {
            break;
        }
        cmds.begin();
        // SAFETY: live objects, a recording command buffer, counts matching the arrays; the
        // submission is waited for before the completions.
        unsafe {
            ok(txav_scene_record(scene, [a, b].as_ptr(), 2, cmds.raw()));
            refused(txav_renderer_record(a, cmds.raw()), "in a scene frame not yet completed");
            refused(txav_scene_record(scene, [a, b].as_ptr(), 2, cmds.raw()), "previous scene frame");
            let buffers =
                [txav_scene_image_buffer(scene), txav_scene_rgba_buffer(scene), txav_scene_depth_buffer(scene)];
            buffers.iter().zip(&planes).for_each(|(&buffer, into)| cmds.copy(buffer, into));
            cmds.end();
            host.submit_and_wait(&[cmds.cmd]);
            refused(txav_renderer_completed(a), "txav_scene_completed");
            refused(txav_scene_completed(scene, [posed_not].as_ptr(), 1), "renderers[0] is not in the scene's");
            status = txav_scene_completed(scene, [b, a].as_ptr(), 2);
        }
    }
    ok(status);
    let [image, rgba, depth] = planes.map(|p| p.read());
    // Released: a member renders alone again.
    let alone = render(&host, a, n);
    // SAFETY: no frame pending; destroyed once.
    unsafe { txav_scene_destroy(scene) };
    close(ctx, avatar, &[a, b, posed_not]);
    drop(cmds);
    drop(host);
    let messages = take_messages();
    assert!(messages.is_empty(), "{} validation message(s):\n{}", messages.len(), messages.join("\n"));

    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, &fx.avatar).unwrap();
    let drive = FlameDrive::new(&gpu, &avatar, &FlameFile::load(&fx.flame).unwrap()).unwrap();
    let (mut ra, mut rb) = (Renderer::new(&gpu, &avatar, w, h).unwrap(), Renderer::new(&gpu, &avatar, w, h).unwrap());
    rb.set_placement(pushed).unwrap();
    let mut want = Scene::new(&gpu, w, h, 2 * gaussians, 8.0, fx.file.background).unwrap();
    let tracked =
        Pose::Tracked { vertices: &fr.vertices, expression: &fr.expression, pose: &fr.pose, emotion: &fr.emotion };
    let driven = Pose::Driven { drive: &drive, flame: &flame, emotion: &[] };
    let mut members = [
        Member { avatar: &avatar, renderer: &mut ra, pose: tracked },
        Member { avatar: &avatar, renderer: &mut rb, pose: driven },
    ];
    let want = want.render(&gpu, &camera, &mut members).unwrap();
    assert!(image.iter().any(|&v| v != image[0]), "a constant image");
    assert!(same_bits(&image, &want.image), "the scene's image differs from the runtime's");
    assert!(same_bits(&rgba, &want.rgba), "the scene's RGBA differs from the runtime's");
    assert!(same_bits(&depth, &want.depth), "the scene's depth differs from the runtime's");
    let own = ra.render(&gpu, &avatar, &texavatars::play::frame_input(fr, &camera)).unwrap();
    assert!(same_bits(&alone, &own), "a released member renders otherwise alone");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_renderers_of_one_avatar_record_on_two_threads_at_once() {
    let dir = common::scratch("threads");
    let fx = fixture::fixture(&dir);
    let cameras = [0, 1].map(|i| fx.file.training_camera(&fx.ds.cameras[i].id).unwrap());
    let n = (cameras[0].width * cameras[0].height) as usize;
    let host = Host::new(vk::API_VERSION_1_1);
    let (ctx, avatar) = open(&host, &fx);
    let renderers = [renderer(avatar, &cameras[0]), renderer(avatar, &cameras[1])];
    set_driven(renderers[0], &fixture::flame_frame(1));
    set_driven(renderers[1], &fixture::flame_frame(2));
    set_placement(renderers[1], &Placement { rotation: turn(0.2), ..Placement::IDENTITY });
    let alone = renderers.map(|r| render(&host, r, n));

    let cmds = [Commands::new(&host), Commands::new(&host)];
    let images = [Readback::new(&host, 3 * n), Readback::new(&host, 3 * n)];
    let mut statuses = [TxavStatus::TXAV_INCOMPLETE; 2];
    for _ in 0..2 {
        if statuses.iter().all(|&s| s == TxavStatus::TXAV_OK) {
            break;
        }
        let start = Barrier::new(2);
        std::thread::scope(|s| {
            let threads: Vec<_> = (0..2)
                .map(|i| {
                    let (r, cmds, image, start) = (Handle(renderers[i]), &cmds[i], &images[i], &start);
                    s.spawn(move || {
                        // The whole handle (a closure would capture the raw pointer field alone).
                        let r = r;
                        cmds.begin();
                        start.wait();
                        // SAFETY: this thread alone uses the renderer and the command buffer (its
                        // own pool) during the call.
                        let status = unsafe { txav_renderer_record(r.0, cmds.raw()) };
                        // SAFETY: a live renderer.
                        cmds.copy(unsafe { txav_renderer_image_buffer(r.0) }, image);
                        cmds.end();
                        (status, host::last_error())
                    })
                })
                .collect();
            for t in threads {
                let (status, message) = t.join().unwrap();
                assert_eq!(status, TxavStatus::TXAV_OK, "{message}");
            }
        });
        host.submit_and_wait(&[cmds[0].cmd, cmds[1].cmd]);
        // SAFETY: the submission completed.
        statuses = renderers.map(|r| unsafe { txav_renderer_completed(r) });
    }
    assert_eq!(statuses, [TxavStatus::TXAV_OK; 2], "{}", host::last_error());
    let together = images.map(|i| i.read());
    close(ctx, avatar, &renderers);
    drop(cmds);
    drop(host);
    let messages = take_messages();
    assert!(messages.is_empty(), "{} validation message(s):\n{}", messages.len(), messages.join("\n"));
    for i in 0..2 {
        assert!(alone[i].iter().any(|&v| v != alone[i][0]), "renderer {i}: a constant image");
        assert!(same_bits(&together[i], &alone[i]), "renderer {i}: the threaded image differs from its own");
    }
    assert!(!same_bits(&alone[0], &alone[1]), "the two renderers rendered alike");
    let _ = std::fs::remove_dir_all(&dir);
}
