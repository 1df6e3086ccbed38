//! Texel-kernel benchmarks: lift forward and adjoint at R = 256 and 512 (one texel per
//! invocation, planar maps), and face Jacobians for a 10k-face and a 1M-face mesh. GPU
//! timestamps; GB/s of minimum traffic against the host's copy bandwidth measured in the same run.
//!
//! `cargo bench -p texavatars-benches --bench texel` → `target/bench/texel.json`.

use engine::kernels::texel::face_jacobian::FaceJacobians;
use engine::kernels::texel::lift::{Lift, FRAME_CHANNELS, LIFTED_CHANNELS, LOCAL_CHANNELS};
use engine::{Buffer, Context, MemoryKind, SplitMix64};
use serde_json::json;
use texavatars_benches::{device_json, full_run, gpu_times, host_copy_bandwidth, write_report, Stats};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let ctx = Context::headless()?;
    let reps = if full { 10 } else { 1 };
    let host_gbps = host_copy_bandwidth(64 << 20, if full { 5 } else { 1 });
    let mut rng = SplitMix64::new(7);
    let mut results = Vec::new();
    println!("device: {}; host copy bandwidth {host_gbps:.2} GB/s", ctx.caps().device_name);
    let lift = Lift::new(&ctx)?;
    for r in if full { vec![256usize, 512] } else { vec![16] } {
        let n = r * r;
        let mut noise = |len: usize| -> Vec<f32> { (0..len).map(|_| rng.range(-0.5, 0.5)).collect() };
        let local = Buffer::from_slice(&ctx, &noise(LOCAL_CHANNELS * n), MemoryKind::DeviceLocal, "local")?;
        let frames = Buffer::from_slice(&ctx, &noise(FRAME_CHANNELS * n), MemoryKind::DeviceLocal, "frames")?;
        let d_lifted = Buffer::from_slice(&ctx, &noise(LIFTED_CHANNELS * n), MemoryKind::DeviceLocal, "d_lifted")?;
        let lifted = Buffer::<f32>::new(&ctx, LIFTED_CHANNELS * n, MemoryKind::DeviceLocal, "lifted")?;
        let d_local = Buffer::<f32>::new(&ctx, LOCAL_CHANNELS * n, MemoryKind::DeviceLocal, "d_local")?;
        let forward = Stats::of(&gpu_times(&ctx, 2, reps, |rec| lift.record(rec, &local, &frames, &lifted, n))?);
        let backward = Stats::of(&gpu_times(&ctx, 2, reps, |rec| lift.record_backward(rec, &local, &frames, &d_lifted, &d_local, n))?);
        for (name, stats, floats) in [("lift", forward, 10 + 12 + 9), ("lift_backward", backward, 10 + 12 + 9 + 10)] {
            let gbps = (4 * floats * n) as f64 / stats.median;
            println!("{name:>14} R={r:<4} median {:>9.3} ms  min {:>9.3}  max {:>9.3}  {gbps:>6.2} GB/s", stats.median / 1e6, stats.min / 1e6, stats.max / 1e6);
            results.push(json!({ "kernel": name, "r": r, "texels": n, "gpu_ms": stats.json(1e-6), "gb_per_s": gbps, "fraction_of_host_copy_bandwidth": gbps / host_gbps }));
        }
    }
    let jacobians = FaceJacobians::new(&ctx)?;
    for faces in if full { vec![10_000usize, 1_000_000] } else { vec![100] } {
        let vertex_count = faces / 2 + 3;
        let vertices: Vec<f32> = (0..3 * vertex_count).map(|_| rng.range(-0.1, 0.1)).collect();
        let indices: Vec<u32> = (0..3 * faces).map(|_| (rng.next_u64() % vertex_count as u64) as u32).collect();
        let v = Buffer::from_slice(&ctx, &vertices, MemoryKind::DeviceLocal, "vertices")?;
        let f = Buffer::from_slice(&ctx, &indices, MemoryKind::DeviceLocal, "faces")?;
        let j = Buffer::<f32>::new(&ctx, 9 * faces, MemoryKind::DeviceLocal, "jacobians")?;
        let stats = Stats::of(&gpu_times(&ctx, 2, reps, |rec| jacobians.record(rec, &v, &f, &j))?);
        // Three indices, three gathered vertices and nine outputs per face.
        let gbps = (4 * (3 + 9 + 9) * faces) as f64 / stats.median;
        println!("{:>14} F={faces:<8} median {:>9.3} ms  min {:>9.3}  max {:>9.3}  {gbps:>6.2} GB/s", "face_jacobian", stats.median / 1e6, stats.min / 1e6, stats.max / 1e6);
        results.push(json!({ "kernel": "face_jacobian", "faces": faces, "gpu_ms": stats.json(1e-6), "gb_per_s": gbps, "fraction_of_host_copy_bandwidth": gbps / host_gbps }));
    }
    let report = json!({ "bench": "texel", "full_run": full, "device": device_json(&ctx), "host_copy_gb_per_s": host_gbps, "kernels": results });
    let path = write_report(if full { "texel" } else { "texel-smoke" }, &report)?;
    println!("report: {}", path.display());
    Ok(())
}
