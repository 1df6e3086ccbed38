//! The avatar inside wgpu, on wgpu's own Vulkan device, under the validation layer (with
//! synchronization validation): wgpu draws a floor and a box between the camera and one eye,
//! the engine renders the avatar behind wgpu's depth into wgpu's command encoder, and a wgpu
//! pass composites it. Checked against a CPU composite of what each side read back, against an
//! unoccluded render (the box hides the eye, nothing else changes), and for zero validation
//! messages; a canary shows the capture does see a deliberate error.

use avatar::camera::Camera;
use avatar::{Avatar, AvatarFile, Renderer};
use engine::ash::vk;
use engine::ContextOptions;
use glam::{Mat4, Vec3};
use texavatars::dataset::Dataset;
use texavatars::export::avatar::avatar_file;
use texavatars::model::TrainConfig;
use texavatars::synth::shape::{RowParam, Shape, FACE_ARC};
use texavatars::synth::SynthConfig;
use texavatars::train::Trainer;
use texavatars_wgpu_host::scene::{clip_from_camera, world_to_camera, Cuboid, Floor, Scene};
use texavatars_wgpu_host::{Compositor, FrameOutput, HostOptions, WgpuHost, DEPTH_FAR, DEPTH_NEAR};

const SYNTH: SynthConfig = SynthConfig::thumbnail(64, 48);

/// The composite's tolerance on the `Rgba32Float` target: the pass computes
/// `a + (1 − α)·host` in float32 like the CPU, up to a fused multiply-add (half an ulp of 1).
const COMPOSITE_TOLERANCE: f32 = 1e-6;

/// The synthetic dataset and the avatar file of an untrained model on it (its Gaussians cover
/// the head), built on the engine context that borrows wgpu's device.
fn fixture(ctx: &engine::Context) -> (Dataset, AvatarFile) {
    let dir = std::env::temp_dir().join(format!("texavatars-wgpu-host-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    texavatars::synth::generate(&SYNTH, &dir).unwrap();
    let ds = texavatars::dataset::load(&dir).unwrap();
    let cfg = TrainConfig::small();
    let trainer = Trainer::new(ctx, &ds, &cfg).unwrap();
    let params = ctx.download(&trainer.model.stack.params).unwrap();
    let file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
    drop(trainer);
    let _ = std::fs::remove_dir_all(&dir);
    (ds, file)
}

/// The centre of the synthetic head's eye on its `+x` side in frame `frame`'s tracked mesh: the
/// template vertex nearest the eye's rest position (the synthetic shape's own formula), posed.
fn eye_in_frame(file: &AvatarFile, ds: &Dataset, frame: usize) -> Vec3 {
    let shape = Shape::from_seed(SYNTH.seed);
    let row = RowParam { y: shape.eye_y, k: 1.0, band: None, below: 0.0 };
    let rest = shape.point(shape.eye_x / FACE_ARC, &row);
    let (nearest, distance) = file
        .template
        .positions
        .iter()
        .enumerate()
        .map(|(i, p)| (i, Vec3::from(*p).distance(rest)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap();
    assert!(distance < 0.01, "no template vertex within 1 cm of the eye ({distance} m)");
    Vec3::from(ds.frames[frame].vertices[nearest])
}

/// The camera point `p` on the image: `(u, v)` pixels.
fn project(c: &Camera, p: Vec3) -> (f32, f32) {
    (c.fx * p.x / p.z + c.cx, c.fy * p.y / p.z + c.cy)
}

/// The host's scene for `camera`: a box facing the camera 60 % of the way to the eye, covering
/// ±2 cm around it at the eye's depth (the eye opening is ±1.35 cm wide, the other eye 6 cm
/// away), and a floor 5 cm below the lowest vertex of the frame. Returns the scene and the box's
/// far view depth.
fn host_scene(camera: &Camera, eye_world: Vec3, vertices: &[[f32; 3]]) -> (Scene, f32) {
    let view = world_to_camera(&camera.world_to_camera);
    let eye = view.transform_point3(eye_world);
    let t = 0.6;
    let half = Vec3::new(0.02 * t, 0.02 * t, 0.01);
    let cube = Cuboid::facing_camera(view, eye * t, half, Vec3::new(0.85, 0.35, 0.15));
    let lowest = vertices.iter().map(|v| v[1]).fold(f32::INFINITY, f32::min);
    let (sx, sz) = vertices.iter().fold((0.0, 0.0), |(x, z), v| (x + v[0], z + v[2]));
    let n = vertices.len() as f32;
    let floor = Floor::horizontal(lowest - 0.05, sx / n, sz / n, 1.5, 16.0, Vec3::new(0.75, 0.75, 0.7));
    (Scene { floors: vec![floor], boxes: vec![cube] }, eye.z * t + half.z)
}

fn clip_from_world(c: &Camera) -> Mat4 {
    clip_from_camera(c.fx, c.fy, c.cx, c.cy, c.width, c.height, DEPTH_NEAR, DEPTH_FAR)
        * world_to_camera(&c.world_to_camera)
}

/// `out = avatar + (1 − α)·host` on the CPU from the two read-backs; the largest difference to
/// the composited image.
fn composite_error(out: &FrameOutput, n: usize) -> f32 {
    let rgba = out.avatar_rgba.as_ref().expect("reference planes");
    let mut worst = 0.0f32;
    for p in 0..n {
        let alpha = rgba[3 * n + p];
        for c in 0..4 {
            let want = rgba[c * n + p] + (1.0 - alpha) * out.host_color[4 * p + c];
            let got = out.composited[4 * p + c];
            assert!(got.is_finite(), "pixel {p} channel {c}: {got}");
            worst = worst.max((got - want).abs());
        }
    }
    worst
}

/// Synchronization validation across command buffers and submissions as well: the layer's
/// submit-time check (`VALIDATION_CHECK_ENABLE_SYNCHRONIZATION_VALIDATION_QUEUE_SUBMIT`, off by
/// default in the 1.3.239 layer) on top of the record-time one wgpu enables. The engine's
/// commands and wgpu's are in different command buffers, so only this one sees hazards between
/// them. Set before any instance exists, once, from every test (the layer reads it at
/// `vkCreateInstance`); a `VK_LAYER_ENABLES` of the caller's own is left as it is.
fn submit_time_sync_validation() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("VK_LAYER_ENABLES").is_none() {
            std::env::set_var("VK_LAYER_ENABLES", "VALIDATION_CHECK_ENABLE_SYNCHRONIZATION_VALIDATION_QUEUE_SUBMIT");
        }
    });
}

#[test]
fn wgpu_draws_the_scene_the_engine_draws_the_avatar_behind_its_depth_and_wgpu_composites() {
    submit_time_sync_validation();
    let started = std::time::Instant::now();
    let host = WgpuHost::new(&HostOptions::validated_from_env()).unwrap();
    eprintln!("wgpu adapter: {:?}", host.adapter.get_info());
    let options = ContextOptions { noise_fill: true, ..Default::default() };
    // SAFETY: the context and everything made from it are dropped before `host` (below).
    let ctx = unsafe { host.engine_context(options) }.unwrap();
    let (ds, file) = fixture(&ctx);
    let avatar = Avatar::from_file(&ctx, file.clone()).unwrap();
    let camera = file.training_camera(&ds.cameras[0].id).unwrap();
    let (w, h) = (camera.width, camera.height);
    let n = (w * h) as usize;
    let mut renderer = Renderer::new(&ctx, &avatar, w, h).unwrap();
    let mut compositor = Compositor::new(&host, w, h).unwrap();
    let convention = Compositor::depth_convention();
    eprintln!("setup: {:.1} s", started.elapsed().as_secs_f64());

    for frame in [0, 1] {
        let input = texavatars::play::frame_input(&ds.frames[frame], &camera);
        // The avatar alone, in the engine's own submission on wgpu's queue.
        renderer.set_occlusion(None).unwrap();
        let plain = renderer.render_planes(&ctx, &avatar, &input).unwrap();

        let eye_world = eye_in_frame(&file, &ds, frame);
        let (scene, box_far) = host_scene(&camera, eye_world, &ds.frames[frame].vertices);
        compositor.set_scene(&host, clip_from_world(&camera), &scene).unwrap();
        renderer.set_occlusion(Some(convention)).unwrap();
        let out = compositor.render(&host, &ctx, &mut renderer, &avatar, &input, true).unwrap();
        let rgba = out.avatar_rgba.as_ref().unwrap();
        let depth = out.avatar_depth.as_ref().unwrap();

        // 1. The composite is the CPU's composite of what wgpu drew and what the engine rendered;
        //    the composite read the engine's planes as the engine itself reads them back.
        assert_eq!(out.host_avatar_rgba.len(), 4 * n);
        for (i, (got, want)) in out.host_avatar_rgba.iter().zip(rgba).enumerate() {
            assert_eq!(got.to_bits(), want.to_bits(), "frame {frame}: wgpu's copy of the avatar differs at {i}");
        }
        let error = composite_error(&out, n);
        assert!(error <= COMPOSITE_TOLERANCE, "frame {frame}: composite off by {error}");

        // 2. The box: the pixels whose host depth is the box's hide the avatar completely; they
        //    cover the eye, where the unoccluded avatar is opaque.
        let host_z: Vec<f64> = out.host_depth.iter().map(|&d| convention.view_depth(f64::from(d))).collect();
        let boxed: Vec<usize> = (0..n).filter(|&p| host_z[p] <= f64::from(box_far) + 1e-4).collect();
        let view = world_to_camera(&camera.world_to_camera);
        let (u, v) = project(&camera, view.transform_point3(eye_world));
        let eye_pixel = v as usize * w as usize + u as usize;
        assert!(boxed.contains(&eye_pixel), "frame {frame}: the box does not cover the eye at ({u}, {v})");
        let covered: f32 = boxed.iter().map(|&p| plain.rgba[3 * n + p]).sum();
        assert!(boxed.len() >= 20, "frame {frame}: the box covers {} pixels", boxed.len());
        assert!(
            covered > 0.9 * boxed.len() as f32,
            "frame {frame}: the face under the box is not opaque (alpha sum {covered} over {} pixels)",
            boxed.len()
        );
        for &p in &boxed {
            assert_eq!(rgba[3 * n + p], 0.0, "frame {frame}: pixel {p} shows the avatar through the box");
            for c in 0..4 {
                assert_eq!(out.composited[4 * p + c], out.host_color[4 * p + c], "frame {frame}: pixel {p}");
            }
        }

        // 3. Everywhere else the avatar is exactly its unoccluded render (the floor lies behind
        //    it), and it is in front of the host surface it is drawn over.
        let mut over_floor = 0;
        for p in (0..n).filter(|p| !boxed.contains(p)) {
            for c in 0..4 {
                let (got, want) = (rgba[c * n + p], plain.rgba[c * n + p]);
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "frame {frame}: pixel {p} plane {c} changed: {got} vs {want}"
                );
            }
            if rgba[3 * n + p] > 0.0 {
                assert!(
                    f64::from(depth[p]) < host_z[p],
                    "frame {frame}: pixel {p}: avatar depth {} behind the host's {}",
                    depth[p],
                    host_z[p]
                );
                over_floor += usize::from(out.host_depth[p] < 1.0);
            }
        }
        eprintln!(
            "frame {frame}: composite max abs {error:e}; box {} px (unoccluded alpha sum {covered:.2}); \
             avatar over the floor at {over_floor} px; {} recording(s)",
            boxed.len(),
            out.attempts
        );
    }

    drop((renderer, compositor, avatar, ctx));
    let messages = host.close();
    let text: Vec<String> = messages.iter().map(ToString::to_string).collect();
    assert!(messages.is_empty(), "{} validation message(s):\n{}", messages.len(), text.join("\n"));
    eprintln!("total: {:.1} s", started.elapsed().as_secs_f64());
}

/// The capture sees what the layer says: a barrier naming an access its stage cannot make
/// (checked when recorded), a write in one command buffer that a later command buffer reads with
/// no barrier between (checked at `vkQueueSubmit`, by the submit-time synchronization check), and
/// an object left when `WgpuHost::close` destroys the device.
#[test]
fn the_capture_sees_deliberate_errors() {
    submit_time_sync_validation();
    let host = WgpuHost::new(&HostOptions::validated_from_env()).unwrap();
    // SAFETY: the context is dropped before `host`.
    let ctx = unsafe { host.engine_context(ContextOptions::default()) }.unwrap();
    let usage = wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
    let source = host.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("written raw"),
        size: 256,
        usage,
        mapped_at_creation: true,
    });
    source.unmap();
    let target = host.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("copied by wgpu"),
        size: 256,
        usage,
        mapped_at_creation: false,
    });
    // SAFETY: `source` outlives every use of the handle (the submissions are waited below).
    let raw = unsafe { WgpuHost::raw_buffer(&source) }.unwrap();
    let raw_encoder = |bad_barrier: bool| {
        let mut encoder = host.device.create_command_encoder(&Default::default());
        // SAFETY: records into wgpu's open command buffer; nothing else uses the encoder.
        unsafe {
            encoder.as_hal_mut::<wgpu::hal::api::Vulkan, _, _>(|hal| {
                let cmd = hal.unwrap().raw_handle();
                if bad_barrier {
                    // Wrong: the transfer stage does not write through shaders (VUID 02815).
                    let barrier = vk::MemoryBarrier::default()
                        .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                        .dst_access_mask(vk::AccessFlags::SHADER_READ);
                    ctx.raw_device().cmd_pipeline_barrier(
                        cmd,
                        vk::PipelineStageFlags::TRANSFER,
                        vk::PipelineStageFlags::COMPUTE_SHADER,
                        vk::DependencyFlags::empty(),
                        &[barrier],
                        &[],
                        &[],
                    );
                } else {
                    ctx.raw_device().cmd_fill_buffer(cmd, raw, 0, 256, 7);
                }
            })
        };
        encoder.finish()
    };
    drop(raw_encoder(true));
    let recorded = host.take_validation_messages();
    assert!(
        recorded.iter().any(|m| m.severity == "ERROR" && m.id.contains("vkCmdPipelineBarrier")),
        "the capture missed the bad barrier; it has: {recorded:?}"
    );
    // The first round's read is ordered by wgpu's own barrier (the buffer's first use after its
    // initialization); the second's by nothing.
    for _ in 0..2 {
        let mut copy = host.device.create_command_encoder(&Default::default());
        copy.copy_buffer_to_buffer(&source, 0, &target, 0, None);
        let index = host.queue.submit([raw_encoder(false), copy.finish()]).unwrap();
        host.device.poll(wgpu::PollType::Wait { submission_index: Some(index), timeout: None }).unwrap();
    }
    // A buffer left for the device's destruction: `close` destroys the device before it takes
    // the messages, so the layer's report of the leak is among them.
    let info = vk::BufferCreateInfo::default().size(64).usage(vk::BufferUsageFlags::TRANSFER_DST);
    // SAFETY: a valid create info on the borrowed device; the buffer is deliberately never
    // destroyed (it has no memory, and nothing uses it).
    let _leaked = unsafe { ctx.raw_device().create_buffer(&info, None) }.unwrap();
    drop((source, target, ctx));
    let messages = host.close();
    assert!(
        messages.iter().any(|m| m.id == "SYNC-HAZARD-READ-AFTER-WRITE" && m.text.contains("vkQueueSubmit")),
        "the capture missed the hazard between command buffers; it has: {messages:?}"
    );
    assert!(
        messages.iter().any(|m| m.id.contains("vkDestroyDevice")),
        "the capture missed the buffer left at the device's destruction; it has: {messages:?}"
    );
}
