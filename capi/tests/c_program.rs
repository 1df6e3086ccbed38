//! C programs (`tests/c/*.c`, compiled here with `cc -Wall -Werror` against the header and
//! library as `scripts/install_capi.sh` installs them) that own their Vulkan instance, device,
//! queue, command buffers, fences and images drive the C ABI with the validation layer on.
//!
//! - `render_frame.c` renders an avatar's tracked frame: its image equals
//!   `avatar::Renderer::render` of the same frame bit for bit, the calls it makes wrongly on
//!   purpose (null and out-of-range handles included) are refused with a status and a message,
//!   and a renderer destroyed with a finished frame never reported completed leaves nothing for
//!   the layer to report when the host destroys its device.
//! - `live_host.c` reads the avatar through the getters (the training camera at the training
//!   size and at another one, by the documented rule), drives it by FLAME parameters at a
//!   placement into its own half-float, 8-bit and float depth images, and renders behind its
//!   own depth given as an image the library copies, as values the library uploads, and by its
//!   own copy into the host-depth buffer: every buffer equals `Renderer::render_driven_planes`
//!   of the same frame bit for bit (with the same host depth for the occluded ones), the images
//!   are the RGBA buffer converted (within one step of the CPU's rounding) and the depth image is
//!   the depth buffer; each refusal (a FLAME model of another topology, a bad placement, images
//!   of another size, format or layout, ...) names its problem.

mod common;
#[path = "common/fixture.rs"]
mod fixture;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use avatar::{Avatar, DepthConvention, DrivenInput, FlameDrive, Placement, Renderer};
use data::flame::FlameFile;
use engine::kernels::splat::pack_rgba::to_half;
use fixture::{f32s, read_f32s, same_bits};

/// Installs the library under `dir` and compiles `tests/c/{name}.c` against it.
fn compile(dir: &Path, name: &str) -> PathBuf {
    // Installed, so that the host finds the library by its SONAME as a real one would.
    let prefix = dir.join("prefix");
    common::install(&prefix);
    let (lib, program) = (prefix.join("lib"), dir.join(name));
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cc = Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-missing-field-initializers", "-o"])
        .arg(&program)
        .arg("-I")
        .arg(prefix.join("include"))
        .arg(here.join(format!("tests/c/{name}.c")))
        .arg(format!("-L{}", lib.display()))
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-ltexavatars_capi", "-lvulkan", "-lm"])
        .output()
        .expect("running cc (scripts/provision.sh --tests installs gcc and libvulkan-dev)");
    assert!(cc.status.success(), "cc: {}", String::from_utf8_lossy(&cc.stderr));
    program
}

/// Runs `program` with the validation layer on; it must succeed without a validation message
/// or a leaked recording. Returns its stdout.
fn run(program: &Path, args: &[&Path]) -> String {
    let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let run: Output = Command::new(program)
        .args(args)
        .env("TEXAVATARS_DEVICE", device)
        .env("TEXAVATARS_VALIDATION", "1")
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "{} failed:\n{stdout}\n{stderr}", program.display());
    assert!(
        !stdout.contains("Validation") && !stderr.contains("Validation"),
        "validation messages:\n{stdout}\n{stderr}"
    );
    assert!(!stderr.contains("leaked"), "the engine leaked a recording:\n{stderr}");
    stdout.into_owned()
}

fn expect_lines(stdout: &str, expected: &[&str]) {
    for line in expected {
        assert!(stdout.contains(line), "{line:?} not in:\n{stdout}");
    }
}

#[test]
fn a_c_host_renders_an_avatar_through_the_c_abi() {
    let dir = common::scratch("c-program");
    let fx = fixture::fixture(&dir);
    let (ds, file) = (&fx.ds, &fx.file);
    let camera = file.training_camera(&ds.cameras[1].id).unwrap();
    let fr = &ds.frames[1];
    let mut frame = Vec::new();
    for word in [camera.width, camera.height, fr.vertices.len() as u32] {
        frame.extend_from_slice(&word.to_le_bytes());
    }
    f32s(&mut frame, fr.vertices.iter().flatten().copied());
    let padded = |v: &[f32], n: usize| (0..n).map(|i| v.get(i).copied().unwrap_or(0.0)).collect::<Vec<_>>();
    f32s(&mut frame, padded(&fr.expression, 100));
    f32s(&mut frame, padded(&fr.pose, 15));
    f32s(&mut frame, padded(&fr.emotion, 128));
    f32s(&mut frame, [camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0]);
    f32s(&mut frame, camera.world_to_camera.iter().flatten().copied());
    std::fs::write(dir.join("frame.bin"), &frame).unwrap();

    let program = compile(&dir, "render_frame");
    let stdout = run(&program, &[&fx.avatar, &dir.join("frame.bin"), &dir.join("image.bin")]);
    expect_lines(
        &stdout,
        &[
            "refused: null get_instance_proc_addr 1 argument `host->get_instance_proc_addr` is null",
            "refused: null instance 1 argument `host->instance` is null",
            "refused: null physical_device 1 argument `host->physical_device` is null",
            "refused: null device 1 argument `host->device` is null",
            "refused: null queue 1 argument `host->queue` is null",
            "refused: family 1 host->queue_family_index is ",
            "refused: load 2 /nonexistent/avatar.safetensors:",
            "refused: renderer 1 image size 0×48",
            "refused: record before pose 1 no camera",
            "refused: pose 1 the mesh has",
            "refused: camera 1 k = ",
            "refused: camera row 1 world_to_camera's last row is [0.0, 0.0, 0.25, 1.0]",
            "refused: record twice 1 the previous frame was not completed",
            "refused: completed twice 1 nothing pending",
            "rendered 40x48",
        ],
    );

    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, &fx.avatar).unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, camera.width, camera.height).unwrap();
    let input = texavatars::play::frame_input(fr, &camera);
    let expected = renderer.render(&gpu, &avatar, &input).unwrap();
    let image = read_f32s(&dir.join("image.bin"));
    assert_eq!(image.len(), expected.len());
    assert!(image.iter().any(|&v| v != image[0]), "a constant image");
    assert!(same_bits(&image, &expected), "the C host's image differs from the runtime's own render");
    let _ = std::fs::remove_dir_all(&dir);
}

fn turn(angle: f32) -> [[f32; 3]; 3] {
    let (s, c) = angle.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// `rgba` (planar `[4][P]`) as the host's texels of `texel` (one channel, interleaved).
fn interleaved<T>(rgba: &[f32], texel: impl Fn(f32) -> T) -> Vec<T> {
    let n = rgba.len() / 4;
    (0..4 * n).map(|i| texel(rgba[(i % 4) * n + i / 4])).collect()
}

#[test]
fn a_live_c_host_drives_places_and_composites_through_the_c_abi() {
    let dir = common::scratch("live-host");
    let fx = fixture::fixture(&dir);
    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, &fx.avatar).unwrap();
    let index = 1;
    let (dataset_camera, file) = (&fx.ds.cameras[index], &fx.file);
    let camera = file.training_camera(&dataset_camera.id).unwrap();
    let (w, n) = (camera.width as usize, (camera.width * camera.height) as usize);

    // The runtime's own frames: driven and placed, then behind a host depth (a wall just in front
    // of the head over the left half, the far plane elsewhere, standard Z).
    let flame = fixture::flame_frame(11);
    let emotion = fx.ds.frames[0].emotion.clone();
    let placement = Placement { rotation: turn(0.3), translation: [0.01, -0.005, 0.02], scale: 0.9 };
    let drive = FlameDrive::new(&gpu, &avatar, &FlameFile::load(&fx.flame).unwrap()).unwrap();
    let mut r = Renderer::new(&gpu, &avatar, camera.width, camera.height).unwrap();
    r.set_placement(placement).unwrap();
    let input = DrivenInput { flame: &flame, emotion: &emotion, camera: &camera };
    let plain = r.render_driven_planes(&gpu, &avatar, &drive, &input).unwrap();
    let nearest = plain.depth.iter().copied().fold(f32::INFINITY, f32::min);
    assert!(nearest.is_finite() && nearest > 0.0, "the head is not in front of the camera");
    let (near, far) = (0.05f32, 100.0f32);
    let convention = DepthConvention::Perspective { near, far, reversed: false };
    let wall = f64::from(nearest) * 0.9;
    let values: Vec<f32> =
        (0..n).map(|p| convention.encode(if p % w < w / 2 { wall } else { f64::from(far) }) as f32).collect();
    let mut rec = gpu.recorder().unwrap();
    r.record_host_depth(&mut rec, &values).unwrap();
    gpu.submit(rec).unwrap().wait().unwrap();
    r.set_occlusion(Some(convention)).unwrap();
    let hidden = r.render_driven_planes(&gpu, &avatar, &drive, &input).unwrap();
    assert_ne!(hidden.rgba, plain.rgba, "the host depth hid nothing");

    let mut bytes = Vec::new();
    bytes.extend_from_slice(&(index as u32).to_le_bytes());
    bytes.extend_from_slice(&(flame.expr.len() as u32).to_le_bytes());
    let f = &flame;
    let params = [&f.expr[..], &f.rotation, &f.neck, &f.jaw, &f.eyes, &f.translation];
    f32s(&mut bytes, params.into_iter().flatten().map(|&x| x as f32));
    bytes.extend_from_slice(&(emotion.len() as u32).to_le_bytes());
    f32s(&mut bytes, emotion.iter().copied());
    f32s(&mut bytes, placement.rotation.iter().flatten().chain(&placement.translation).copied());
    f32s(&mut bytes, [placement.scale, near, far]);
    f32s(&mut bytes, values.iter().copied());
    std::fs::write(dir.join("input.bin"), &bytes).unwrap();

    let program = compile(&dir, "live_host");
    let stdout = run(&program, &[&fx.avatar, &fx.flame, &fx.foreign, &dir.join("input.bin"), &dir]);
    let bg = file.background.map(|x| format!("{:08x}", x.to_bits()));
    expect_lines(
        &stdout,
        &[
            &format!("cameras {}", file.cameras.len()),
            &format!("camera 1 id {}", dataset_camera.id),
            "camera 99 id (null)",
            "training 40x48",
            "downscale 2",
            &format!("vertices {} gaussians {}", avatar.vertices(), avatar.gaussians()),
            "codes 100 15 128",
            "flame identity 1",
            &format!("background {} {} {}", bg[0], bg[1], bg[2]),
            &format!("refused: camera index 1 camera index 99: the avatar file has {} cameras", file.cameras.len()),
            "refused: camera size 1 image size 0×48 has no pixels",
            "refused: flame before load 1 no FLAME model: call txav_context_load_flame",
            "refused: missing flame 2 /nonexistent/flame.safetensors: cannot read the FLAME model file",
            "has other faces than the avatar's template",
            "refused: flame nan 1 FLAME parameters: jaw[1] is not finite",
            "refused: flame expr 1 FLAME parameters: `expr` has 1000 coefficients, the model has 40",
            "refused: flame emotion 1 the emotion code has 129 values; the model takes at most 128",
            "refused: placement nan 1 placement: the rotation",
            "refused: placement scale 1 placement: the scale 0 must be finite and positive",
            concat!(
                "refused: placement matrix 1 placement: [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]] ",
                "is not a rotation"
            ),
            "refused: color size 1 the colour target image is 41×48; the frame is 40×48",
            "refused: color format 1 a colour target image of R32_SFLOAT",
            "refused: color layout 1 a colour target image in TRANSFER_SRC_OPTIMAL",
            "refused: depth target d32 1 a depth target image of D32_SFLOAT",
            "refused: convention 1 depth convention 7",
            "refused: convention far 1 host depth convention: far = 0.5 must be greater than near = 1",
            "refused: depth values 1 7 host depth values; the frame is 40×48 = 1920 pixels",
            "refused: host depth size 1 the host depth image is 40×49; the frame is 40×48",
            "refused: host depth format 1 a host depth image of R8G8B8A8_UNORM",
            "refused: host depth layout 1 a host depth image in TRANSFER_DST_OPTIMAL",
            "done 40x48",
        ],
    );
    assert!(stdout.contains("refused: foreign flame 1 "), "{stdout}");

    // The getters' cameras: the training camera at the training size, the rule at another.
    let got = read_f32s(&dir.join("camera.bin"));
    let c = &camera;
    let k = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0];
    assert!(same_bits(&got[..9], &k) && same_bits(&got[9..], c.world_to_camera.as_flattened()), "{got:?}");
    let (d, sx, sy) =
        (dataset_camera, 100.0 / f64::from(dataset_camera.width), 72.0 / f64::from(dataset_camera.height));
    let at = |v: f32, s: f64| (f64::from(v) * s) as f32;
    let k = [at(d.fx, sx), 0.0, at(d.cx, sx), 0.0, at(d.fy, sy), at(d.cy, sy), 0.0, 0.0, 1.0];
    let got = read_f32s(&dir.join("camera_other.bin"));
    assert!(same_bits(&got[..9], &k) && same_bits(&got[9..], d.world_to_camera.as_flattened()), "{got:?}");

    // Driven and placed: the buffers are the runtime's, the images their conversions.
    let out = |name: &str| read_f32s(&dir.join(name));
    assert!(plain.image.iter().any(|&v| v != plain.image[0]), "a constant image");
    assert!(same_bits(&out("a_image.bin"), &plain.image), "the driven image differs from the runtime's");
    assert!(same_bits(&out("a_rgba.bin"), &plain.rgba), "the driven RGBA differs from the runtime's");
    assert!(same_bits(&out("a_depth.bin"), &plain.depth), "the driven depth differs from the runtime's");
    assert!(same_bits(&out("a_depth_image.bin"), &plain.depth), "the depth image is not the depth buffer");
    assert!(same_bits(&out("b_rgba.bin"), &plain.rgba), "the same frame again differs");
    let raw = |name: &str| std::fs::read(dir.join(name)).unwrap();
    let halves: Vec<u16> = raw("a_color.bin").chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
    let want = interleaved(&plain.rgba, to_half);
    assert_eq!(halves.len(), want.len());
    let off = halves.iter().zip(&want).filter(|(a, b)| a != b).count();
    assert!(halves.iter().zip(&want).all(|(a, b)| a.abs_diff(*b) <= 1), "half-float texels off by more than one");
    assert!(off * 100 <= want.len(), "{off} of {} half-float texels rounded otherwise", want.len());
    let byte = |x: f32| if x.is_nan() { 0 } else { (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8 };
    let (bytes8, want) = (raw("b_color.bin"), interleaved(&plain.rgba, byte));
    assert_eq!(bytes8.len(), want.len());
    assert!(bytes8.iter().zip(&want).all(|(a, b)| a.abs_diff(*b) <= 1), "8-bit texels off by more than one");
    assert!(want.iter().any(|&b| b > 0 && b < 255), "no partly covered texel");

    // Behind the host's depth, three ways, all the runtime's; at the far plane nothing is hidden.
    for frame in ["c", "d", "e"] {
        assert!(same_bits(&out(&format!("{frame}_image.bin")), &hidden.image), "frame {frame}: image");
        assert!(same_bits(&out(&format!("{frame}_rgba.bin")), &hidden.rgba), "frame {frame}: rgba");
    }
    assert!(same_bits(&out("e0_rgba.bin"), &plain.rgba), "the far plane hid something");
    let _ = std::fs::remove_dir_all(&dir);
}
