//! Host-frame benchmark (issue 33): a scene of K = 1, 2, 4 avatars at 512² rendered through one
//! projection, binning, sort and rasterization ([`avatar::Scene`], its own submission per
//! frame), each avatar placed side by side and shrunk so all stay in view. Per K: host wall ms
//! per frame and GPU ms per stage from the timestamps (decoders, lift + sample, placement,
//! gather, splatting, composite), the decoders' ms per avatar (whether running them back to
//! back leaves per-avatar overhead that batching would save), and one renderer's frame (K = 1
//! through a `Renderer`, behind a host depth and without) for comparison. Then renderer creation:
//! the first on a fresh context, a second of the same avatar on it (pipelines shared), and the
//! first on another fresh context after loading the first context's saved pipeline cache.
//! Prints a table and writes `target/bench/scene.json` (or `$BENCH_OUT_DIR/scene.json`).
//!
//! `cargo bench -p texavatars --bench scene`. `SCENE_BENCH_FRAMES` sets the timed frames
//! (default 5), `SCENE_BENCH_SIZE` the image side (512). Without `--bench` (under `cargo test
//! --all-targets`) it is a smoke run: K = 2 at 64², 1 frame, no report.

mod support;

use std::time::Instant;

use avatar::{Avatar, AvatarFile, DepthConvention, Member, Placement, Pose, Renderer, Scene};
use engine::Context;
use serde_json::{json, Value};
use texavatars::export::avatar::avatar_file;
use texavatars::model::TrainConfig;
use texavatars::play::frame_input;
use texavatars::train::Trainer;

use support::{dataset, env_u32, write_report};

fn stage_ms(ctx: &Context, prefix: &str, frames: u32) -> f64 {
    let total: f64 =
        ctx.profiler().stats().iter().filter(|s| s.depth == 0 && s.label.starts_with(prefix)).map(|s| s.total_ns).sum();
    total * 1e-6 / f64::from(frames)
}

fn stages(ctx: &Context, frames: u32) -> Value {
    json!({
        "inputs": stage_ms(ctx, "inputs", frames),
        "decoders": stage_ms(ctx, "decoders", frames),
        "lift_and_sample": stage_ms(ctx, "texel", frames) + stage_ms(ctx, "sample", frames),
        "place": stage_ms(ctx, "place", frames),
        "gather": stage_ms(ctx, "scene.gather", frames),
        "splatting": stage_ms(ctx, "splat.", frames),
        "composite": stage_ms(ctx, "composite", frames),
    })
}

/// Side by side along x, shrunk so `k` heads fit the view.
fn placement(i: usize, k: usize) -> Placement {
    let scale = 1.0 / k as f32;
    let x = (i as f32 + 0.5) / k as f32 - 0.5;
    Placement { scale, translation: [0.2 * x, 0.0, 0.0], ..Placement::IDENTITY }
}

fn scene_case(
    ctx: &Context,
    file: &AvatarFile,
    ds: &texavatars::dataset::Dataset,
    k: usize,
    side: u32,
    frames: u32,
) -> Value {
    let avatar = Avatar::from_file(ctx, file.clone()).unwrap();
    let camera = file.training_camera(&ds.cameras[0].id).unwrap();
    let camera = avatar::camera::Camera { width: side, height: side, ..scaled(&camera, side) };
    let mut renderers: Vec<Renderer> = (0..k).map(|_| Renderer::new(ctx, &avatar, side, side).unwrap()).collect();
    for (i, r) in renderers.iter_mut().enumerate() {
        r.set_placement(placement(i, k)).unwrap();
    }
    let mut scene = Scene::new(ctx, side, side, k * avatar.gaussians(), 8.0, file.background).unwrap();
    let fr = &ds.frames[0];
    let pose =
        Pose::Tracked { vertices: &fr.vertices, expression: &fr.expression, pose: &fr.pose, emotion: &fr.emotion };
    let mut render = |renderers: &mut [Renderer]| {
        let mut members: Vec<Member> =
            renderers.iter_mut().map(|renderer| Member { avatar: &avatar, renderer, pose }).collect();
        scene.render(ctx, &camera, &mut members).unwrap_or_else(|e| panic!("{e}"));
    };
    render(&mut renderers);
    ctx.profiler().reset();
    let t0 = Instant::now();
    for _ in 0..frames {
        render(&mut renderers);
    }
    let wall_ms = 1e3 * t0.elapsed().as_secs_f64() / f64::from(frames);
    let stages = stages(ctx, frames);
    let decoders_per_avatar = stages["decoders"].as_f64().unwrap() / k as f64;
    println!("K = {k}  {side}²  {:>8.1} ms/frame  GPU {stages}  decoders/avatar {decoders_per_avatar:.1} ms", wall_ms);
    json!({ "avatars": k, "image": [side, side], "gaussians": k * avatar.gaussians(), "timed_frames": frames,
            "wall_ms_per_frame": wall_ms, "gpu_ms_per_frame": stages, "decoders_ms_per_avatar": decoders_per_avatar })
}

/// `c`'s intrinsics at a `side × side` image (the rule of `avatar::camera::project_camera`).
fn scaled(c: &avatar::camera::Camera, side: u32) -> avatar::camera::Camera {
    let (sx, sy) = (side as f32 / c.width as f32, side as f32 / c.height as f32);
    avatar::camera::Camera { fx: c.fx * sx, fy: c.fy * sy, cx: c.cx * sx, cy: c.cy * sy, ..c.clone() }
}

fn renderer_case(ctx: &Context, file: &AvatarFile, ds: &texavatars::dataset::Dataset, side: u32, frames: u32) -> Value {
    let avatar = Avatar::from_file(ctx, file.clone()).unwrap();
    let camera = scaled(&file.training_camera(&ds.cameras[0].id).unwrap(), side);
    let camera = avatar::camera::Camera { width: side, height: side, ..camera };
    let mut r = Renderer::new(ctx, &avatar, side, side).unwrap();
    let input = frame_input(&ds.frames[0], &camera);
    let time = |r: &mut Renderer| {
        r.render(ctx, &avatar, &input).unwrap();
        let t0 = Instant::now();
        for _ in 0..frames {
            r.render(ctx, &avatar, &input).unwrap();
        }
        1e3 * t0.elapsed().as_secs_f64() / f64::from(frames)
    };
    let plain = time(&mut r);
    let mut rec = ctx.recorder().unwrap();
    r.record_host_depth(&mut rec, &vec![0.5; (side * side) as usize]).unwrap();
    ctx.submit(rec).unwrap().wait().unwrap();
    r.set_occlusion(Some(DepthConvention::Perspective { near: 0.05, far: 20.0, reversed: true })).unwrap();
    let occluded = time(&mut r);
    println!("one renderer {side}²: {plain:.1} ms/frame, behind a host depth {occluded:.1} ms/frame");
    json!({ "image": [side, side], "wall_ms_per_frame": plain, "behind_host_depth_wall_ms_per_frame": occluded })
}

fn creation(file: &AvatarFile, side: u32) -> Value {
    let timed = |ctx: &Context, avatar: &Avatar| {
        let t0 = Instant::now();
        let r = Renderer::new(ctx, avatar, side, side).unwrap();
        (1e3 * t0.elapsed().as_secs_f64(), r)
    };
    let first_ctx = Context::headless().unwrap();
    let avatar = Avatar::from_file(&first_ctx, file.clone()).unwrap();
    let (first, _r1) = timed(&first_ctx, &avatar);
    let (second, _r2) = timed(&first_ctx, &avatar);
    let cache = first_ctx.pipeline_cache_data().unwrap();
    let cold_ctx = Context::headless().unwrap();
    let cold_avatar = Avatar::from_file(&cold_ctx, file.clone()).unwrap();
    let (fresh, _r3) = timed(&cold_ctx, &cold_avatar);
    let cached_ctx = Context::headless().unwrap();
    let loaded = cached_ctx.load_pipeline_cache(&cache).unwrap();
    let cached_avatar = Avatar::from_file(&cached_ctx, file.clone()).unwrap();
    let (with_cache, _r4) = timed(&cached_ctx, &cached_avatar);
    println!(
        "renderer creation {side}²: first {first:.0} ms, second on the same context {second:.0} ms, first on a fresh \
         context {fresh:.0} ms, with the saved pipeline cache ({} bytes, loaded: {loaded}) {with_cache:.0} ms",
        cache.len()
    );
    json!({ "image": [side, side], "first_ms": first, "second_same_context_ms": second, "fresh_context_ms": fresh,
            "fresh_context_with_saved_cache_ms": with_cache, "pipeline_cache_bytes": cache.len(), "cache_loaded": loaded })
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let ctx = Context::headless().unwrap_or_else(|e| panic!("{e}"));
    println!("device: {}", ctx.caps().device_name);
    let scratch = std::env::temp_dir().join(format!("texavatars-scene-bench-{}", std::process::id()));
    let ds = texavatars::dataset::load(dataset((256, 256), 2, &scratch)).unwrap_or_else(|e| panic!("{e}"));
    let cfg = TrainConfig { vgg_weight: 0.0, ..TrainConfig::small() };
    let trainer = Trainer::new(&ctx, &ds, &cfg).unwrap_or_else(|e| panic!("{e}"));
    let params = ctx.download(&trainer.model.stack.params).unwrap();
    let file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
    drop(trainer);
    if !full {
        scene_case(&ctx, &file, &ds, 2, 64, 1);
        let _ = std::fs::remove_dir_all(&scratch);
        return;
    }
    let (frames, side) = (env_u32("SCENE_BENCH_FRAMES", 5).max(1), env_u32("SCENE_BENCH_SIZE", 512).max(16));
    let scenes: Vec<Value> = [1, 2, 4].into_iter().map(|k| scene_case(&ctx, &file, &ds, k, side, frames)).collect();
    let renderer = renderer_case(&ctx, &file, &ds, side, frames);
    drop(ctx);
    let creation = creation(&file, side);
    let report = json!({
        "bench": "scene", "device": Context::headless().unwrap().caps().device_name,
        "scenes": scenes, "renderer": renderer, "creation": creation,
    });
    write_report("scene", &report);
    let _ = std::fs::remove_dir_all(&scratch);
}
