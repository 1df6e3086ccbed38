//! Perceptual-metric benchmarks at the paper's image size, 550×802 (3 channels): LPIPS-VGG
//! evaluation (two VGG16 forward passes through relu5_3, taps, reduction) and the pyramid
//! perceptual loss forward + backward (four scales, VGG16 through relu5_1 for both images,
//! the input adjoint for the image). GPU timestamps, median/min/max over the repetitions.
//! Needs the VGG16 weights (`scripts/provision_vgg16.sh`).
//!
//! `cargo bench -p texavatars-benches --bench perceptual` → `target/bench/perceptual.json`
//! (`PERCEPTUAL_BENCH_REPS`, default 3: a VGG16 pass at this size is ~140 GMAC, minutes on a
//! CPU driver; `PERCEPTUAL_BENCH_SIZE=HxW` measures another size, `PERCEPTUAL_BENCH_WARMUP`
//! (default 1) sets the untimed runs, `PERCEPTUAL_BENCH_ONLY=lpips|perceptual` one case). Under `cargo test` it runs
//! once at small sizes (the perceptual loss needs 128×128 at least).

use engine::kernels::nn::layer::at;
use engine::kernels::perceptual::lpips::Lpips;
use engine::kernels::perceptual::pyramid::PerceptualLoss;
use engine::kernels::perceptual::weights::VggWeights;
use engine::kernels::perceptual::ImageGrad;
use engine::{Buffer, Context, MemoryKind, SplitMix64};
use serde_json::json;
use texavatars_benches::{device_json, full_run, gpu_times, write_report, Stats};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let ctx = Context::headless()?;
    let reps =
        if full { std::env::var("PERCEPTUAL_BENCH_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(3) } else { 1 };
    let env = |name: &str| std::env::var(name).ok();
    let warmup = if full { env("PERCEPTUAL_BENCH_WARMUP").and_then(|v| v.parse().ok()).unwrap_or(1) } else { 0 };
    let only = env("PERCEPTUAL_BENCH_ONLY");
    let weights = VggWeights::load(&VggWeights::default_path())?;
    println!("device: {}", ctx.caps().device_name);
    let lpips = Lpips::new(&ctx, &weights)?;
    let perceptual = PerceptualLoss::new(&ctx, &weights)?;
    let mut rng = SplitMix64::new(5);
    let mut results = Vec::new();
    let size = std::env::var("PERCEPTUAL_BENCH_SIZE")
        .ok()
        .and_then(|v| v.split_once('x').and_then(|(h, w)| Some((h.parse().ok()?, w.parse().ok()?))));
    let (h, w) = size.unwrap_or((802, 550));
    let cases = if full {
        vec![("lpips", h, w), ("perceptual", h, w)]
    } else {
        vec![("lpips", 16, 24), ("perceptual", 128, 136)]
    };
    for (what, height, width) in cases.into_iter().filter(|c| only.as_deref().map_or(true, |o| o == c.0)) {
        let n = 3 * height * width;
        let target_data: Vec<f32> = (0..n).map(|_| rng.range(0.0, 1.0)).collect();
        let image_data: Vec<f32> = target_data.iter().map(|&t| (t + rng.range(-0.15, 0.15)).clamp(0.0, 1.0)).collect();
        let image = Buffer::from_slice(&ctx, &image_data, MemoryKind::DeviceLocal, "image")?;
        let target = Buffer::from_slice(&ctx, &target_data, MemoryKind::DeviceLocal, "target")?;
        let value = Buffer::<f32>::new(&ctx, 1, MemoryKind::DeviceLocal, "value")?;
        let grad = Buffer::<f32>::new(&ctx, n, MemoryKind::DeviceLocal, "d_image")?;
        let (name, stats) = if what == "lpips" {
            let scratch = lpips.scratch(&ctx, height, width, false)?;
            let t = gpu_times(&ctx, warmup, reps, |rec| {
                lpips.record(rec, at(&image, 0), at(&target, 0), height, width, &scratch, at(&value, 0), None)
            })?;
            ("lpips-vgg evaluation", Stats::of(&t))
        } else {
            let scratch = perceptual.scratch(&ctx, height, width, true)?;
            let g = Some(ImageGrad { d_image: at(&grad, 0), scale: 1.0, accumulate: false });
            let t = gpu_times(&ctx, warmup, reps, |rec| {
                perceptual.record(rec, at(&image, 0), at(&target, 0), height, width, &scratch, at(&value, 0), g)
            })?;
            ("perceptual loss forward + backward", Stats::of(&t))
        };
        let v = ctx.run(|rec| rec.download(&value))?.0?.read()[0];
        println!(
            "{name:>36} {height}x{width}x3 median {:>10.2} ms  min {:>10.2}  max {:>10.2}  (value {v})",
            stats.median / 1e6,
            stats.min / 1e6,
            stats.max / 1e6
        );
        results.push(json!({ "kernel": name, "channels": 3, "height": height, "width": width, "gpu_ms": stats.json(1e-6), "reps": reps, "value": v }));
    }
    let report = json!({ "bench": "perceptual", "full_run": full, "device": device_json(&ctx), "kernels": results });
    let path = write_report(if full { "perceptual" } else { "perceptual-smoke" }, &report)?;
    println!("report: {}", path.display());
    Ok(())
}
