//! Perceptual-metric benchmarks at the paper's image size, 550×802 (3 channels): LPIPS-VGG
//! evaluation (two VGG16 forward passes through relu5_3, taps, reduction) and the pyramid
//! perceptual loss forward + backward (four scales, VGG16 through relu5_1 for both images,
//! the input adjoint for the image). GPU timestamps, median/min/max over the repetitions; the
//! VGG16 convs' GFLOP/s (`2·MACs`, the input adjoint counted as many MACs as the forward pass)
//! per case and per conv (summed over the case's passes through it), as a fraction of the FP32
//! FMA rate the probe ([`engine::kernels::probe`]) measures just before and just after each case
//! (their mean: a shared machine's load moves both alike). Needs the VGG16 weights
//! (`scripts/provision_vgg16.sh`).
//!
//! `cargo bench -p texavatars-benches --bench perceptual` → `target/bench/perceptual.json`
//! (`PERCEPTUAL_BENCH_REPS`, default 3: a VGG16 pass at this size is ~140 GMAC, minutes on a
//! CPU driver; `PERCEPTUAL_BENCH_SIZE=HxW` measures another size, `PERCEPTUAL_BENCH_WARMUP`
//! (default 1) sets the untimed runs, `PERCEPTUAL_BENCH_ONLY=lpips|perceptual` one case). Under `cargo test` it runs
//! once at small sizes (the perceptual loss needs 128×128 at least).

use std::collections::BTreeMap;

use engine::kernels::nn::layer::at;
use engine::kernels::perceptual::lpips::Lpips;
use engine::kernels::perceptual::pyramid::{PerceptualLoss, SCALES};
use engine::kernels::perceptual::vgg::{conv_macs, op_shapes, ops_through, Op, VGG16_OPS};
use engine::kernels::perceptual::weights::VggWeights;
use engine::kernels::perceptual::{ImageGrad, ImagePair, LossOut};
use engine::{Buffer, Context, MemoryKind, Recorder, SplitMix64};
use serde_json::json;
use texavatars_benches::{device_json, full_run, measured_fma_peak_gflops, write_report, Stats};

/// `(conv, MACs)` of every conv pass of a case: `passes` forward passes and `adjoints` input
/// adjoints through `last_conv` at `h × w`.
fn conv_passes(h: usize, w: usize, last_conv: usize) -> Vec<(usize, usize)> {
    op_shapes(h, w, ops_through(last_conv))
        .iter()
        .zip(VGG16_OPS)
        .filter_map(|((i, o), op)| match op {
            Op::Conv(c) => Some((c, i.0 * o.0 * o.1 * o.2 * 9)),
            Op::Pool => None,
        })
        .collect()
}

/// A case's recording.
type Body<'a> = Box<dyn FnMut(&mut Recorder) + 'a>;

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
    let lpips = &Lpips::new(&ctx, &weights)?;
    let perceptual = &PerceptualLoss::new(&ctx, &weights)?;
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
    for (what, height, width) in cases.into_iter().filter(|c| only.as_deref().is_none_or(|o| o == c.0)) {
        let n = 3 * height * width;
        let target_data: Vec<f32> = (0..n).map(|_| rng.range(0.0, 1.0)).collect();
        let image_data: Vec<f32> = target_data.iter().map(|&t| (t + rng.range(-0.15, 0.15)).clamp(0.0, 1.0)).collect();
        let image = Buffer::from_slice(&ctx, &image_data, MemoryKind::DeviceLocal, "image")?;
        let target = Buffer::from_slice(&ctx, &target_data, MemoryKind::DeviceLocal, "target")?;
        let value = Buffer::<f32>::new(&ctx, 1, MemoryKind::DeviceLocal, "value")?;
        let grad = Buffer::<f32>::new(&ctx, n, MemoryKind::DeviceLocal, "d_image")?;
        // Per conv: MACs of all its forward passes, and of its input adjoints.
        let mut macs: BTreeMap<String, usize> = BTreeMap::new();
        let mut add = |passes: Vec<(usize, usize)>, suffix: &str| {
            for (c, m) in passes {
                *macs.entry(format!("vgg16.conv{c}{suffix}")).or_default() += m;
            }
        };
        let lpips_scratch;
        let perceptual_scratch;
        let (name, mut body): (&str, Body<'_>) = if what == "lpips" {
            for _ in 0..2 {
                add(conv_passes(height, width, 12), "");
            }
            lpips_scratch = lpips.scratch(&ctx, height, width, false)?;
            let s = &lpips_scratch;
            let (image, target, value) = (&image, &target, &value);
            (
                "lpips-vgg evaluation",
                Box::new(move |rec| {
                    let images = ImagePair::new(at(image, 0), at(target, 0), height, width);
                    lpips.record(rec, images, s, LossOut::new(at(value, 0), None))
                }),
            )
        } else {
            for s in SCALES {
                let (hs, ws) = (height.div_ceil(s), width.div_ceil(s));
                for _ in 0..2 {
                    add(conv_passes(hs, ws, 10), "");
                }
                add(conv_passes(hs, ws, 10), ".backward");
            }
            perceptual_scratch = perceptual.scratch(&ctx, height, width, true)?;
            let s = &perceptual_scratch;
            let (image, target, value, grad) = (&image, &target, &value, &grad);
            (
                "perceptual loss forward + backward",
                Box::new(move |rec| {
                    let g = Some(ImageGrad { d_image: at(grad, 0), scale: 1.0, accumulate: false });
                    let images = ImagePair::new(at(image, 0), at(target, 0), height, width);
                    perceptual.record(rec, images, s, LossOut::new(at(value, 0), g))
                }),
            )
        };
        let total_macs: usize = macs.values().sum();
        let peak_before = if full { measured_fma_peak_gflops(&ctx)? } else { 1.0 };
        let mut samples: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        for rep in 0..warmup + reps {
            let mut rec = ctx.recorder()?;
            rec.scope("bench", &mut body);
            let scopes = ctx.submit(rec)?.wait()?;
            if rep >= warmup {
                let mut per_label: BTreeMap<String, f64> = BTreeMap::new();
                for s in scopes {
                    *per_label.entry(s.label.to_string()).or_default() += s.end_ns - s.start_ns;
                }
                for (label, ns) in per_label {
                    samples.entry(label).or_default().push(ns);
                }
            }
        }
        let peak_after = if full { measured_fma_peak_gflops(&ctx)? } else { 1.0 };
        let peak = 0.5 * (peak_before + peak_after);
        let stats = Stats::of(&samples["bench"]);
        let v = ctx.run(|rec| rec.download(&value))?.0?.read()[0];
        let gflops = 2.0 * total_macs as f64 / stats.median;
        println!(
            "{name:>36} {height}x{width}x3 median {:>10.2} ms  min {:>10.2}  max {:>10.2}  (value {v})  VGG16 {:.1} GMAC, {gflops:.2} GFLOP/s, {:.1}% of the probe ({peak_before:.1} / {peak_after:.1} GFLOP/s before / after)",
            stats.median / 1e6,
            stats.min / 1e6,
            stats.max / 1e6,
            total_macs as f64 / 1e9,
            100.0 * gflops / peak
        );
        let mut convs = Vec::new();
        for (label, &m) in &macs {
            let Some(t) = samples.get(label) else { continue };
            let s = Stats::of(t);
            let g = 2.0 * m as f64 / s.median;
            println!(
                "{:>36} {label:<26} {:>8.2} GMAC  median {:>10.2} ms  {g:>6.2} GFLOP/s  {:>5.1}% of the probe",
                "",
                m as f64 / 1e9,
                s.median / 1e6,
                100.0 * g / peak
            );
            convs.push(json!({ "scope": label, "gmac": m as f64 / 1e9, "gpu_ms": s.json(1e-6), "gflop_per_s": g, "fraction_of_peak": g / peak }));
        }
        results.push(json!({
            "kernel": name, "channels": 3, "height": height, "width": width, "gpu_ms": stats.json(1e-6), "reps": reps,
            "value": v, "vgg16_gmac": total_macs as f64 / 1e9, "vgg16_gflop_per_s": gflops,
            "peak_gflop_per_s": { "before": peak_before, "after": peak_after }, "fraction_of_peak": gflops / peak,
            "convs": convs,
        }));
        debug_assert_eq!(total_macs, if what == "lpips" { 2 * conv_macs(height, width, 12) } else { total_macs });
    }
    let report = json!({ "bench": "perceptual", "full_run": full, "device": device_json(&ctx), "flops": "VGG16 convs only: 2·MACs per pass, input adjoints as many MACs as their forward pass", "peak": "FP32 FMA probe (engine::kernels::probe) just before and after each case, mean", "kernels": results });
    let path = write_report(if full { "perceptual" } else { "perceptual-smoke" }, &report)?;
    println!("report: {}", path.display());
    Ok(())
}
