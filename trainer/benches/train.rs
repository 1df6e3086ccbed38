//! Training-iteration benchmark (issue 8): milliseconds per fused iteration of the `small`
//! preset at 128², 256² and the paper's 550×802 images, and of the `paper` preset (R = G =
//! 512) at 256², with the per-stage GPU breakdown from the profiler's timestamp scopes and the
//! share of wall time the host spends waiting on the fence. Prints a table and writes
//! `target/bench/train.json` (or `$BENCH_OUT_DIR/train.json`).
//!
//! `cargo bench -p texavatars --bench train`. `TRAIN_BENCH_ITERS` sets the timed iterations of
//! the small preset (default 20; the paper preset always times 2, each taking tens of seconds
//! on a CPU driver); `TRAIN_BENCH_PAPER=0` skips the paper preset, `TRAIN_BENCH_PAPER_FULL=1`
//! adds it at 550×802. The perceptual term is off in these cases (the photometric iteration of
//! the first half of a run); `TRAIN_BENCH_PERCEPTUAL=1` adds the small preset at 256² with it on
//! (the second half of a run: the VGG16 pyramid loss forward + backward inside the iteration,
//! its `loss.perceptual` share printed; needs `scripts/provision_vgg16.sh`), and with
//! `TRAIN_BENCH_PAPER_FULL=1` too the small and paper presets at 550×802 with it (tens of
//! minutes an iteration on lavapipe). Without `--bench` (under `cargo test --all-targets`) it is a smoke run:
//! the small preset at 64², 3 iterations, no report.

mod support;

use std::path::Path;
use std::time::Instant;

use engine::Context;
use serde_json::{json, Value};
use texavatars::model::TrainConfig;
use texavatars::train::Trainer;

use support::{dataset, env_u32, write_report};

struct Case {
    name: &'static str,
    preset: &'static str,
    size: (u32, u32),
    downscale: u32,
    warmup: u32,
    timed: u32,
    /// The VGG perceptual term on from the first iteration (else off).
    perceptual: bool,
}

impl Case {
    /// `preset` at `size`, one warm-up and one timed iteration at full resolution, no perceptual
    /// term: the cases below say only where they differ.
    fn new(name: &'static str, preset: &'static str, size: (u32, u32)) -> Self {
        Case { name, preset, size, downscale: 1, warmup: 1, timed: 1, perceptual: false }
    }
}

fn run_case(ctx: &Context, case: &Case, scratch: &Path) -> Value {
    let ds = texavatars::dataset::load(dataset(case.size, 8, scratch)).unwrap_or_else(|e| panic!("{e}"));
    let mut cfg = TrainConfig::preset(case.preset).expect("a known preset");
    cfg.downscale = case.downscale;
    cfg.iterations = case.warmup + case.timed;
    if case.perceptual {
        cfg.vgg_weight = 0.01;
        cfg.vgg_start = Some(1);
    } else {
        cfg.vgg_weight = 0.0;
    }
    let mut trainer = Trainer::new(ctx, &ds, &cfg).unwrap_or_else(|e| panic!("{}: {e}", case.name));
    for _ in 0..case.warmup {
        trainer.step(ctx, false).unwrap_or_else(|e| panic!("{e}"));
    }
    // Only the timed iterations in the profile and the host timing.
    ctx.profiler().reset();
    trainer.timing = Default::default();
    let t0 = Instant::now();
    for _ in 0..case.timed {
        trainer.step(ctx, false).unwrap_or_else(|e| panic!("{e}"));
    }
    let wall_ms = 1e3 * t0.elapsed().as_secs_f64() / f64::from(case.timed);
    let mut stages = ctx.profiler().stats();
    stages.sort_by(|a, b| b.total_ns.total_cmp(&a.total_ns));
    let (w, h) = trainer.data.size;
    println!(
        "{:<28} {w}x{h}  {:>9.1} ms/it  host waits {:>5.1}%  ({} Gaussians, {} parameters)",
        case.name,
        wall_ms,
        100.0 * trainer.timing.wait_share(),
        trainer.pipeline.n_gaussians(),
        trainer.model.len()
    );
    let per_it = |total_ns: f64| total_ns * 1e-6 / f64::from(case.timed);
    let perceptual_share = ctx.profiler().stats_for("loss.perceptual").map(|p| {
        let gpu_total: f64 = stages.iter().filter(|s| s.depth == 0).map(|s| s.total_ns).sum();
        (per_it(p.total_ns), p.total_ns / gpu_total.max(1.0))
    });
    if let Some((ms, share)) = perceptual_share {
        println!("    perceptual term: {ms:.1} ms/it, {:.1} % of the iteration's GPU time", 100.0 * share);
    }
    // The profiler's own table keeps the scope nesting (a stage above its kernels).
    for line in ctx.profiler().table().lines() {
        println!("    {line}");
    }
    json!({
        "case": case.name, "preset": case.preset, "image": [w, h], "timed_iterations": case.timed,
        "gaussians": trainer.pipeline.n_gaussians(), "parameters": trainer.model.len(),
        "wall_ms_per_iteration": wall_ms, "perceptual": case.perceptual,
        "perceptual_gpu_ms_per_iteration": perceptual_share.map(|p| p.0), "perceptual_share_of_gpu_time": perceptual_share.map(|p| p.1),
        "host_wait_share": trainer.timing.wait_share(),
        "host_record_ms_per_iteration": 1e3 * trainer.timing.record_s / f64::from(case.timed),
        "stages": stages.iter().map(|s| json!({ "label": &*s.label, "gpu_ms_per_iteration": per_it(s.total_ns), "count": s.count, "min_ms": s.min_ns * 1e-6 })).collect::<Vec<_>>(),
    })
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let ctx = Context::headless().unwrap_or_else(|e| panic!("{e}"));
    println!("device: {}", ctx.caps().device_name);
    let scratch = std::env::temp_dir().join(format!("texavatars-train-bench-{}", std::process::id()));
    let iters = env_u32("TRAIN_BENCH_ITERS", 20).max(1);
    let mut cases = Vec::new();
    if full {
        cases.push(Case {
            downscale: 2,
            warmup: 3,
            timed: iters,
            ..Case::new("small, 128² (256² /2)", "small", (256, 256))
        });
        cases.push(Case { warmup: 3, timed: iters, ..Case::new("small, 256²", "small", (256, 256)) });
        cases.push(Case { warmup: 2, timed: iters.div_ceil(2), ..Case::new("small, 550×802", "small", (550, 802)) });
        let (paper, paper_full, perceptual) = (
            env_u32("TRAIN_BENCH_PAPER", 1) != 0,
            env_u32("TRAIN_BENCH_PAPER_FULL", 0) != 0,
            env_u32("TRAIN_BENCH_PERCEPTUAL", 0) != 0,
        );
        if perceptual {
            cases.push(Case { perceptual: true, ..Case::new("small, 256², perceptual", "small", (256, 256)) });
        }
        if perceptual && paper_full {
            cases.push(Case { perceptual: true, ..Case::new("small, 550×802, perceptual", "small", (550, 802)) });
        }
        if paper {
            cases.push(Case { timed: 2, ..Case::new("paper, 256²", "paper", (256, 256)) });
        }
        if paper_full {
            cases.push(Case { timed: 2, ..Case::new("paper, 550×802", "paper", (550, 802)) });
            if perceptual {
                cases.push(Case {
                    timed: 2,
                    perceptual: true,
                    ..Case::new("paper, 550×802, perceptual", "paper", (550, 802))
                });
            }
        }
    } else {
        cases.push(Case { timed: 3, ..Case::new("smoke: small, 64²", "small", (64, 64)) });
    }
    let results: Vec<Value> = cases.iter().map(|c| run_case(&ctx, c, &scratch)).collect();
    let _ = std::fs::remove_dir_all(&scratch);
    if full {
        let report = json!({ "bench": "train", "device": ctx.caps().device_name, "cases": results });
        write_report("train", &report);
    }
}
