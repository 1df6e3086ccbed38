//! Photometric-loss benchmarks: `0.8·L1 + 0.2·(1 − SSIM)` forward and adjoint of 3-channel
//! images at 512×512, 550×802 (the paper's size) and 1024×1024, per stage (forward tiles: blur,
//! SSIM and tile sums; the final reduction; adjoint tiles: blur of the partial maps and combine)
//! and all three in one submission. GPU timestamps; GB/s of minimum traffic (each float read
//! or written once) against the host's copy bandwidth measured in the same run.
//!
//! `cargo bench -p texavatars-benches --bench loss` → `target/bench/loss.json`.

use engine::kernels::loss::photometric::{GradOutput, LossImages, PhotometricLoss};
use engine::kernels::loss::{ImageShape, LossWeights, LOSS_VALUES};
use engine::{Buffer, MemoryKind};
use serde_json::json;
use texavatars_benches::{gpu_times, Stats, TrafficRun};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (run, mut rng) = TrafficRun::start(11)?;
    let (full, ctx, reps, host_gbps) = (run.full, &run.ctx, run.reps, run.host_gbps);
    let mut results = Vec::new();
    let loss = PhotometricLoss::new(ctx)?;
    let weights = LossWeights::default();
    let sizes: &[(usize, usize)] = if full { &[(512, 512), (802, 550), (1024, 1024)] } else { &[(33, 17)] };
    for &(height, width) in sizes {
        let shape = ImageShape::rgb(height, width);
        let n = shape.len();
        let target_data: Vec<f32> = (0..n).map(|_| rng.range(0.0, 1.0)).collect();
        let image_data: Vec<f32> = target_data.iter().map(|&t| (t + rng.range(-0.15, 0.15)).clamp(0.0, 1.0)).collect();
        let image = Buffer::from_slice(ctx, &image_data, MemoryKind::DeviceLocal, "image")?;
        let target = Buffer::from_slice(ctx, &target_data, MemoryKind::DeviceLocal, "target")?;
        let scratch =
            Buffer::<f32>::new(ctx, loss.scratch_requirements(shape), MemoryKind::DeviceLocal, "loss scratch")?;
        let values = Buffer::<f32>::new(ctx, LOSS_VALUES, MemoryKind::DeviceLocal, "loss values")?;
        let grad = Buffer::<f32>::new(ctx, n, MemoryKind::DeviceLocal, "d_image")?;
        let images = LossImages { image: &image, target: &target, shape };
        // Leaves valid partial maps in scratch for the stages timed alone.
        ctx.run(|rec| loss.record(rec, images.pass(weights, &scratch), &values))?;
        let tiles = Stats::of(&gpu_times(ctx, 2, reps, |rec| loss.record_tiles(rec, images, &scratch))?);
        let reduce =
            Stats::of(&gpu_times(ctx, 2, reps, |rec| loss.record_reduce(rec, shape, weights, &scratch, &values))?);
        let backward = Stats::of(&gpu_times(ctx, 2, reps, |rec| {
            loss.record_backward(rec, images.pass(weights, &scratch), GradOutput::overwrite(&grad))
        })?);
        let total = Stats::of(&gpu_times(ctx, 2, reps, |rec| {
            loss.record_loss_and_grad(rec, images.pass(weights, &scratch), &values, GradOutput::overwrite(&grad))
        })?);
        let partials = 4 * PhotometricLoss::tile_count(shape);
        // Forward tiles: x, t in, three partial maps out. Adjoint: three maps, x, t in, grad out.
        let stages = [
            ("loss_tiles (blur + ssim + tile sums)", tiles, 5 * n + partials),
            ("loss_reduce", reduce, partials + LOSS_VALUES),
            ("loss_tiles_backward (blur + combine)", backward, 6 * n),
            ("loss forward + backward", total, 11 * n + 2 * partials + LOSS_VALUES),
        ];
        for (name, stats, floats) in stages {
            let gbps = (4 * floats) as f64 / stats.median;
            println!(
                "{name:>38} {height}x{width}x3 median {:>9.3} ms  min {:>9.3}  max {:>9.3}  {gbps:>7.2} GB/s",
                stats.median / 1e6,
                stats.min / 1e6,
                stats.max / 1e6
            );
            results.push(json!({
                "kernel": name, "channels": 3, "height": height, "width": width, "elements": n,
                "gpu_ms": stats.json(1e-6), "gb_per_s": gbps, "fraction_of_host_copy_bandwidth": gbps / host_gbps,
            }));
        }
    }
    run.finish("loss", results)?;
    Ok(())
}
