//! A C program (`tests/c/render_frame.c`, compiled here with `cc -Wall -Werror` against the
//! header and library as `scripts/install_capi.sh` installs them) that owns its Vulkan
//! instance, device, queue, command buffer and fence renders an avatar's frame through the C
//! ABI, with the validation layer on:
//! its image equals `avatar::Renderer::render` of the same frame bit for bit, the calls it
//! makes wrongly on purpose (null and out-of-range handles included) are refused with a status
//! and a message, and a renderer destroyed with a finished frame never reported completed
//! leaves nothing for the layer to report when the host destroys its device.

mod common;

use std::path::Path;
use std::process::Command;

use avatar::{Avatar, Renderer};
use texavatars::export::avatar::avatar_file;
use texavatars::model::TrainConfig;
use texavatars::synth::SynthConfig;
use texavatars::train::Trainer;

fn f32s(out: &mut Vec<u8>, values: impl IntoIterator<Item = f32>) {
    values.into_iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
}

#[test]
fn a_c_host_renders_an_avatar_through_the_c_abi() {
    let dir = common::scratch("c-program");
    let data = dir.join("head");
    let synth = SynthConfig {
        width: 40,
        height: 48,
        train_frames: 2,
        free_frames: 1,
        seed: 7,
        ssaa: 2,
        texture_size: 128,
        columns: 48,
        rows: 40,
        threads: 0,
    };
    texavatars::synth::generate(&synth, &data).unwrap();
    let ds = texavatars::dataset::load(&data).unwrap();
    let gpu = texavatars_tests::gpu();
    let cfg = TrainConfig::small();
    let trainer = Trainer::new(&gpu, &ds, &cfg).unwrap();
    let params = gpu.download(&trainer.model.stack.params).unwrap();
    let file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
    drop(trainer);
    let avatar_path = dir.join("avatar.safetensors");
    file.write(&avatar_path).unwrap();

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

    // Installed, so that the host finds the library by its SONAME as a real one would.
    let prefix = dir.join("prefix");
    common::install(&prefix);
    let (lib, program) = (prefix.join("lib"), dir.join("render_frame"));
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cc = Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-missing-field-initializers", "-o"])
        .arg(&program)
        .arg("-I")
        .arg(prefix.join("include"))
        .arg(here.join("tests/c/render_frame.c"))
        .arg(format!("-L{}", lib.display()))
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .args(["-ltexavatars_capi", "-lvulkan"])
        .output()
        .expect("running cc (scripts/provision.sh --tests installs gcc and libvulkan-dev)");
    assert!(cc.status.success(), "cc: {}", String::from_utf8_lossy(&cc.stderr));
    let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let run = Command::new(&program)
        .arg(&avatar_path)
        .arg(dir.join("frame.bin"))
        .arg(dir.join("image.bin"))
        .env("TEXAVATARS_DEVICE", device)
        .env("TEXAVATARS_VALIDATION", "1")
        .output()
        .unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "render_frame failed:\n{stdout}\n{stderr}");
    assert!(
        !stdout.contains("Validation") && !stderr.contains("Validation"),
        "validation messages:\n{stdout}\n{stderr}"
    );
    assert!(!stderr.contains("leaked"), "the engine leaked a recording:\n{stderr}");
    for expected in [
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
    ] {
        assert!(stdout.contains(expected), "{expected:?} not in:\n{stdout}");
    }

    let avatar = Avatar::load(&gpu, &avatar_path).unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, camera.width, camera.height).unwrap();
    let input = texavatars::play::frame_input(fr, &camera);
    let expected = renderer.render(&gpu, &avatar, &input).unwrap();
    let image: Vec<f32> = std::fs::read(dir.join("image.bin"))
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(image.len(), expected.len());
    assert!(image.iter().any(|&v| v != image[0]), "a constant image");
    assert!(
        image.iter().map(|x| x.to_bits()).eq(expected.iter().map(|x| x.to_bits())),
        "the C host's image differs from the runtime's own render"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
