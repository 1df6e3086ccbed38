//! Splatting benchmarks on the `random-box` scene of `bench-scenes.md`: forward (project, bin,
//! rasterize) and backward of `mean(image)` (rasterize adjoint, projection adjoint), per stage
//! from the GPU timestamp scopes, at N ∈ {10⁴, 10⁵, 10⁶} × {256², 512², 550×802, 1024²}, plus the
//! visible count and tile intersections for comparison with other engines. The float64 CPU
//! reference renderer, timed in the same run at the small sizes, is the baseline ratio.
//!
//! `cargo bench -p texavatars-benches --bench splat` → `target/bench/splat.json`.
//! `SPLAT_BENCH_MAX_N` caps N (e.g. 100000 on a CPU device, where 10⁶ takes minutes);
//! `SPLAT_BENCH_MIN_N` skips smaller N; `SPLAT_BENCH_REPS` sets the timed repetitions (default 5);
//! `SPLAT_BENCH_SIZES=256x256,550x802` picks the images (WIDTHxHEIGHT; 256² is the shared
//! scenes' second comparison size).

use engine::kernels::splat::project_cpu::project_cpu;
use engine::kernels::splat::random_box::RandomBox;
use engine::kernels::splat::rasterize::{RasterFormat, RasterUpstream};
use engine::kernels::splat::rasterize_cpu::{rasterize_cpu, RasterSetup, Splats2d};
use engine::kernels::splat::render::{SplatFrame, SplatGrads, SplatScene, Splatter};
use engine::kernels::splat::ProjectCamera;
use engine::{Buffer, Context, MemoryKind};
use serde_json::json;
use texavatars_benches::{device_json, full_run, host_times, write_report, Stats};

const STAGES: [&str; 5] =
    ["splat.project", "splat.bin", "splat.rasterize", "splat.rasterize_backward", "splat.project_backward"];

struct Case<'a> {
    scene: SplatScene<'a>,
    grads: SplatGrads<'a>,
    d_image: Buffer<f32>,
    d_alpha: Buffer<f32>,
}

/// Per-stage GPU ms over `reps` timed submissions (after one warm-up): one row per stage, then
/// forward, backward and total.
fn time_stages(
    ctx: &Context,
    splatter: &Splatter,
    case: &Case<'_>,
    camera: &ProjectCamera,
    frame: &SplatFrame,
    reps: usize,
) -> engine::Result<Vec<(String, Stats)>> {
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); STAGES.len() + 3];
    for i in 0..=reps {
        let mut rec = ctx.recorder()?;
        rec.scope("forward", |rec| splatter.record_forward(rec, &case.scene, camera, frame));
        let upstream = RasterUpstream { image: &case.d_image, alpha: &case.d_alpha, depth: None };
        rec.scope("backward", |rec| splatter.record_backward(rec, &case.scene, camera, frame, &upstream, &case.grads));
        let scopes = ctx.submit(rec)?.wait()?;
        if i == 0 {
            continue;
        }
        let ms = |label: &str| {
            scopes.iter().filter(|s| &*s.label == label).map(|s| (s.end_ns - s.start_ns) * 1e-6).sum::<f64>()
        };
        for (k, stage) in STAGES.iter().chain(&["forward", "backward"]).enumerate() {
            samples[k].push(ms(stage));
        }
        samples[STAGES.len() + 2].push(ms("forward") + ms("backward"));
    }
    let names =
        STAGES.iter().map(|s| s.to_string()).chain(["forward".into(), "backward".into(), "forward+backward".into()]);
    Ok(names.zip(samples).map(|(name, s)| (name, Stats::of(&s))).collect())
}

fn cpu_reference_ms(scene: &RandomBox, camera: &ProjectCamera) -> f64 {
    let n = scene.len();
    let times = host_times(0, 1, || {
        let projected: Vec<_> = (0..n)
            .map(|i| {
                project_cpu(
                    [0, 1, 2].map(|c| f64::from(scene.means[c * n + i])),
                    [0, 1, 2, 3, 4, 5].map(|c| f64::from(scene.covariances[c * n + i])),
                    camera,
                )
            })
            .collect();
        let splats = Splats2d {
            means2d: projected.iter().map(|p| p.mean2d).collect(),
            conics: projected.iter().map(|p| p.conic).collect(),
            colors: (0..n).flat_map(|i| (0..3).map(move |c| f64::from(scene.colors[c * n + i]))).collect(),
            opacities: scene.opacities.iter().map(|&o| f64::from(o)).collect(),
            depths: projected.iter().map(|p| p.depth).collect(),
            radii: projected.iter().map(|p| p.radius).collect(),
        };
        let setup = RasterSetup {
            width: camera.width,
            height: camera.height,
            channels: 3,
            background: vec![0.0; 3],
            depth: false,
        };
        std::hint::black_box(rasterize_cpu(&splats, &setup));
    });
    times[0] * 1e-6
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let ctx = Context::headless()?;
    println!("device: {}", ctx.caps().device_name);
    let max_n: usize = std::env::var("SPLAT_BENCH_MAX_N").ok().and_then(|v| v.parse().ok()).unwrap_or(usize::MAX);
    let min_n: usize = std::env::var("SPLAT_BENCH_MIN_N").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    let counts: Vec<usize> = if full {
        [10_000, 100_000, 1_000_000].into_iter().filter(|&n| n <= max_n && n >= min_n).collect()
    } else {
        vec![300]
    };
    let sizes: Vec<(u32, u32)> = match std::env::var("SPLAT_BENCH_SIZES") {
        Ok(list) if full => list.split(',').map(|s| parse_size(s.trim())).collect::<Result<_, _>>()?,
        _ if full => vec![(256, 256), (512, 512), (550, 802), (1024, 1024)],
        _ => vec![(64, 48)],
    };
    let reps = if full { std::env::var("SPLAT_BENCH_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(5) } else { 1 };
    let splatter = Splatter::new(&ctx, RasterFormat::RGB)?;
    let mut results = Vec::new();
    for &n in &counts {
        let scene = RandomBox::new(n);
        let up = |data: &[f32], name: &str| Buffer::from_slice(&ctx, data, MemoryKind::DeviceLocal, name);
        let (means, cov, colors, opacities) = (
            up(&scene.means, "means")?,
            up(&scene.covariances, "cov")?,
            up(&scene.colors, "colors")?,
            up(&scene.opacities, "opacities")?,
        );
        let background = up(&[0.0; 3], "background")?;
        let grad = |k: usize, name: &str| Buffer::<f32>::new(&ctx, k * n, MemoryKind::DeviceLocal, name);
        let (gm, gc, gcol, gop) =
            (grad(3, "d_means")?, grad(6, "d_cov")?, grad(3, "d_colors")?, grad(1, "d_opacities")?);
        for &(width, height) in &sizes {
            let camera = RandomBox::camera(width, height);
            let pixels = (width * height) as usize;
            let case = Case {
                scene: SplatScene {
                    means: &means,
                    covariances: &cov,
                    colors: &colors,
                    opacities: &opacities,
                    background: &background,
                    n,
                },
                grads: SplatGrads { means: &gm, covariances: &gc, colors: &gcol, opacities: &gop },
                // The gradient of mean(image).
                d_image: up(&vec![1.0 / (3 * pixels) as f32; 3 * pixels], "d_image")?,
                d_alpha: up(&vec![0.0; pixels], "d_alpha")?,
            };
            // Size the intersection capacity from one render, then time.
            let mut frame = SplatFrame::new(&ctx, &splatter, n, 4 * n, width, height)?;
            let count = |frame: &SplatFrame| -> engine::Result<(u32, u32)> {
                let mut rec = ctx.recorder()?;
                splatter.record_forward(&mut rec, &case.scene, &camera, frame);
                let (total, radii) = (rec.download(&frame.bins.intersections)?, rec.download(&frame.projection.radii)?);
                ctx.submit(rec)?.wait()?;
                let visible = radii.read()[..2 * n].chunks(2).filter(|r| r[0] > 0 && r[1] > 0).count() as u32;
                Ok((total.read()[0], visible))
            };
            let (total, visible) = count(&frame)?;
            if frame.needs_growth(total) {
                frame.grow(&ctx, &splatter, total)?;
            }
            let stages = time_stages(&ctx, &splatter, &case, &camera, &frame, reps)?;
            println!("N={n:<8} {width}x{height}: {visible} visible, {total} intersections");
            let mut row =
                json!({ "n": n, "width": width, "height": height, "visible": visible, "intersections": total });
            for (name, stats) in &stages {
                println!(
                    "  {name:<26} median {:>9.3} ms  min {:>9.3}  max {:>9.3}",
                    stats.median, stats.min, stats.max
                );
                row[name] = stats.json(1.0);
            }
            if n <= 10_000 && width <= 512 {
                let cpu_ms = cpu_reference_ms(&scene, &camera);
                let gpu_forward = stages.iter().find(|(s, _)| s == "forward").expect("forward timed").1.median;
                println!(
                    "  CPU float64 reference forward {cpu_ms:.1} ms; CPU/GPU time ratio {:.1}",
                    cpu_ms / gpu_forward
                );
                row["cpu_reference_forward_ms"] = json!(cpu_ms);
                row["gpu_forward_speedup_vs_cpu_reference"] = json!(cpu_ms / gpu_forward);
            }
            results.push(row);
        }
    }
    let report = json!({ "bench": "splat", "scene": "random-box (bench-scenes.md)", "device": device_json(&ctx), "full": full, "results": results });
    let path = write_report("splat", &report)?;
    println!("report: {}", path.display());
    Ok(())
}

/// `WIDTHxHEIGHT` → `(width, height)`.
fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("SPLAT_BENCH_SIZES: \"{s}\" is not WIDTHxHEIGHT"))?;
    let parse = |v: &str| {
        v.parse::<u32>()
            .ok()
            .filter(|&v| v > 0)
            .ok_or_else(|| format!("SPLAT_BENCH_SIZES: \"{s}\" is not WIDTHxHEIGHT"))
    };
    Ok((parse(w)?, parse(h)?))
}
