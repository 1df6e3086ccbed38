//! Mip-Splatting's 3D filter (`kernels::splat::filter3d`) on the `random-box` scene of
//! `bench-scenes.md` seen by K training cameras: the filter (one kernel: the rates, N·K camera
//! tests, then the filter) and its adjoint, GPU ms per kernel (median of the timed repetitions)
//! and the filter's throughput in Gaussian-camera tests per second; beside them, in the same run, the classic splatting's
//! forward + backward of the same Gaussians at 256², the cost the filter adds to.
//!
//! `cargo bench -p texavatars-benches --bench filter3d` → `target/bench/filter3d.json`.
//! `FILTER3D_BENCH_CAMERAS` sets K (default 16, a capture's cameras), `FILTER3D_BENCH_REPS` the
//! repetitions (default 11).

use engine::kernels::splat::filter3d::{Filter3d, FilterCameras, FilterGaussians, FILTER3D_VARIANCE_SCALE};
use engine::kernels::splat::random_box::RandomBox;
use engine::kernels::splat::rasterize::{RasterFormat, RasterUpstream};
use engine::kernels::splat::render::{SplatFrame, SplatGrads, SplatScene, Splatter};
use engine::{Buffer, Context, MemoryKind};
use serde_json::json;
use texavatars_benches::{device_json, full_run, gpu_times, write_report, Stats};

fn env_or(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let ctx = Context::headless()?;
    println!("device: {}", ctx.caps().device_name);
    let (k, reps) =
        if full { (env_or("FILTER3D_BENCH_CAMERAS", 16), env_or("FILTER3D_BENCH_REPS", 11)) } else { (2, 1) };
    let counts: &[usize] = if full { &[10_000, 100_000] } else { &[300] };
    let side = 256;
    // K cameras around the box's axis: each sees most of it, as a capture's cameras see a head.
    let cameras: Vec<_> = (0..k)
        .map(|i| {
            let mut c = RandomBox::camera(side, side);
            c.world_to_camera[0][3] = 0.1 * (i as f32 - k as f32 / 2.0);
            c
        })
        .collect();
    let table = FilterCameras::new(&ctx, &cameras)?;
    let filter = Filter3d::new(&ctx, FILTER3D_VARIANCE_SCALE)?;
    let splatter = Splatter::new(&ctx, RasterFormat::RGB)?;
    let mut results = Vec::new();
    for &n in counts {
        let scene = RandomBox::new(n);
        let up = |data: &[f32], name: &str| Buffer::from_slice(&ctx, data, MemoryKind::DeviceLocal, name);
        let scratch = |len: usize, name: &str| Buffer::<f32>::new(&ctx, len, MemoryKind::DeviceLocal, name);
        let (means, cov, colors, opacities) = (
            up(&scene.means, "means")?,
            up(&scene.covariances, "cov")?,
            up(&scene.colors, "colors")?,
            up(&scene.opacities, "opacities")?,
        );
        let (rates, f_cov, f_op) = (scratch(n, "rates")?, scratch(6 * n, "f_cov")?, scratch(n, "f_op")?);
        let (d_cov, d_op) = (scratch(6 * n, "d_cov")?, scratch(n, "d_op")?);
        let input = FilterGaussians { covariances: &cov, opacities: &opacities };
        let out = FilterGaussians { covariances: &f_cov, opacities: &f_op };
        let grads = FilterGaussians { covariances: &d_cov, opacities: &d_op };
        let ms = |times: Vec<f64>| Stats::of(&times.iter().map(|t| t * 1e-6).collect::<Vec<_>>());
        let forward = ms(gpu_times(&ctx, 1, reps, |rec| filter.record(rec, &means, &table, input, &rates, out, n))?);
        let backward = ms(gpu_times(&ctx, 1, reps, |rec| filter.record_backward(rec, input, &rates, out, grads, n))?);
        // The classic splatting of the same Gaussians, forward + backward of mean(image).
        let background = up(&[0.0; 3], "background")?;
        let pixels = (side * side) as usize;
        let (d_image, d_alpha) =
            (up(&vec![1.0 / (3 * pixels) as f32; 3 * pixels], "d_image")?, up(&vec![0.0; pixels], "d_alpha")?);
        let (gm, gc, gcol, gop) =
            (scratch(3 * n, "gm")?, scratch(6 * n, "gc")?, scratch(3 * n, "gcol")?, scratch(n, "gop")?);
        let splat = SplatScene {
            means: &means,
            covariances: &cov,
            colors: &colors,
            opacities: &opacities,
            background: &background,
            n,
        };
        let mut frame = SplatFrame::new(&ctx, &splatter, n, 8 * n, side, side)?;
        let mut rec = ctx.recorder()?;
        splatter.record_forward(&mut rec, &splat, &cameras[0], &frame);
        let total = rec.download(&frame.bins.intersections)?;
        ctx.submit(rec)?.wait()?;
        let total = total.read()[0];
        if frame.needs_growth(total) {
            frame.grow(&ctx, &splatter, total)?;
        }
        let upstream = RasterUpstream { image: &d_image, alpha: &d_alpha, depth: None };
        let splat_grads = SplatGrads { means: &gm, covariances: &gc, colors: &gcol, opacities: &gop };
        let splatting = ms(gpu_times(&ctx, 1, reps, |rec| {
            splatter.record_forward(rec, &splat, &cameras[0], &frame);
            splatter.record_backward(rec, &splat, &cameras[0], &frame, &upstream, &splat_grads);
        })?);
        let filter_ms = forward.median + backward.median;
        let tests_per_s = (n * k) as f64 / (forward.median * 1e-3);
        println!(
            "N={n:<8} K={k}: filter (rates included) {:.3} ms ({tests_per_s:.3e} Gaussian-camera tests/s), adjoint {:.3} ms; \
             splatting f+b at {side}² {:.3} ms: the filter is {:.1} % of it",
            forward.median,
            backward.median,
            splatting.median,
            100.0 * filter_ms / splatting.median
        );
        results.push(json!({
            "n": n, "cameras": k, "filter_ms": forward.json(1.0),
            "adjoint_ms": backward.json(1.0), "splatting_forward_backward_ms": splatting.json(1.0),
            "rate_tests_per_second": tests_per_s, "filter_share_of_splatting": filter_ms / splatting.median,
        }));
    }
    let report = json!({ "bench": "filter3d", "scene": "random-box (bench-scenes.md)", "device": device_json(&ctx), "full": full, "reps": reps, "results": results });
    println!("report: {}", write_report("filter3d", &report)?.display());
    Ok(())
}
