//! Renders the `random-box` scene (random 3D Gaussians, `bench-scenes.md`) with the splatting
//! kernels and writes it as a PNG, so a person can look at what the rasterizer produces.
//!
//! Run: `cargo run --release -p texavatars-engine --example render_gaussians -- \
//!       [--n 20000] [--width 512] [--height 512] [--out gaussians.png]`

use std::path::{Path, PathBuf};

use engine::kernels::splat::random_box::RandomBox;
use engine::kernels::splat::rasterize::RasterFormat;
use engine::kernels::splat::render::{SplatFrame, SplatScene, Splatter};
use engine::{Buffer, Context, MemoryKind};

/// What a render produced.
#[derive(Debug)]
pub struct Rendered {
    /// Tile intersections of the render.
    pub intersections: u32,
    /// Mean pixel value over all channels, in [0, 1].
    pub mean: f32,
}

/// Renders the first `n` Gaussians of the scene at `width × height` on `ctx` and writes the PNG
/// to `out` (a temporary file next to it, then a rename, so a failed run never leaves half a file).
pub fn run(
    ctx: &Context,
    n: usize,
    width: u32,
    height: u32,
    out: &Path,
) -> Result<Rendered, Box<dyn std::error::Error>> {
    let scene = RandomBox::new(n);
    let camera = RandomBox::camera(width, height);
    let splatter = Splatter::new(ctx, RasterFormat::RGB)?;
    let up = |data: &[f32], name: &str| Buffer::from_slice(ctx, data, MemoryKind::DeviceLocal, name);
    let (means, cov, colors, opacities) = (
        up(&scene.means, "means")?,
        up(&scene.covariances, "cov")?,
        up(&scene.colors, "colors")?,
        up(&scene.opacities, "opacities")?,
    );
    let background = up(&[0.05, 0.05, 0.08], "background")?;
    let gaussians = SplatScene {
        means: &means,
        covariances: &cov,
        colors: &colors,
        opacities: &opacities,
        background: &background,
        n,
    };
    let mut frame = SplatFrame::new(ctx, &splatter, n, 8 * n.max(1), width, height)?;
    // At most two renders: the first reports how many intersections there are, the second
    // runs with room for them if the first did not have it.
    let (image, intersections) = loop {
        let mut rec = ctx.recorder()?;
        splatter.record_forward(&mut rec, &gaussians, &camera, &frame);
        let (image, total) = (rec.download(&frame.outputs.image)?, rec.download(&frame.bins.intersections)?);
        ctx.submit(rec)?.wait()?;
        let total = total.read()[0];
        if !frame.needs_growth(total) {
            break (image.read(), total);
        }
        frame.grow(ctx, &splatter, total)?;
    };
    let pixels = (width * height) as usize;
    let mut rgb = vec![0u8; 3 * pixels];
    for (p, px) in rgb.chunks_exact_mut(3).enumerate() {
        for (c, v) in px.iter_mut().enumerate() {
            *v = (image[c * pixels + p].clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    }
    let tmp = out.with_extension("png.tmp");
    image::save_buffer_with_format(&tmp, &rgb, width, height, image::ColorType::Rgb8, image::ImageFormat::Png)?;
    std::fs::rename(&tmp, out)?;
    let mean = image[..3 * pixels].iter().sum::<f32>() / (3 * pixels) as f32;
    Ok(Rendered { intersections, mean })
}

#[allow(dead_code)]
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (mut n, mut width, mut height, mut out) = (20_000usize, 512u32, 512u32, PathBuf::from("gaussians.png"));
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--n" => n = value()?.parse()?,
            "--width" => width = value()?.parse()?,
            "--height" => height = value()?.parse()?,
            "--out" => out = PathBuf::from(value()?),
            other => return Err(format!("unknown argument {other}; see the file's header for usage").into()),
        }
    }
    let ctx = Context::headless()?;
    let rendered = run(&ctx, n, width, height, &out)?;
    println!("{n} Gaussians, {width}×{height}, {} tile intersections → {}", rendered.intersections, out.display());
    Ok(())
}
