//! Texel-kernel benchmarks: lift forward and adjoint at R = 256 and 512 (one texel per
//! invocation, planar maps); grid sample forward and adjoint of the 13-channel payload at
//! R = G = 256 and 512; face Jacobians for a 10k- and a 1M-face mesh and the per-texel frames
//! of a 10k-face mesh at R = 512. GPU timestamps; GB/s of minimum traffic against the host's
//! copy bandwidth measured in the same run.
//!
//! `cargo bench -p texavatars-benches --bench texel` → `target/bench/texel.json`.

use engine::kernels::texel::face_jacobian::{FaceFrame, FaceJacobians};
use engine::kernels::texel::grid_sample::{GridSample, GridSampleInverse, MapShape, SampleInputs};
use engine::kernels::texel::lift::{Lift, LiftInputs, FRAME_CHANNELS, LIFTED_CHANNELS, LOCAL_CHANNELS};
use engine::kernels::texel::texel_frames::{FrameMesh, TexelCoverage, TexelFrames};
use engine::{Buffer, MemoryKind};
use serde_json::json;
use texavatars_benches::{gpu_times, Stats, TrafficRun};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (run, mut rng) = TrafficRun::start(7)?;
    let (full, ctx, reps, host_gbps) = (run.full, &run.ctx, run.reps, run.host_gbps);
    let mut results = Vec::new();
    let lift = Lift::new(ctx)?;
    for r in if full { vec![256usize, 512] } else { vec![16] } {
        let n = r * r;
        let mut noise = |len: usize| -> Vec<f32> { (0..len).map(|_| rng.range(-0.5, 0.5)).collect() };
        let local = Buffer::from_slice(ctx, &noise(LOCAL_CHANNELS * n), MemoryKind::DeviceLocal, "local")?;
        let frames = Buffer::from_slice(ctx, &noise(FRAME_CHANNELS * n), MemoryKind::DeviceLocal, "frames")?;
        let d_lifted = Buffer::from_slice(ctx, &noise(LIFTED_CHANNELS * n), MemoryKind::DeviceLocal, "d_lifted")?;
        let lifted = Buffer::<f32>::new(ctx, LIFTED_CHANNELS * n, MemoryKind::DeviceLocal, "lifted")?;
        let d_local = Buffer::<f32>::new(ctx, LOCAL_CHANNELS * n, MemoryKind::DeviceLocal, "d_local")?;
        let inputs = LiftInputs { local: &local, frames: &frames, n };
        let forward = Stats::of(&gpu_times(ctx, 2, reps, |rec| lift.record(rec, inputs, &lifted))?);
        let backward =
            Stats::of(&gpu_times(ctx, 2, reps, |rec| lift.record_backward(rec, inputs, &d_lifted, &d_local))?);
        for (name, stats, floats) in [("lift", forward, 10 + 12 + 9), ("lift_backward", backward, 10 + 12 + 9 + 10)] {
            let gbps = (4 * floats * n) as f64 / stats.median;
            println!(
                "{name:>14} R={r:<4} median {:>9.3} ms  min {:>9.3}  max {:>9.3}  {gbps:>6.2} GB/s",
                stats.median / 1e6,
                stats.min / 1e6,
                stats.max / 1e6
            );
            results.push(json!({ "kernel": name, "r": r, "texels": n, "gpu_ms": stats.json(1e-6), "gb_per_s": gbps, "fraction_of_host_copy_bandwidth": gbps / host_gbps }));
        }
    }
    let sampler = GridSample::new(ctx)?;
    for r in if full { vec![256usize, 512] } else { vec![16] } {
        let shape = MapShape { channels: 13, height: r, width: r };
        let g = r;
        let points: Vec<f32> = (0..g * g)
            .flat_map(|k| {
                let (ix, iy) = (k % g, k / g);
                [-1.0 + 2.0 * ix as f32 / (g - 1) as f32, -1.0 + 2.0 * iy as f32 / (g - 1) as f32]
            })
            .collect();
        let n = g * g;
        let map = Buffer::from_slice(
            ctx,
            &(0..shape.len()).map(|_| rng.range(-1.0, 1.0)).collect::<Vec<_>>(),
            MemoryKind::DeviceLocal,
            "payload",
        )?;
        let pts = Buffer::from_slice(ctx, &points, MemoryKind::DeviceLocal, "sample grid")?;
        let samples = Buffer::<f32>::new(ctx, 13 * n, MemoryKind::DeviceLocal, "samples")?;
        let d_samples = Buffer::from_slice(
            ctx,
            &(0..13 * n).map(|_| rng.range(-1.0, 1.0)).collect::<Vec<_>>(),
            MemoryKind::DeviceLocal,
            "d_samples",
        )?;
        let d_map = Buffer::<f32>::new(ctx, shape.len(), MemoryKind::DeviceLocal, "d_payload")?;
        let d_points = Buffer::<f32>::new(ctx, 2 * n, MemoryKind::DeviceLocal, "d_points")?;
        let inputs = SampleInputs { map: &map, shape, points: &pts, n };
        let forward = Stats::of(&gpu_times(ctx, 2, reps, |rec| sampler.record(rec, inputs, &samples))?);
        let inverse = GridSampleInverse::new(ctx, &sampler, r, r, n)?;
        let build = Stats::of(&gpu_times(ctx, 1, reps, |rec| sampler.record_inverse(rec, &pts, &inverse))?);
        let backward = Stats::of(&gpu_times(ctx, 2, reps, |rec| {
            sampler.record_backward(rec, inputs, &inverse, &d_samples, &d_map, &d_points)
        })?);
        println!(
            "{:>20} R=G={r:<4} median {:>9.3} ms (once per template: the sample grid is fixed)",
            "grid_sample_inverse",
            build.median / 1e6
        );
        results.push(json!({ "kernel": "grid_sample_inverse", "r": r, "g": g, "gpu_ms": build.json(1e-6) }));
        // Forward: 4 corners × 13 channels read (cached neighbours make this an upper bound),
        // 13 written; the adjoint reads the 13 upstream values of each of its ~4 entries per
        // texel and the map once more for the point gradient, and writes the map gradient.
        for (name, stats, floats) in
            [("grid_sample", forward, 2 + 13 + 13), ("grid_sample_backward", backward, 2 + 13 + 13 + 2 * 13 + 2)]
        {
            let gbps = (4 * floats * n) as f64 / stats.median;
            println!(
                "{name:>20} R=G={r:<4} median {:>9.3} ms  min {:>9.3}  max {:>9.3}  {gbps:>6.2} GB/s",
                stats.median / 1e6,
                stats.min / 1e6,
                stats.max / 1e6
            );
            results.push(json!({ "kernel": name, "r": r, "g": g, "channels": 13, "gpu_ms": stats.json(1e-6), "gb_per_s": gbps, "fraction_of_host_copy_bandwidth": gbps / host_gbps }));
        }
    }
    let jacobians = FaceJacobians::new(ctx)?;
    let scaled_rotations = FaceJacobians::with_frame(ctx, FaceFrame::ScaledRotation)?;
    let texel_frames = TexelFrames::new(ctx)?;
    for faces in if full { vec![10_000usize, 1_000_000] } else { vec![100] } {
        let vertex_count = faces / 2 + 3;
        let vertices: Vec<f32> = (0..3 * vertex_count).map(|_| rng.range(-0.1, 0.1)).collect();
        let indices: Vec<u32> = (0..3 * faces).map(|_| (rng.next_u64() % vertex_count as u64) as u32).collect();
        let v = Buffer::from_slice(ctx, &vertices, MemoryKind::DeviceLocal, "vertices")?;
        let f = Buffer::from_slice(ctx, &indices, MemoryKind::DeviceLocal, "faces")?;
        let j = Buffer::<f32>::new(ctx, 9 * faces, MemoryKind::DeviceLocal, "jacobians")?;
        // The paper's frame and the deformation ablation's, on the same mesh.
        for (kernel, name) in [(&jacobians, "face_jacobian"), (&scaled_rotations, "face_scaled_rotation")] {
            let stats = Stats::of(&gpu_times(ctx, 2, reps, |rec| kernel.record(rec, &v, &f, &j))?);
            // Three indices, three gathered vertices and nine outputs per face.
            let gbps = (4 * (3 + 9 + 9) * faces) as f64 / stats.median;
            println!(
                "{name:>20} F={faces:<8} median {:>9.3} ms  min {:>9.3}  max {:>9.3}  {gbps:>6.2} GB/s",
                stats.median / 1e6,
                stats.min / 1e6,
                stats.max / 1e6
            );
            results.push(json!({ "kernel": name, "faces": faces, "gpu_ms": stats.json(1e-6), "gb_per_s": gbps, "fraction_of_host_copy_bandwidth": gbps / host_gbps }));
        }
        if faces == 10_000 || !full {
            let r = if full { 512 } else { 16 };
            let n = r * r;
            let texel_faces: Vec<u32> = (0..n).map(|_| (rng.next_u64() % faces as u64) as u32).collect();
            let bary: Vec<f32> = (0..n).flat_map(|_| [0.25, 0.25, 0.5]).collect();
            let tf = Buffer::from_slice(ctx, &texel_faces, MemoryKind::DeviceLocal, "texel faces")?;
            let tb = Buffer::from_slice(ctx, &bary, MemoryKind::DeviceLocal, "texel barycentrics")?;
            let frames = Buffer::<f32>::new(ctx, 12 * n, MemoryKind::DeviceLocal, "frames")?;
            let coverage = TexelCoverage { faces: &tf, barycentrics: &tb };
            let stats = Stats::of(&gpu_times(ctx, 2, reps, |rec| {
                jacobians.record(rec, &v, &f, &j);
                texel_frames.record(rec, FrameMesh { jacobians: &j, vertices: &v, faces: &f }, &coverage, &frames);
            })?);
            let gbps = (4 * (1 + 3 + 9 + 3 + 9 + 12) * n) as f64 / stats.median;
            println!(
                "{:>20} F={faces} R={r:<4} median {:>9.3} ms  min {:>9.3}  max {:>9.3}  {gbps:>6.2} GB/s",
                "jacobian+texel_frames",
                stats.median / 1e6,
                stats.min / 1e6,
                stats.max / 1e6
            );
            results.push(json!({ "kernel": "face_jacobian+texel_frames", "faces": faces, "r": r, "gpu_ms": stats.json(1e-6), "gb_per_s": gbps }));
        }
    }
    run.finish("texel", results)?;
    Ok(())
}
