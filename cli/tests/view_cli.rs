//! `texavatars view` used as a person uses it, on lavapipe presenting to a virtual X server
//! (Xvfb, which scripts/provision.sh --tests installs), with the validation layer and
//! synchronization validation on:
//! - a screenshot of the presented image at the avatar's training camera equals
//!   `texavatars play`'s PNG of the same frame and camera — the PNG writer and the present
//!   pack round alike; GPU rounding at exact ties may move a byte by one, so the tolerance is
//!   one step per byte and at most 1 % of the bytes off by that step;
//! - a held slider pose is the runtime's render of the frame with those codes; a scripted orbit
//!   changes the image, and the controls are drawn over it;
//! - a pointer drag (XTEST) orbits, a covering window stops the rendering until it goes, a resize
//!   recreates the swapchain, and the window manager's close request ends the session cleanly
//!   (exit 0, no validation message), leaving a screenshot of the last frame at the new size;
//! - no display, an unreachable display and damaged input end with their exit code and a clear
//!   message, never a hang.

mod common;

use std::path::Path;
use std::process::Output;
use std::time::{Duration, Instant};

use common::view::{assert_presented, difference, finish, screenshot, spawn_view, view, Xvfb};
use common::{s, stderr, texavatars};
use x11rb::connection::Connection;
use x11rb::protocol::xproto::{self, ConnectionExt as _};
use x11rb::protocol::xtest::ConnectionExt as _;

/// The tiny dataset trained for 3 iterations and exported: `(scratch dir, avatar file)`.
fn exported() -> (&'static Path, &'static Path) {
    let (run, avatar) = common::exported("view", "avatar.safetensors");
    (run.parent().unwrap(), avatar)
}

#[test]
fn the_presented_image_is_the_runtime_render_and_orbits_and_controls_change_it() {
    let (dir, avatar) = exported();
    let data = common::tiny_dataset();
    let x = Xvfb::start();
    let d = Some(x.display.as_str());
    // The runtime's PNG of sequence index 1 from the avatar's first camera (play's default).
    let ds = texavatars::dataset::load(data).unwrap();
    let camera = &ds.cameras[0].id;
    let played = dir.join("played");
    let o = texavatars(&["play", "--avatar", s(avatar), "--drive", s(data), "--out", s(&played)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = screenshot(&played.join(format!("t{:04}_{camera}.png", ds.frames[1].timestep)));

    let shot = |name: &str, extra: &[&str]| -> (image::RgbImage, serde_json::Value) {
        let (path, stats) = (dir.join(format!("{name}.png")), dir.join(format!("{name}.json")));
        let mut args = vec!["--avatar", s(avatar), "--drive", s(data), "--frame", "1", "--paused", "--frames", "3"];
        args.extend(["--screenshot", s(&path), "--stats", s(&stats)]);
        args.extend(extra);
        let o = view(d, &args);
        assert!(o.status.success(), "view {extra:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(&format!("wrote {}", path.display())), "{}", stderr(&o));
        let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        (screenshot(&path), stats)
    };
    let (at_rest, stats) = shot("rest", &["--hide-ui"]);
    assert_eq!(stats["frames"], 3);
    assert_eq!(stats["camera"], camera.as_str());
    assert_eq!(stats["timestep"], ds.frames[1].timestep);
    assert_eq!(at_rest.dimensions(), reference.dimensions(), "the window opens at the training size");
    assert_presented(&at_rest, &reference);
    // A held slider pose on tracked meshes: the frame's mesh with the sliders' codes, as the
    // runtime renders it.
    let (held, _) = shot("held", &["--hide-ui", "--pose", "psi0=2,psi3=-1,jaw_open=0.3,neck_roll=0.2"]);
    let gpu = texavatars_tests::gpu();
    let runtime = avatar::Avatar::load(&gpu, avatar).unwrap();
    let cam = runtime.file().training_camera(camera).unwrap();
    let mut renderer = avatar::Renderer::new(&gpu, &runtime, cam.width, cam.height).unwrap();
    let fr = &ds.frames[1];
    let (mut expression, mut theta) = (fr.expression.clone(), fr.pose.clone());
    expression.resize(expression.len().max(10), 0.0);
    expression[..10].copy_from_slice(&[2.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    theta.resize(theta.len().max(9), 0.0);
    theta[3..9].copy_from_slice(&[0.0, 0.0, 0.2, 0.3, 0.0, 0.0]);
    let input = avatar::FrameInput {
        vertices: &fr.vertices,
        expression: &expression,
        pose: &theta,
        emotion: &fr.emotion,
        camera: &cam,
    };
    let image = renderer.render(&gpu, &runtime, &input).unwrap();
    let rgb = texavatars::model::views::rgb8_from_planar(&image, cam.width as usize, cam.height as usize);
    assert_presented(&held, &image::RgbImage::from_raw(cam.width, cam.height, rgb).unwrap());
    assert_ne!(held, at_rest, "the held pose rendered as the frame's own");
    // The head turned by 30° shows other pixels.
    let (orbited, stats) = shot("orbit", &["--hide-ui", "--orbit", "30,0"]);
    let (moved, _) = difference(&orbited, &at_rest);
    assert!(moved * 5 > at_rest.as_raw().len(), "an orbit of 30° changed only {moved} bytes");
    assert!((stats["orbit_degrees"][0].as_f64().unwrap() - 30.0).abs() < 1e-3);
    // The controls are drawn over the render at a larger size; hidden, the same render is bare.
    let (bare, _) = shot("bare", &["--hide-ui", "--size", "320x240"]);
    let (controls, _) = shot("controls", &["--size", "320x240"]);
    assert_eq!(controls.dimensions(), (320, 240));
    // The controls window sits at the top left; the right edge is render only.
    let (left, right) = (|x: u32| x < 100, |x: u32| x >= 300);
    let count = |keep: &dyn Fn(u32) -> bool| {
        controls.enumerate_pixels().filter(|(x, y, p)| keep(*x) && *p != bare.get_pixel(*x, *y)).count()
    };
    assert!(count(&left) > 100 * 240 / 2, "the controls are not drawn: {} pixels changed", count(&left));
    assert_eq!(count(&right), 0, "the render beside the controls changed");
}

/// Waits (up to `limit`) until `window` shows a presented frame: its pixels are no longer all one
/// colour (an unpainted window is uniform; a render with the controls over it is not).
fn wait_for_a_presented_frame(conn: &impl Connection, window: xproto::Window, limit: Duration) {
    let start = Instant::now();
    loop {
        let geometry = conn.get_geometry(window).unwrap().reply().unwrap();
        let image = conn.get_image(xproto::ImageFormat::Z_PIXMAP, window, 0, 0, geometry.width, geometry.height, !0);
        let pixels = image.unwrap().reply().unwrap().data;
        let mut words = pixels.chunks_exact(4).map(|p| &p[..3]);
        let first = words.next();
        if first.is_some_and(|f| words.any(|p| p != f)) {
            return;
        }
        assert!(start.elapsed() < limit, "the window showed no frame after {limit:?}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// The top-level window titled `title` once it is mapped (polled for up to `limit`).
fn find_window(conn: &impl Connection, root: xproto::Window, title: &str, limit: Duration) -> xproto::Window {
    let start = Instant::now();
    loop {
        for w in conn.query_tree(root).unwrap().reply().unwrap().children {
            let name = conn.get_property(false, w, xproto::AtomEnum::WM_NAME, xproto::AtomEnum::ANY, 0, 64);
            let named = name.unwrap().reply().is_ok_and(|r| r.value == title.as_bytes());
            let mapped =
                conn.get_window_attributes(w).unwrap().reply().is_ok_and(|a| a.map_state == xproto::MapState::VIEWABLE);
            if named && mapped {
                return w;
            }
        }
        assert!(start.elapsed() < limit, "no mapped window titled {title:?} after {limit:?}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_person_drags_resizes_and_closes_the_window() {
    let (dir, avatar) = exported();
    let data = common::tiny_dataset();
    let x = Xvfb::start();
    let (shot, stats) = (dir.join("session.png"), dir.join("session.json"));
    let args = ["--avatar", s(avatar), "--drive", s(data), "--size", "640x400", "--screenshot", s(&shot)];
    let child = spawn_view(Some(&x.display), &[&args[..], &["--stats", s(&stats)]].concat());
    let (conn, screen) = x11rb::connect(Some(&x.display)).unwrap();
    let root = conn.setup().roots[screen].root;
    // The window is shown once the avatar, sequence and swapchain are ready.
    let window = find_window(&conn, root, "texavatars view", Duration::from_secs(120));
    // The window maps before its first frame, which creates every pipeline (seconds here, more
    // beside another test): covering it then would fall inside that one frame, with no redraw.
    wait_for_a_presented_frame(&conn, window, Duration::from_secs(120));
    let origin = conn.translate_coordinates(window, root, 0, 0).unwrap().reply().unwrap();
    let (x0, y0) = (origin.dst_x, origin.dst_y);
    let fake = |kind: u8, detail: u8, x: i16, y: i16| {
        conn.xtest_fake_input(kind, detail, x11rb::CURRENT_TIME, root, x, y, 0).unwrap();
        conn.flush().unwrap();
    };
    // A left drag of 80 pixels to the right, well right of the controls window.
    let (sx, sy) = (x0 + 420, y0 + 300);
    fake(xproto::MOTION_NOTIFY_EVENT, 0, sx, sy);
    std::thread::sleep(Duration::from_millis(300));
    fake(xproto::BUTTON_PRESS_EVENT, 1, 0, 0);
    for step in 1..=10 {
        std::thread::sleep(Duration::from_millis(40));
        fake(xproto::MOTION_NOTIFY_EVENT, 0, sx + 8 * step, sy);
    }
    fake(xproto::BUTTON_RELEASE_EVENT, 1, 0, 0);
    std::thread::sleep(Duration::from_millis(500));
    // Another window covering it: the viewer stops rendering until it is uncovered.
    let cover = conn.generate_id().unwrap();
    let aux = xproto::CreateWindowAux::new().background_pixel(conn.setup().roots[screen].black_pixel);
    let (w, h) = (1024, 768);
    let class = xproto::WindowClass::INPUT_OUTPUT;
    conn.create_window(0, cover, root, 0, 0, w, h, 0, class, 0, &aux).unwrap();
    conn.map_window(cover).unwrap();
    conn.flush().unwrap();
    // Longer than a frame takes under synchronization validation, so redraws come while covered.
    std::thread::sleep(Duration::from_secs(5));
    conn.destroy_window(cover).unwrap();
    conn.flush().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // A resize, as a window manager's frame would ask for.
    conn.configure_window(window, &xproto::ConfigureWindowAux::new().width(480).height(360)).unwrap();
    conn.flush().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    // The close button: WM_DELETE_WINDOW through WM_PROTOCOLS.
    let atom = |name: &str| conn.intern_atom(false, name.as_bytes()).unwrap().reply().unwrap().atom;
    let (protocols, delete) = (atom("WM_PROTOCOLS"), atom("WM_DELETE_WINDOW"));
    let event = xproto::ClientMessageEvent::new(32, window, protocols, [delete, x11rb::CURRENT_TIME, 0, 0, 0]);
    conn.send_event(false, window, xproto::EventMask::NO_EVENT, event).unwrap();
    conn.flush().unwrap();
    let o = finish(child, Duration::from_secs(120));
    assert!(o.status.success(), "{}", stderr(&o));
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(stats["size"], serde_json::json!([480, 360]), "{stats}");
    let yaw = stats["orbit_degrees"][0].as_f64().unwrap();
    // 80 pixels at 0.01 rad each: -45.8° (dragging right turns the camera to the left).
    assert!((yaw + 80.0 * 0.01f64.to_degrees()).abs() < 8.0, "the drag orbited by {yaw}°: {}", stderr(&o));
    assert!(stats["frames"].as_u64().unwrap() >= 3, "{stats}");
    assert!(stats["idle_redraws"].as_u64().unwrap() > 0, "the covered window kept rendering: {stats}");
    assert_eq!(screenshot(&shot).dimensions(), (480, 360), "the last frame's screenshot has the new size");
}

#[test]
fn no_display_and_damaged_input_end_with_a_clear_message_and_exit_code() {
    let (dir, avatar) = exported();
    let code = |o: &Output| o.status.code().unwrap_or(-1);
    let o = view(None, &["--avatar", s(avatar)]);
    assert_eq!(code(&o), 4, "{}", stderr(&o));
    assert!(stderr(&o).contains("no display: neither DISPLAY nor WAYLAND_DISPLAY is set"), "{}", stderr(&o));
    // A display nobody serves: refused, not waited for.
    let o = view(Some(":4093"), &["--avatar", s(avatar)]);
    assert_eq!(code(&o), 4, "{}", stderr(&o));
    assert!(stderr(&o).contains("no display: the window system could not be reached"), "{}", stderr(&o));
    // A damaged avatar is refused before any display is looked for.
    let damaged = dir.join("damaged.safetensors");
    let mut bytes = std::fs::read(avatar).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&damaged, &bytes).unwrap();
    let o = view(None, &["--avatar", s(&damaged)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains(s(&damaged)) && !stderr(&o).contains("no display"), "{}", stderr(&o));
    // Bad options, each refused (exit code 1) saying why.
    let refused = |option: &[&str], why: &str| {
        let o = view(None, &[&["--avatar", s(avatar)], option].concat());
        assert_eq!(code(&o), 1, "{option:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(why), "{option:?}: {}", stderr(&o));
    };
    refused(&["--drive", "/nonexistent/sequence"], "the driving sequence /nonexistent/sequence does not exist");
    refused(&["--size", "0x240"], "--size 0x240: each side must lie in 1..=8192");
    refused(&["--playback-fps", "NaN"], "--playback-fps NaN: the rate must be a positive");
    refused(&["--stats", "/nonexistent/dir/stats.json"], "the directory /nonexistent/dir does not exist");
}
