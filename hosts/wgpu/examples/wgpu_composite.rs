//! Writes a PNG of the wgpu host's frame: wgpu's scene (a checkered floor and a box in front of
//! the head's left eye), and the same frame with the avatar composited behind the box's depth.
//!
//! `cargo run --release -p texavatars-wgpu-host --example wgpu_composite -- OUT.png [SCALE]`
//!
//! The avatar is an untrained model on the synthetic dataset (made in a temporary folder), as
//! in the test; `TEXAVATARS_DEVICE` picks the adapter, `WGPU_HOST_VALIDATION=1` turns the
//! validation layer on and prints what it reports.

use std::path::PathBuf;

use avatar::{Avatar, Renderer};
use engine::ContextOptions;
use glam::Vec3;
use texavatars::export::avatar::avatar_file;
use texavatars::model::TrainConfig;
use texavatars::synth::shape::{RowParam, Shape, FACE_ARC};
use texavatars::synth::SynthConfig;
use texavatars::train::Trainer;
use texavatars_wgpu_host::scene::{clip_from_camera, world_to_camera, Cuboid, Floor, Scene};
use texavatars_wgpu_host::{Compositor, HostOptions, WgpuHost, DEPTH_FAR, DEPTH_NEAR};

fn byte(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().ok_or("usage: wgpu_composite OUT.png [SCALE]")?);
    let scale: u32 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(4);
    let validation = std::env::var("WGPU_HOST_VALIDATION").is_ok_and(|v| v == "1");
    let host = WgpuHost::new(&HostOptions {
        validation,
        device_name: std::env::var("TEXAVATARS_DEVICE").ok().filter(|s| !s.is_empty()),
    })?;
    println!("wgpu adapter: {}", host.adapter.get_info().name);
    // SAFETY: the context and everything made from it are dropped before `host` (the inner
    // scope ends first).
    let ctx = unsafe { host.engine_context(ContextOptions::default()) }?;
    {
        let synth = SynthConfig {
            width: 128,
            height: 96,
            train_frames: 1,
            free_frames: 0,
            seed: 11,
            ssaa: 1,
            texture_size: 128,
            columns: 48,
            rows: 40,
            threads: 0,
        };
        let dir = std::env::temp_dir().join(format!("texavatars-wgpu-example-{}", std::process::id()));
        texavatars::synth::generate(&synth, &dir)?;
        let ds = texavatars::dataset::load(&dir)?;
        let cfg = TrainConfig::small();
        let trainer = Trainer::new(&ctx, &ds, &cfg)?;
        let params = ctx.download(&trainer.model.stack.params)?;
        let file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
        drop(trainer);
        let _ = std::fs::remove_dir_all(&dir);

        let avatar = Avatar::from_file(&ctx, file.clone())?;
        let camera = file.training_camera(&ds.cameras[0].id).ok_or("no camera")?;
        let (w, h) = (camera.width, camera.height);
        let frame = &ds.frames[0];

        // The eye: the template vertex nearest the synthetic shape's eye, posed by the frame.
        let shape = Shape::from_seed(synth.seed);
        let rest = shape.point(shape.eye_x / FACE_ARC, &RowParam { y: shape.eye_y, k: 1.0, band: None, below: 0.0 });
        let nearest = (0..file.template.positions.len())
            .min_by(|&a, &b| {
                let d = |i: usize| Vec3::from(file.template.positions[i]).distance(rest);
                d(a).total_cmp(&d(b))
            })
            .ok_or("empty template")?;
        let view = world_to_camera(&camera.world_to_camera);
        let eye = view.transform_point3(Vec3::from(frame.vertices[nearest]));
        let lowest = frame.vertices.iter().map(|v| v[1]).fold(f32::INFINITY, f32::min);
        let centre = frame.vertices.iter().fold(Vec3::ZERO, |s, v| s + Vec3::from(*v)) / frame.vertices.len() as f32;
        let scene = Scene {
            floors: vec![Floor::horizontal(lowest - 0.05, centre.x, centre.z, 1.5, 16.0, Vec3::new(0.75, 0.75, 0.7))],
            boxes: vec![Cuboid::facing_camera(
                view,
                eye * 0.6,
                Vec3::new(0.012, 0.012, 0.01),
                Vec3::new(0.85, 0.35, 0.15),
            )],
        };

        let mut renderer = Renderer::new(&ctx, &avatar, w, h)?;
        renderer.set_occlusion(Some(Compositor::depth_convention()))?;
        let mut compositor = Compositor::new(&host, w, h)?;
        let clip = clip_from_camera(camera.fx, camera.fy, camera.cx, camera.cy, w, h, DEPTH_NEAR, DEPTH_FAR) * view;
        compositor.set_scene(&host, clip, &scene)?;
        let input = texavatars::play::frame_input(frame, &camera);
        let output = compositor.render(&host, &ctx, &mut renderer, &avatar, &input, false)?;

        // Side by side: wgpu's scene, then the composite; each pixel `scale`² times.
        let panels = [&output.host_color, &output.composited];
        let (pw, ph) = (w * scale, h * scale);
        let image = image::RgbaImage::from_fn(2 * pw, ph, |x, y| {
            let (panel, px, py) = ((x / pw) as usize, (x % pw) / scale, y / scale);
            let p = 4 * (py * w + px) as usize;
            let c = &panels[panel][p..p + 4];
            image::Rgba([byte(c[0]), byte(c[1]), byte(c[2]), 255])
        });
        image.save(&out)?;
        println!("wrote {} ({}×{}: the host's scene | the avatar composited)", out.display(), 2 * pw, ph);
    }
    drop(ctx);
    let messages = host.close();
    for m in &messages {
        eprintln!("{m}");
    }
    if validation {
        println!("{} validation message(s)", messages.len());
    }
    Ok(())
}
