//! Runtime benchmark (issue 18): frames per second of the forward-only renderer
//! (`avatar::Renderer`, its own submission per frame, host wall time from record to image in
//! host memory), for the `small` and `paper` presets at 256², 512² and 550×802, split into
//! decoders, lift + sample (`texel` + `sample`) and splatting (`splat.*`) from the GPU
//! timestamps, and its GPU memory beside a trainer's of the same configuration and images.
//! The avatars are freshly initialized (speed does not depend on the trained values).
//! Prints a table and writes `target/bench/runtime.json` (or `$BENCH_OUT_DIR/runtime.json`).
//!
//! `cargo bench -p texavatars --bench runtime`. `RUNTIME_BENCH_FRAMES` sets the timed frames of
//! the small preset (default 10; the paper preset times 2). `RUNTIME_BENCH_PAPER=0` skips the
//! paper preset. Without `--bench` (under `cargo test --all-targets`) it is a smoke run: the
//! small preset at 64², 2 frames, no report.

mod support;

use std::path::{Path, PathBuf};
use std::time::Instant;

use avatar::{Avatar, Renderer};
use engine::Context;
use serde_json::{json, Value};
use texavatars::export::avatar::avatar_file;
use texavatars::model::TrainConfig;
use texavatars::play::frame_input;
use texavatars::train::Trainer;

use support::{dataset, env_u32};

const MIB: f64 = (1u64 << 20) as f64;

fn run_case(ctx: &Context, preset: &str, size: (u32, u32), frames: u32, scratch: &Path) -> Value {
    let ds = texavatars::dataset::load(dataset(size, 2, scratch)).unwrap_or_else(|e| panic!("{e}"));
    let cfg = TrainConfig { vgg_weight: 0.0, ..TrainConfig::preset(preset).expect("a known preset") };
    ctx.wait_idle().unwrap();
    let before = ctx.allocated_bytes();
    let trainer = Trainer::new(ctx, &ds, &cfg).unwrap_or_else(|e| panic!("{preset}: {e}"));
    let trainer_bytes = ctx.allocated_bytes() - before;
    let params = ctx.download(&trainer.model.stack.params).unwrap();
    let file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
    drop(trainer);
    ctx.wait_idle().unwrap();

    let before = ctx.allocated_bytes();
    let avatar = Avatar::from_file(ctx, file).unwrap();
    let mut renderer = Renderer::new(ctx, &avatar, size.0, size.1).unwrap();
    let runtime_bytes = ctx.allocated_bytes() - before;
    let camera = avatar.file().training_camera(&ds.cameras[0].id).unwrap();
    let render = |renderer: &mut Renderer, f: usize| {
        let input = frame_input(&ds.frames[f % ds.frames.len()], &camera);
        renderer.render(ctx, &avatar, &input).unwrap_or_else(|e| panic!("{e}"))
    };
    render(&mut renderer, 0);
    ctx.profiler().reset();
    let t0 = Instant::now();
    for f in 0..frames as usize {
        render(&mut renderer, f + 1);
    }
    let wall_ms = 1e3 * t0.elapsed().as_secs_f64() / f64::from(frames);
    let profiler = ctx.profiler();
    let per_frame = |total_ns: f64| total_ns * 1e-6 / f64::from(frames);
    let stage = |prefix: &str| {
        profiler.stats().iter().filter(|s| s.depth == 0 && s.label.starts_with(prefix)).map(|s| s.total_ns).sum::<f64>()
    };
    let (decoders, lift_sample, splat) =
        (per_frame(stage("decoders")), per_frame(stage("texel") + stage("sample")), per_frame(stage("splat.")));
    println!(
        "{preset:<6} {:>4}x{:<4} {:>8.1} ms/frame {:>7.2} fps   GPU: decoders {decoders:>8.1}  lift+sample {lift_sample:>6.1}  splat {splat:>7.1} ms   memory {:>7.1} MiB (trainer {:>7.1} MiB)",
        size.0,
        size.1,
        wall_ms,
        1e3 / wall_ms,
        runtime_bytes as f64 / MIB,
        trainer_bytes as f64 / MIB
    );
    json!({
        "preset": preset, "image": [size.0, size.1], "timed_frames": frames, "gaussians": avatar.gaussians(),
        "wall_ms_per_frame": wall_ms, "fps": 1e3 / wall_ms,
        "gpu_ms_per_frame": { "decoders": decoders, "lift_and_sample": lift_sample, "splatting": splat },
        "runtime_gpu_bytes": runtime_bytes, "trainer_gpu_bytes": trainer_bytes,
    })
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let ctx = Context::headless().unwrap_or_else(|e| panic!("{e}"));
    println!("device: {}", ctx.caps().device_name);
    let scratch = std::env::temp_dir().join(format!("texavatars-runtime-bench-{}", std::process::id()));
    if !full {
        run_case(&ctx, "small", (64, 64), 2, &scratch);
        let _ = std::fs::remove_dir_all(&scratch);
        return;
    }
    let frames = env_u32("RUNTIME_BENCH_FRAMES", 10).max(1);
    let mut cases = Vec::new();
    for size in [(256, 256), (512, 512), (550, 802)] {
        cases.push(run_case(&ctx, "small", size, frames, &scratch));
    }
    if env_u32("RUNTIME_BENCH_PAPER", 1) != 0 {
        for size in [(256, 256), (512, 512), (550, 802)] {
            cases.push(run_case(&ctx, "paper", size, 2, &scratch));
        }
    }
    let report = json!({ "bench": "runtime", "device": ctx.caps().device_name, "cases": cases });
    let dir = std::env::var_os("BENCH_OUT_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/bench"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("runtime.json");
    texavatars::write_atomic(&path, serde_json::to_string_pretty(&report).unwrap().as_bytes()).unwrap();
    println!("report: {}", path.display());
    let _ = std::fs::remove_dir_all(&scratch);
}
