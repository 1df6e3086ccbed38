//! Engine benchmarks: exclusive prefix sum at 10^5, 10^6, 10^7 words, fill, copy and the
//! non-finite count (the trainer's per-step gradient check), and the host-side cost of an empty
//! submission. GPU times from timestamps; GB/s against the host's own copy bandwidth (the
//! ceiling of a CPU driver), and the scan and the count against their CPU references measured
//! in the same run.
//!
//! `cargo bench -p texavatars-benches --bench engine` → `target/bench/engine.json`.

use engine::kernels::copy::Copy;
use engine::kernels::fill::Fill;
use engine::kernels::non_finite::{non_finite_cpu, NonFinite};
use engine::kernels::scan::{exclusive_scan_cpu, ExclusiveScan};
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
    println!("{:>12} {:>10} {:>12} {:>12} {:>12} {:>9} {:>10}", "kernel", "n", "median ms", "min ms", "max ms", "GB/s", "vs CPU");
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
            ("non_finite", 4.0, gpu_times(&ctx, 2, reps, |rec| non_finite.record(rec, &src_f32, 0, n, &count, 0))?),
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
    // Host cost of an empty submission: recorder, submit with one fence, wait.
    let submit = Stats::of(&host_times(5, submit_reps, || {
        let rec = ctx.recorder().expect("recorder");
        ctx.submit(rec).expect("submit").wait().expect("wait");
    }));
    println!("empty submission (record + submit + wait): median {:.1} µs, min {:.1} µs, max {:.1} µs", submit.median / 1e3, submit.min / 1e3, submit.max / 1e3);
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
