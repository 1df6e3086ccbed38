use engine::kernels::splat::random_box::RandomBox;
use engine::kernels::splat::rasterize::{RasterFormat, RasterUpstream, Rasterize};
use engine::kernels::splat::render::{SplatFrame, SplatGrads, SplatScene, Splatter};
use engine::{Buffer, Context, MemoryKind};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let (n, side, rows, reps) = (args[0], args[1] as u32, args[2] as u32, args[3]);
    let ctx = Context::headless()?;
    let scene = RandomBox::new(n);
    let camera = RandomBox::camera(side, side);
    let splatter = Splatter::with_rasterize(&ctx, Rasterize::with_rows(&ctx, RasterFormat::RGB, rows)?)?;
    let up = |data: &[f32], name: &str| Buffer::from_slice(&ctx, data, MemoryKind::DeviceLocal, name);
    let (means, cov, colors, opacities) =
        (up(&scene.means, "m")?, up(&scene.covariances, "c")?, up(&scene.colors, "col")?, up(&scene.opacities, "o")?);
    let background = up(&[0.0; 3], "bg")?;
    let g = SplatScene {
        means: &means,
        covariances: &cov,
        colors: &colors,
        opacities: &opacities,
        background: &background,
        n,
    };
    let grad = |k: usize| Buffer::<f32>::new(&ctx, (k * n).max(1), MemoryKind::DeviceLocal, "g");
    let (gm, gc, gcol, gop) = (grad(3)?, grad(6)?, grad(3)?, grad(1)?);
    let grads = SplatGrads { means: &gm, covariances: &gc, colors: &gcol, opacities: &gop };
    let pixels = (side * side) as usize;
    let d_image = up(&vec![1.0 / (3 * pixels) as f32; 3 * pixels], "di")?;
    let d_alpha = up(&vec![0.0; pixels], "da")?;
    let frame = SplatFrame::new(&ctx, &splatter, n.max(1), 64 * n.max(1), side, side)?;
    let mut best = [f64::MAX; 3];
    for _ in 0..reps {
        let mut rec = ctx.recorder()?;
        splatter.record_forward(&mut rec, &g, &camera, &frame);
        let upstream = RasterUpstream { image: &d_image, alpha: &d_alpha, depth: None };
        splatter.record_backward(&mut rec, &g, &camera, &frame, &upstream, &grads);
        let scopes = ctx.submit(rec)?.wait()?;
        for (k, l) in ["splat.bin", "splat.rasterize", "splat.rasterize_backward"].iter().enumerate() {
            let ms: f64 = scopes.iter().filter(|s| &*s.label == *l).map(|s| (s.end_ns - s.start_ns) * 1e-6).sum();
            best[k] = best[k].min(ms);
        }
    }
    println!(
        "n={n} side={side} rows={rows}: bin {:.2} raster {:.2} backward {:.2} ms (min of {reps})",
        best[0], best[1], best[2]
    );
    Ok(())
}
