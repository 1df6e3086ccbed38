//! Runtime benchmark (issue 18): frames per second of the forward-only renderer
//! (`avatar::Renderer`, its own submission per frame, host wall time from record to image in
//! host memory), for the `small` and `paper` presets at 256², 512² and 550×802, split into
//! decoders, lift + sample (`texel` + `sample`) and splatting (`splat.*`) from the GPU
//! timestamps, and its GPU memory beside a trainer's of the same configuration and images.
//! The avatars are freshly initialized (speed does not depend on the trained values). Each case
//! also renders the same frames driven by FLAME parameters (`Renderer::render_driven`) through a
//! random model of FLAME's size (300 shape + 100 expression components) on the case's template,
//! and reports the GPU skinning's own time and the frame's wall time beside the tracked one.
//! Prints a table and writes `target/bench/runtime.json` (or `$BENCH_OUT_DIR/runtime.json`).
//!
//! `cargo bench -p texavatars --bench runtime`. `RUNTIME_BENCH_FRAMES` sets the timed frames of
//! the small preset (default 10; the paper preset times 2). `RUNTIME_BENCH_PAPER=0` skips the
//! paper preset. Without `--bench` (under `cargo test --all-targets`) it is a smoke run: the
//! small preset at 64², 2 frames, no report.

mod support;

use std::path::{Path, PathBuf};
use std::time::Instant;

use avatar::template::Template;
use avatar::{Avatar, DrivenInput, FlameDrive, Renderer};
use engine::{Context, SplitMix64};
use serde_json::{json, Value};
use texavatars::export::avatar::avatar_file;
use texavatars::flame::{FlameFile, FlameFrame, FlameIdentity, FlameModel, Topology};
use texavatars::model::TrainConfig;
use texavatars::play::frame_input;
use texavatars::train::Trainer;

use support::{dataset, env_u32, write_report};

const MIB: f64 = (1u64 << 20) as f64;

/// A FLAME-structured model of FLAME's component counts on `t` (random blendshapes, joints
/// regressed from every fifth vertex, random convex skinning weights): FLAME itself does not ship,
/// and the kernel's cost depends on the sizes only.
fn flame_sized_model(t: &Template) -> FlameFile {
    let (nv, n_shape, n_expr) = (t.positions.len(), 300, 100);
    let mut rng = SplitMix64::new(18);
    let mut noise =
        |n: usize, scale: f64| -> Vec<f64> { (0..n).map(|_| scale * (f64::from(rng.f32()) - 0.5)).collect() };
    let mut j_regressor = vec![0.0; 5 * nv];
    for v in 0..nv {
        j_regressor[(v % 5) * nv + v] = 1.0 / nv.div_ceil(5) as f64;
    }
    let weights: Vec<f64> = noise(5 * nv, 1.0)
        .chunks_exact(5)
        .flat_map(|w| {
            let w: Vec<f64> = w.iter().map(|x| x.abs() + 0.05).collect();
            let sum: f64 = w.iter().sum();
            w.into_iter().map(move |x| x / sum)
        })
        .collect();
    let model = FlameModel {
        v_template: t.positions.iter().map(|p| p.map(f64::from)).collect(),
        shapedirs: noise(nv * 3 * (n_shape + n_expr), 1e-3),
        n_shape,
        n_expr,
        posedirs: noise(36 * nv * 3, 1e-3),
        j_regressor,
        weights,
    };
    FlameFile {
        path: PathBuf::from("a random FLAME-sized model"),
        model,
        topology: Topology { faces: t.faces.clone(), uvs: None },
    }
}

/// The mean wall time in ms of `frames` calls of `render` on frames 1..=frames, after one on
/// frame 0 that pays the first-use costs and is left out of the profiler's stats too.
fn wall_ms_per_frame(ctx: &Context, frames: u32, mut render: impl FnMut(usize)) -> f64 {
    render(0);
    ctx.profiler().reset();
    let t0 = Instant::now();
    for f in 0..frames as usize {
        render(f + 1);
    }
    1e3 * t0.elapsed().as_secs_f64() / f64::from(frames)
}

fn run_case(ctx: &Context, preset: &str, size: (u32, u32), frames: u32, scratch: &Path) -> Value {
    let ds = texavatars::dataset::load(dataset(size, 2, scratch)).unwrap_or_else(|e| panic!("{e}"));
    let cfg = TrainConfig { vgg_weight: 0.0, ..TrainConfig::preset(preset).expect("a known preset") };
    ctx.wait_idle().unwrap();
    let before = ctx.allocated_bytes();
    let trainer = Trainer::new(ctx, &ds, &cfg).unwrap_or_else(|e| panic!("{preset}: {e}"));
    let trainer_bytes = ctx.allocated_bytes() - before;
    let params = ctx.download(&trainer.model.stack.params).unwrap();
    let mut file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
    file.flame = Some(FlameIdentity { shape: vec![0.5; 300], static_offset: None });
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
    let wall_ms = wall_ms_per_frame(ctx, frames, |f| {
        render(&mut renderer, f);
    });
    let profiler = ctx.profiler();
    let per_frame = |total_ns: f64| total_ns * 1e-6 / f64::from(frames);
    let stage = |prefix: &str| {
        profiler.stats().iter().filter(|s| s.depth == 0 && s.label.starts_with(prefix)).map(|s| s.total_ns).sum::<f64>()
    };
    let (decoders, lift_sample, splat) =
        (per_frame(stage("decoders")), per_frame(stage("texel") + stage("sample")), per_frame(stage("splat.")));
    // The profiler's guard must be released before the next submission records into it.
    drop(profiler);

    // The same frames posed by FLAME parameters, skinned on the GPU inside each frame's recording.
    let drive = FlameDrive::new(ctx, &avatar, &flame_sized_model(&avatar.file().template)).unwrap();
    let driven: Vec<FlameFrame> =
        ds.frames.iter().map(|f| FlameFrame::from_codes(&f.expression, &f.pose, [0.0, 0.0, 0.0])).collect();
    let render_driven = |renderer: &mut Renderer, f: usize| {
        let input = DrivenInput { flame: &driven[f % driven.len()], emotion: &[], camera: &camera };
        renderer.render_driven(ctx, &avatar, &drive, &input).unwrap_or_else(|e| panic!("{e}"))
    };
    let driven_wall_ms = wall_ms_per_frame(ctx, frames, |f| {
        render_driven(&mut renderer, f);
    });
    let skinning: f64 = ctx.profiler().stats().iter().filter(|s| &*s.label == "flame").map(|s| s.total_ns).sum::<f64>();
    let skinning = per_frame(skinning);
    println!(
        "{preset:<6} {:>4}x{:<4} {:>8.1} ms/frame {:>7.2} fps   GPU: decoders {decoders:>8.1}  lift+sample {lift_sample:>6.1}  splat {splat:>7.1} ms   memory {:>7.1} MiB (trainer {:>7.1} MiB)   FLAME-driven {driven_wall_ms:>8.1} ms/frame, skinning {skinning:.2} ms ({} vertices)",
        size.0,
        size.1,
        wall_ms,
        1e3 / wall_ms,
        runtime_bytes as f64 / MIB,
        trainer_bytes as f64 / MIB,
        drive.vertices()
    );
    json!({
        "preset": preset, "image": [size.0, size.1], "timed_frames": frames, "gaussians": avatar.gaussians(),
        "wall_ms_per_frame": wall_ms, "fps": 1e3 / wall_ms,
        "gpu_ms_per_frame": { "decoders": decoders, "lift_and_sample": lift_sample, "splatting": splat },
        "runtime_gpu_bytes": runtime_bytes, "trainer_gpu_bytes": trainer_bytes,
        "flame_driven": { "wall_ms_per_frame": driven_wall_ms, "gpu_skinning_ms_per_frame": skinning,
                          "vertices": drive.vertices(), "shape_components": 300, "expression_components": 100 },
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
    write_report("runtime", &report);
    let _ = std::fs::remove_dir_all(&scratch);
}
