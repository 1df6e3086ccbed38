//! Splatting benchmarks on the `random-box` scene of `bench-scenes.md`: forward (project, bin,
//! rasterize: a submission of its own, as in training mode's forward) and forward + backward of
//! `mean(image)` (one submission), per stage from the GPU timestamp scopes and as host wall time
//! per submission (recording, submit and wait: what the other engine's figures measure), plus
//! the visible count and tile intersections — ours, the 3.33σ rectangle rule's on the same
//! projection, and the other engine's. The four cases of bench-scenes.md (N ∈ {10⁴, 10⁵} ×
//! {256², 512²}) are printed as a table beside the other engine's quiet-machine figures, with
//! the ratio. The float64 CPU reference renderer, timed in the same run at the small sizes, is a
//! second baseline.
//!
//! `cargo bench -p texavatars-benches --bench splat` → `target/bench/splat.json`.
//! `SPLAT_BENCH_MAX_N` caps N; `SPLAT_BENCH_MIN_N` skips smaller N; `SPLAT_BENCH_REPS` sets the
//! timed repetitions (default 11, the other engine's median of 11); `SPLAT_BENCH_SIZES=256x256,
//! 550x802` picks the images (WIDTHxHEIGHT; default 256² and 512²); `SPLAT_BENCH_LARGE=1` adds
//! N = 10⁶ and 550×802, 1024²; `SPLAT_BENCH_ROWS` picks the rasterizer's pixels per invocation
//! of the staged kernels (default: the device's, `Rasterize::rows_for`); `SPLAT_BENCH_LOADS=staged|
//! fetch` how it reads each entry's Gaussian (default: the device's, `Capabilities::load_path`);
//! `SPLAT_BENCH_MODES=classic,antialiased` the projection modes timed (default both: every case
//! runs in each, and the antialiased mode's cost over the classic one's is printed per case; the
//! other engine's comparison is of the classic mode, its own).

use engine::kernels::splat::bin::rectangle_tiles_f32;
use engine::kernels::splat::project::ProjectMode;
use engine::kernels::splat::project_cpu::project_cpu;
use engine::kernels::splat::random_box::RandomBox;
use engine::kernels::splat::rasterize::{RasterFormat, RasterUpstream, Rasterize, FETCH_ROWS};
use engine::kernels::splat::rasterize_cpu::{rasterize_cpu, RasterSetup, Splats2d};
use engine::kernels::splat::render::{SplatFrame, SplatGrads, SplatScene, Splatter};
use engine::kernels::splat::ProjectCamera;
use engine::{Buffer, Context, LoadPath, MemoryKind};
use serde_json::json;
use std::time::Instant;
use texavatars_benches::{device_json, full_run, host_times, write_report, Stats};

/// The other engine on this machine kind, quiet machine (bench-scenes.md): `(N, side, forward
/// ms, forward + backward ms, tile intersections)`.
const OTHER_ENGINE: [(usize, u32, f64, f64, u32); 4] = [
    (10_000, 256, 123.0, 325.0, 30_487),
    (10_000, 512, 258.0, 712.0, 59_054),
    (100_000, 256, 575.0, 1186.0, 306_569),
    (100_000, 512, 1053.0, 2567.0, 591_577),
];

const STAGES: [&str; 6] = [
    "splat.project",
    "splat.bin",
    "splat.rasterize",
    "splat.rasterize_backward",
    "splat.compensate_backward",
    "splat.project_backward",
];

struct Case<'a> {
    scene: SplatScene<'a>,
    grads: SplatGrads<'a>,
    d_image: Buffer<f32>,
    d_alpha: Buffer<f32>,
}

/// Per-stage GPU ms over `reps` timed forward + backward submissions (after one warm-up): one
/// row per stage, then forward, backward and total; then the host wall ms of those submissions
/// and of forward-only submissions (`host.forward`, `host.forward+backward`) and the GPU time
/// of the forward-only ones (`forward_only`).
fn time_stages(
    ctx: &Context,
    splatter: &Splatter,
    case: &Case<'_>,
    camera: &ProjectCamera,
    frame: &SplatFrame,
    reps: usize,
) -> engine::Result<Vec<(String, Stats)>> {
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); STAGES.len() + 6];
    for i in 0..=reps {
        let start = Instant::now();
        let mut rec = ctx.recorder()?;
        rec.scope("forward", |rec| splatter.record_forward(rec, &case.scene, camera, frame));
        let scopes = ctx.submit(rec)?.wait()?;
        let forward_wall = start.elapsed().as_secs_f64() * 1e3;
        let forward_gpu =
            scopes.iter().filter(|s| &*s.label == "forward").map(|s| (s.end_ns - s.start_ns) * 1e-6).sum();
        let start = Instant::now();
        let mut rec = ctx.recorder()?;
        rec.scope("forward", |rec| splatter.record_forward(rec, &case.scene, camera, frame));
        let upstream = RasterUpstream { image: &case.d_image, alpha: &case.d_alpha, depth: None };
        rec.scope("backward", |rec| splatter.record_backward(rec, &case.scene, camera, frame, &upstream, &case.grads));
        let scopes = ctx.submit(rec)?.wait()?;
        let both_wall = start.elapsed().as_secs_f64() * 1e3;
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
        samples[STAGES.len() + 3].push(forward_gpu);
        samples[STAGES.len() + 4].push(forward_wall);
        samples[STAGES.len() + 5].push(both_wall);
    }
    let names = STAGES.iter().map(|s| s.to_string()).chain(
        ["forward", "backward", "forward+backward", "forward_only", "host.forward", "host.forward+backward"]
            .map(String::from),
    );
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
    let large = std::env::var("SPLAT_BENCH_LARGE").is_ok_and(|v| v == "1");
    let all_counts: &[usize] = if large { &[10_000, 100_000, 1_000_000] } else { &[10_000, 100_000] };
    let counts: Vec<usize> =
        if full { all_counts.iter().copied().filter(|&n| n <= max_n && n >= min_n).collect() } else { vec![300] };
    let sizes: Vec<(u32, u32)> = match std::env::var("SPLAT_BENCH_SIZES") {
        Ok(list) if full => list.split(',').map(|s| parse_size(s.trim())).collect::<Result<_, _>>()?,
        _ if full && large => vec![(256, 256), (512, 512), (550, 802), (1024, 1024)],
        _ if full => vec![(256, 256), (512, 512)],
        _ => vec![(64, 48)],
    };
    let reps = if full { std::env::var("SPLAT_BENCH_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(11) } else { 1 };
    let rows = match std::env::var("SPLAT_BENCH_ROWS") {
        Ok(v) => v.parse().map_err(|_| format!("SPLAT_BENCH_ROWS: \"{v}\" is not a number"))?,
        Err(_) => Rasterize::rows_for(&ctx),
    };
    let loads = match std::env::var("SPLAT_BENCH_LOADS").as_deref() {
        Ok("staged") => LoadPath::Staged,
        Ok("fetch") => LoadPath::Fetch,
        Ok(other) => return Err(format!("SPLAT_BENCH_LOADS: \"{other}\" is not staged or fetch").into()),
        Err(_) => ctx.caps().load_path(),
    };
    let modes = match std::env::var("SPLAT_BENCH_MODES") {
        Err(_) => vec![ProjectMode::Classic, ProjectMode::Antialiased],
        Ok(list) => list
            .split(',')
            .map(|m| match m.trim() {
                "classic" => Ok(ProjectMode::Classic),
                "antialiased" => Ok(ProjectMode::Antialiased),
                other => Err(format!("SPLAT_BENCH_MODES: \"{other}\" is not classic or antialiased")),
            })
            .collect::<Result<_, _>>()?,
    };
    let mut results = Vec::new();
    for mode in modes {
        let splatter = Splatter::with_rasterize(&ctx, Rasterize::with_loads(&ctx, RasterFormat::RGB, rows, loads)?)?;
        let splatter = if mode == ProjectMode::Antialiased { splatter.antialiased(&ctx)? } else { splatter };
        println!("mode {mode:?}, rasterizer: {}", splatter.rasterize.describe());
        results.extend(run_mode(&ctx, &splatter, &counts, &sizes, reps)?);
    }
    let comparison = print_comparison(&results);
    print_mode_cost(&results);
    let rasterizer_rows = if loads == LoadPath::Fetch { FETCH_ROWS } else { rows };
    let report = json!({
        "bench": "splat", "scene": "random-box (bench-scenes.md)", "device": device_json(&ctx), "full": full,
        "reps": reps, "rasterizer_rows": rasterizer_rows, "rasterizer_loads": format!("{loads:?}"),
        "results": results, "other_engine_quiet": comparison,
    });
    let path = write_report("splat", &report)?;
    println!("report: {}", path.display());
    Ok(())
}

/// Every case of `counts` × `sizes` through `splatter`: one JSON row each.
fn run_mode(
    ctx: &Context,
    splatter: &Splatter,
    counts: &[usize],
    sizes: &[(u32, u32)],
    reps: usize,
) -> engine::Result<Vec<serde_json::Value>> {
    let mut results = Vec::new();
    for &n in counts {
        let scene = RandomBox::new(n);
        let up = |data: &[f32], name: &str| Buffer::from_slice(ctx, data, MemoryKind::DeviceLocal, name);
        let (means, cov, colors, opacities) = (
            up(&scene.means, "means")?,
            up(&scene.covariances, "cov")?,
            up(&scene.colors, "colors")?,
            up(&scene.opacities, "opacities")?,
        );
        let background = up(&[0.0; 3], "background")?;
        let grad = |k: usize, name: &str| Buffer::<f32>::new(ctx, k * n, MemoryKind::DeviceLocal, name);
        let (gm, gc, gcol, gop) =
            (grad(3, "d_means")?, grad(6, "d_cov")?, grad(3, "d_colors")?, grad(1, "d_opacities")?);
        for &(width, height) in sizes {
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
            let mut frame = SplatFrame::new(ctx, splatter, n, 4 * n, width, height)?;
            let count = |frame: &SplatFrame| -> engine::Result<(u32, u32, u32)> {
                let mut rec = ctx.recorder()?;
                splatter.record_forward(&mut rec, &case.scene, &camera, frame);
                let (total, radii, means2d) = (
                    rec.download(&frame.bins.intersections)?,
                    rec.download(&frame.projection.radii)?,
                    rec.download(&frame.projection.means2d)?,
                );
                ctx.submit(rec)?.wait()?;
                let radii = &radii.read()[..2 * n];
                let visible = radii.chunks(2).filter(|r| r[0] > 0 && r[1] > 0).count() as u32;
                let rectangles = rectangle_tiles_f32(&means2d.read()[..2 * n], radii, width, height).iter().sum();
                Ok((total.read()[0], visible, rectangles))
            };
            let (total, visible, rectangles) = count(&frame)?;
            if frame.needs_growth(total) {
                frame.grow(ctx, splatter, total)?;
            }
            let stages = time_stages(ctx, splatter, &case, &camera, &frame, reps)?;
            println!(
                "N={n:<8} {width}x{height}: {visible} visible, {total} intersections ({rectangles} by the 3.33σ rectangles)"
            );
            let mut row = json!({
                "mode": format!("{:?}", splatter.mode()),
                "n": n, "width": width, "height": height, "visible": visible, "intersections": total,
                "rectangle_rule_intersections": rectangles,
            });
            for (name, stats) in &stages {
                println!(
                    "  {name:<26} median {:>9.3} ms  min {:>9.3}  max {:>9.3}",
                    stats.median, stats.min, stats.max
                );
                row[name] = stats.json(1.0);
            }
            if n <= 10_000 && width <= 512 && splatter.mode() == ProjectMode::Classic {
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
    Ok(results)
}

/// Per case measured in both modes: the antialiased mode's GPU time over the classic one's,
/// forward and forward + backward (medians), printed and not asserted.
fn print_mode_cost(results: &[serde_json::Value]) {
    let median = |row: &serde_json::Value, key: &str| row[key]["median"].as_f64().unwrap_or(f64::NAN);
    fn of<'a>(results: &'a [serde_json::Value], mode: &'a str) -> impl Iterator<Item = &'a serde_json::Value> {
        results.iter().filter(move |r| r["mode"] == mode)
    }
    let mut printed = false;
    for classic in of(results, "Classic") {
        let same = |r: &&serde_json::Value| {
            r["n"] == classic["n"] && r["width"] == classic["width"] && r["height"] == classic["height"]
        };
        let Some(aa) = of(results, "Antialiased").find(same) else { continue };
        if !printed {
            println!("\nantialiased over classic, GPU ms (median), same case:");
            printed = true;
        }
        let (f0, f1) = (median(classic, "forward_only"), median(aa, "forward_only"));
        let (b0, b1) = (median(classic, "forward+backward"), median(aa, "forward+backward"));
        println!(
            "  N={:<8} {}x{}: forward {f0:.3} → {f1:.3} ({:+.1} %), forward+backward {b0:.3} → {b1:.3} ({:+.1} %)",
            classic["n"],
            classic["width"],
            classic["height"],
            100.0 * (f1 / f0 - 1.0),
            100.0 * (b1 / b0 - 1.0)
        );
    }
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

/// The bench-scenes.md cases beside the other engine's quiet-machine figures (host wall ms per
/// iteration, median): printed as a table, returned as JSON rows.
fn print_comparison(results: &[serde_json::Value]) -> Vec<serde_json::Value> {
    let median = |row: &serde_json::Value, key: &str| row[key]["median"].as_f64().unwrap_or(f64::NAN);
    let mut rows = Vec::new();
    println!();
    println!("random-box, host wall ms per submission (median) beside the other engine's quiet figures:");
    println!(
        "{:<12} {:>10} {:>9} {:>7} {:>12} {:>11} {:>7} {:>11} {:>11}",
        "case", "fwd other", "fwd ours", "ratio", "f+b other", "f+b ours", "ratio", "isect ours", "isect other"
    );
    for (n, side, fwd, both, isect) in OTHER_ENGINE {
        let classic = |r: &&serde_json::Value| r["mode"] == "Classic";
        let Some(row) =
            results.iter().filter(classic).find(|r| r["n"] == n && r["width"] == side && r["height"] == side)
        else {
            continue;
        };
        let (ours_fwd, ours_both) = (median(row, "host.forward"), median(row, "host.forward+backward"));
        println!(
            "{:<12} {fwd:>10.0} {ours_fwd:>9.1} {:>6.2}x {both:>12.0} {ours_both:>11.1} {:>6.2}x {:>11} {isect:>11}",
            format!("{}k @ {side}²", n / 1000),
            fwd / ours_fwd,
            both / ours_both,
            row["intersections"],
        );
        rows.push(json!({
            "n": n, "side": side, "other_forward_ms": fwd, "other_forward_backward_ms": both,
            "other_intersections": isect, "ours_forward_ms": ours_fwd, "ours_forward_backward_ms": ours_both,
            "forward_speedup": fwd / ours_fwd, "forward_backward_speedup": both / ours_both,
            "ours_intersections": row["intersections"],
        }));
    }
    rows
}
