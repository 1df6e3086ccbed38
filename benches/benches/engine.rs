//! Engine benchmarks: exclusive prefix sum at 10^5, 10^6, 10^7 words, fill, copy and the
//! non-finite count (the trainer's per-step gradient check); at the paper's 550×802 image, the
//! RGB8 target unpack of every iteration, the viewer's present pack (planar float to swapchain
//! bytes), the host frame's composite, RGBA16F pack and Gaussian placement (one Gaussian per
//! pixel), and VGG16's first 2×2 max pool (64 channels) forward and adjoint; and the host-side cost of an empty submission. GPU times from timestamps; GB/s against the host's own copy bandwidth (the
//! ceiling of a CPU driver), and the scan and the count against their CPU references measured
//! in the same run.
//!
//! `cargo bench -p texavatars-benches --bench engine` → `target/bench/engine.json`.

use engine::kernels::copy::Copy;
use engine::kernels::fill::Fill;
use engine::kernels::model::place::{place_cpu, Place};
use engine::kernels::model::rgb8::{pack_rgb8, unpack_rgb8_cpu, UnpackRgb8};
use engine::kernels::nn::layer::at;
use engine::kernels::nn::pool::{max_pool_adjoint_cpu, max_pool_cpu, MaxPool, PoolShape};
use engine::kernels::non_finite::{non_finite_cpu, NonFinite};
use engine::kernels::present::{pack_cpu, ByteOrder, PlanarImage, PresentPack};
use engine::kernels::scan::{exclusive_scan_cpu, ExclusiveScan};
use engine::kernels::splat::composite::{composite_cpu, Composite, CompositeOutputs};
use engine::kernels::splat::pack_rgba::{pack_rgba_cpu, PackRgba, RgbaTexels};
use engine::kernels::splat::rasterize::{RasterFormat, RasterOutputs};
use engine::{Buffer, Context, MemoryKind};
use serde_json::{json, Value};
use texavatars_benches::{device_json, full_run, gpu_times, host_copy_bandwidth, host_times, write_report, Stats};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let ctx = Context::headless()?;
    let (sizes, reps, submit_reps): (&[usize], usize, usize) =
        if full { (&[100_000, 1_000_000, 10_000_000], 15, 500) } else { (&[1000, 5000], 2, 5) };
    let fill = Fill::new(&ctx)?;
    let copy = Copy::new(&ctx)?;
    let scan = ExclusiveScan::new(&ctx)?;
    let non_finite = NonFinite::new(&ctx)?;
    let count = Buffer::<u32>::new(&ctx, 1, MemoryKind::DeviceLocal, "bench count")?;
    let host_gbps = host_copy_bandwidth(64 << 20, if full { 10 } else { 1 });
    println!("device: {}; host memcpy bandwidth {host_gbps:.2} GB/s (read + write)", ctx.caps().device_name);
    println!(
        "{:>12} {:>10} {:>12} {:>12} {:>12} {:>9} {:>10}",
        "kernel", "n", "median ms", "min ms", "max ms", "GB/s", "vs CPU"
    );
    let mut results = Vec::new();
    for &n in sizes {
        let data: Vec<u32> = (0..n as u32).map(|i| i.wrapping_mul(2_654_435_761) >> 22).collect();
        let src = Buffer::from_slice(&ctx, &data, MemoryKind::DeviceLocal, "bench src")?;
        let dst = Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "bench dst")?;
        let scratch = Buffer::<u32>::new(&ctx, scan.scratch_requirements(n), MemoryKind::DeviceLocal, "bench scratch")?;
        // Finite floats (a healthy gradient): the count's common case, no atomics.
        let floats: Vec<f32> = data.iter().map(|&v| v as f32 * 1e-3).collect();
        let src_f32 = Buffer::from_slice(&ctx, &floats, MemoryKind::DeviceLocal, "bench floats")?;
        let cpu_scan = Stats::of(&host_times(1, reps, || {
            std::hint::black_box(exclusive_scan_cpu(std::hint::black_box(&data)));
        }));
        let cpu_count = Stats::of(&host_times(1, reps, || {
            std::hint::black_box(non_finite_cpu(std::hint::black_box(&floats), 0, n));
        }));
        let cases: [(&str, f64, Vec<f64>); 4] = [
            ("scan", 8.0, gpu_times(&ctx, 2, reps, |rec| scan.record(rec, &src, &dst, n, None, &scratch))?),
            ("fill", 4.0, gpu_times(&ctx, 2, reps, |rec| fill.record(rec, &dst, 0, n, 7))?),
            ("copy", 8.0, gpu_times(&ctx, 2, reps, |rec| copy.record(rec, &src, 0, &dst, 0, n))?),
            ("non_finite", 4.0, gpu_times(&ctx, 2, reps, |rec| non_finite.record(rec, at(&src_f32, 0), n, &count, 0))?),
        ];
        for (name, bytes_per_item, times) in cases {
            let stats = Stats::of(&times);
            // Minimum traffic: what the kernel must read and write once (scan: read + write),
            // in bytes per nanosecond = GB/s.
            let gbps = bytes_per_item * n as f64 / stats.median;
            let cpu = match name {
                "scan" => Some(&cpu_scan),
                "non_finite" => Some(&cpu_count),
                _ => None,
            };
            let vs_cpu = cpu.map_or(f64::NAN, |c| c.median / stats.median);
            println!(
                "{name:>12} {n:>10} {:>12.3} {:>12.3} {:>12.3} {gbps:>9.2} {:>10}",
                stats.median / 1e6,
                stats.min / 1e6,
                stats.max / 1e6,
                if vs_cpu.is_nan() { "-".to_string() } else { format!("{vs_cpu:.2}x") }
            );
            let mut entry = json!({
                "kernel": name, "n": n, "gpu_ms": stats.json(1e-6), "gb_per_s": gbps,
                "fraction_of_host_copy_bandwidth": gbps / host_gbps,
            });
            if name == "scan" {
                entry["cpu_scan_ms"] = cpu_scan.json(1e-6);
                entry["speedup_vs_cpu_scan"] = json!(vs_cpu);
                entry["keys_per_s"] = json!(n as f64 / (stats.median * 1e-9));
            }
            if name == "non_finite" {
                entry["cpu_count_ms"] = cpu_count.json(1e-6);
                entry["speedup_vs_cpu_count"] = json!(vs_cpu);
            }
            results.push(entry);
        }
    }
    results.extend(image_kernels(&ctx, full, reps, host_gbps)?);
    // Host cost of an empty submission: recorder, submit with one fence, wait.
    let submit = Stats::of(&host_times(5, submit_reps, || {
        let rec = ctx.recorder().expect("recorder");
        ctx.submit(rec).expect("submit").wait().expect("wait");
    }));
    println!(
        "empty submission (record + submit + wait): median {:.1} µs, min {:.1} µs, max {:.1} µs",
        submit.median / 1e3,
        submit.min / 1e3,
        submit.max / 1e3
    );
    let scaling = scaling_exponent(&results, "scan");
    if let Some(exponent) = scaling {
        println!("scan time ∝ n^{exponent:.2} over the measured sizes");
    }
    let report: Value = json!({
        "bench": "engine",
        "full_run": full,
        "device": device_json(&ctx),
        "host_copy_gb_per_s": host_gbps,
        "kernels": results,
        "empty_submission_us": submit.json(1e-3),
        "scan_scaling_exponent": scaling,
    });
    let path = write_report(if full { "engine" } else { "engine-smoke" }, &report)?;
    println!("report: {}", path.display());
    Ok(())
}

/// The RGB8 unpack, the present pack and the max pool at image size, against their CPU references.
fn image_kernels(
    ctx: &Context,
    full: bool,
    reps: usize,
    host_gbps: f64,
) -> Result<Vec<Value>, Box<dyn std::error::Error>> {
    let (h, w): (usize, usize) = if full { (802, 550) } else { (16, 12) };
    let pixels = h * w;
    let bytes: Vec<u8> = (0..3 * pixels).map(|i| ((i as u32).wrapping_mul(2_654_435_761) >> 24) as u8).collect();
    let packed = Buffer::from_slice(ctx, &pack_rgb8(&bytes), MemoryKind::DeviceLocal, "bench rgb8")?;
    let planar = Buffer::<f32>::new(ctx, 3 * pixels, MemoryKind::DeviceLocal, "bench planar")?;
    let unpack = UnpackRgb8::new(ctx)?;
    // The pack reads the planar image the unpack writes (values in [0, 1]).
    let planar_host: Vec<f32> =
        (0..3 * pixels).map(|i| f32::from(bytes[(i % pixels) * 3 + i / pixels]) / 255.0).collect();
    let pack = PresentPack::new(ctx)?;
    let swapchain_words = Buffer::<u32>::new(ctx, pixels, MemoryKind::DeviceLocal, "bench swapchain words")?;
    let shape = PoolShape { channels: 64, height: h, width: w };
    let x: Vec<f32> =
        (0..shape.input_len()).map(|i| (((i as u32).wrapping_mul(2_654_435_761) >> 8) % 1000) as f32 * 1e-3).collect();
    let x64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
    let d_y64 = vec![1.0; shape.output_len()];
    let xb = Buffer::from_slice(ctx, &x, MemoryKind::DeviceLocal, "bench pool x")?;
    let yb = Buffer::<f32>::new(ctx, shape.output_len().max(1), MemoryKind::DeviceLocal, "bench pool y")?;
    let dx = Buffer::<f32>::new(ctx, shape.input_len(), MemoryKind::DeviceLocal, "bench pool d_x")?;
    let pool = MaxPool::new(ctx)?;
    // The host frame's kernels: the composite of an RGB render with depth, the RGBA16F pack of
    // its RGBA, the placement of as many Gaussians as pixels.
    let raster = RasterOutputs::new(ctx, RasterFormat::RGB_DEPTH, w as u32, h as u32)?;
    let background = Buffer::from_slice(ctx, &[0.25f32, 0.5, 1.0], MemoryKind::DeviceLocal, "bench background")?;
    let composite = Composite::new(ctx)?;
    let composited = CompositeOutputs::new(ctx, pixels)?;
    let pack_rgba = PackRgba::new(ctx)?;
    let half_texels = Buffer::<u32>::new(ctx, 2 * pixels, MemoryKind::DeviceLocal, "bench half texels")?;
    let place = Place::new(ctx)?;
    let means = Buffer::<f32>::new(ctx, 3 * pixels, MemoryKind::DeviceLocal, "bench means")?;
    let covariances = Buffer::<f32>::new(ctx, 6 * pixels, MemoryKind::DeviceLocal, "bench covariances")?;
    let m = [0.8, -0.6, 0.0, 0.5, 0.6, 0.8, 0.0, -2.0, 0.0, 0.0, 1.0, 3.0];
    let t_host: Vec<f32> = (0..pixels).map(|p| (p % 97) as f32 / 97.0).collect();
    let rgba_host: Vec<f32> = [&planar_host[..], &t_host[..]].concat();
    let (mut means_host, mut cov_host) = (planar_host.clone(), [&planar_host[..], &planar_host[..]].concat());
    let cpu_reps = if full { 3 } else { 1 };
    // Bytes each must move once: unpack reads 3 and writes 12 per pixel, the pack reads 12 and
    // writes 4; the composite reads 5 planes and writes 8, the RGBA16F pack reads 16 and writes 8,
    // the placement reads and writes 9 floats per Gaussian; the pool reads 4 and
    // writes 1 float per 4 inputs; its adjoint reads x and d_y and writes d_x.
    let (n_in, n_out) = (shape.input_len() as f64, shape.output_len() as f64);
    let cases: [(&str, f64, Vec<f64>, Stats); 7] = [
        (
            "unpack_rgb8",
            15.0 * pixels as f64,
            gpu_times(ctx, 2, reps, |rec| unpack.record(rec, &packed, &planar, pixels))?,
            Stats::of(&host_times(1, cpu_reps, || {
                std::hint::black_box(unpack_rgb8_cpu(std::hint::black_box(&bytes)));
            })),
        ),
        (
            "present_pack",
            16.0 * pixels as f64,
            gpu_times(ctx, 2, reps, |rec| {
                pack.record(rec, PlanarImage { planes: &planar, pixels }, ByteOrder::Bgra, &swapchain_words)
            })?,
            Stats::of(&host_times(1, cpu_reps, || {
                std::hint::black_box(pack_cpu(std::hint::black_box(&planar_host), ByteOrder::Bgra));
            })),
        ),
        (
            "splat_composite",
            52.0 * pixels as f64,
            gpu_times(ctx, 2, reps, |rec| composite.record(rec, &raster, &background, &composited))?,
            Stats::of(&host_times(1, cpu_reps, || {
                std::hint::black_box(composite_cpu(&planar_host, &t_host, &t_host, [0.25, 0.5, 1.0]));
            })),
        ),
        (
            "pack_rgba16f",
            24.0 * pixels as f64,
            gpu_times(ctx, 2, reps, |rec| {
                pack_rgba.record(rec, PlanarImage { planes: &composited.rgba, pixels }, RgbaTexels::Half, &half_texels)
            })?,
            Stats::of(&host_times(1, cpu_reps, || {
                std::hint::black_box(pack_rgba_cpu(std::hint::black_box(&rgba_host), RgbaTexels::Half));
            })),
        ),
        (
            "place_gaussians",
            72.0 * pixels as f64,
            gpu_times(ctx, 2, reps, |rec| place.record(rec, &means, &covariances, pixels, &m))?,
            Stats::of(&host_times(1, cpu_reps, || place_cpu(&mut means_host, &mut cov_host, &m))),
        ),
        (
            "max_pool",
            4.0 * (n_in + n_out),
            gpu_times(ctx, 2, reps, |rec| pool.record_forward(rec, shape, at(&xb, 0), at(&yb, 0)))?,
            Stats::of(&host_times(1, cpu_reps, || {
                std::hint::black_box(max_pool_cpu(shape, std::hint::black_box(&x64)));
            })),
        ),
        (
            "max_pool_backward",
            4.0 * (2.0 * n_in + n_out),
            gpu_times(ctx, 2, reps, |rec| pool.record_backward(rec, shape, at(&xb, 0), at(&yb, 0), at(&dx, 0), false))?,
            Stats::of(&host_times(1, cpu_reps, || {
                std::hint::black_box(max_pool_adjoint_cpu(shape, std::hint::black_box(&x64), &d_y64));
            })),
        ),
    ];
    let mut out = Vec::new();
    for (name, bytes_moved, times, cpu) in cases {
        let stats = Stats::of(&times);
        let gbps = bytes_moved / stats.median;
        let vs_cpu = cpu.median / stats.median;
        println!(
            "{name:>18} {w}x{h} {:>10.3} ms (min {:.3}) {gbps:>7.2} GB/s {vs_cpu:>8.2}x the CPU reference",
            stats.median / 1e6,
            stats.min / 1e6
        );
        out.push(json!({
            "kernel": name, "image": [w, h], "gpu_ms": stats.json(1e-6), "gb_per_s": gbps, "fraction_of_host_copy_bandwidth": gbps / host_gbps,
            "cpu_reference_ms": cpu.json(1e-6), "speedup_vs_cpu_reference": vs_cpu,
        }));
    }
    Ok(out)
}

/// Least-squares slope of log(time) against log(n) for one kernel.
fn scaling_exponent(results: &[Value], kernel: &str) -> Option<f64> {
    let points: Vec<(f64, f64)> = results
        .iter()
        .filter(|r| r["kernel"] == kernel)
        .filter_map(|r| Some(((r["n"].as_f64()?).ln(), r["gpu_ms"]["median"].as_f64()?.ln())))
        .collect();
    if points.len() < 2 {
        return None;
    }
    let mean_x = points.iter().map(|p| p.0).sum::<f64>() / points.len() as f64;
    let mean_y = points.iter().map(|p| p.1).sum::<f64>() / points.len() as f64;
    let cov: f64 = points.iter().map(|p| (p.0 - mean_x) * (p.1 - mean_y)).sum();
    let var: f64 = points.iter().map(|p| (p.0 - mean_x).powi(2)).sum();
    Some(cov / var)
}
