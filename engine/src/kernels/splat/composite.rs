//! Compositing outputs of a render made over background 0 (`splat/composite.comp`), for a host
//! that puts the image over its own scene, and the same image over a background for the
//! renderers that bake one in.
//!
//! - Inputs: the rasterizer's [`super::rasterize::RasterOutputs`] of a
//!   [`super::rasterize::RasterFormat::RGB_DEPTH`] render over background 0: `image` planar
//!   `[3][H][W]` (so premultiplied colour `Σ wᵢcᵢ`), `final_t [H][W]`, `depth [H][W]`
//!   (`Σ wᵢzᵢ`); a background of 3 floats.
//! - Outputs ([`CompositeOutputs`]): `baked [3][H][W] = premultiplied + T·background` (the
//!   rasterizer's own expression `acc + t·bg`, so the same bits as rendering over the background
//!   on the same kernel); `rgba` planar `[4][H][W]` = premultiplied colour, then alpha `1 − T`;
//!   `depth [H][W]` = the expected view depth `Σ wᵢzᵢ / (1 − T)`, `+∞` where no Gaussian
//!   reaches the pixel.
//! - Why the expected depth rather than the depth where `T` crosses ½: it comes from the depth
//!   plane the rasterizer already accumulates (and differentiates) in the same pass, it is
//!   defined wherever alpha is not zero (a median needs `T` to reach ½, which the thin,
//!   half-transparent silhouette never does), and on the opaque interior of a head, where a
//!   host's depth test matters, both agree to within the Gaussians' thickness. Its weakness:
//!   at a pixel whose weight is split between two surfaces far apart it lands between them.
//! - Forward only (nothing trains through it). One pixel per invocation, 256 per workgroup,
//!   tiled past 65,535 workgroups; every plane is its own binding.

use crate::buffer::{Buffer, MemoryKind};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::super::{as_u32, groups_for, PlanarKernel, ELEMENTWISE_WORKGROUP};
use super::rasterize::RasterOutputs;

pub use crate::kernels::generated::{CompositeParams, SPLAT_COMPOSITE as COMPOSITE};

/// The composite's outputs for one image size.
#[derive(Debug)]
pub struct CompositeOutputs {
    /// Pixels `W·H`.
    pub pixels: usize,
    /// Planar `[3][H][W]`, over the background.
    pub baked: Buffer<f32>,
    /// Planar `[4][H][W]`: premultiplied RGB, alpha.
    pub rgba: Buffer<f32>,
    /// `[H][W]` expected view depth (`+∞` where alpha is 0).
    pub depth: Buffer<f32>,
}

impl CompositeOutputs {
    /// Device-local outputs of `pixels` pixels.
    pub fn new(ctx: &Context, pixels: usize) -> Result<Self> {
        let n = pixels.max(1);
        Ok(Self {
            pixels,
            baked: Buffer::new(ctx, 3 * n, MemoryKind::DeviceLocal, "composite baked image")?,
            rgba: Buffer::new(ctx, 4 * n, MemoryKind::DeviceLocal, "composite rgba")?,
            depth: Buffer::new(ctx, n, MemoryKind::DeviceLocal, "composite depth")?,
        })
    }
}

/// The CPU reference's outputs (module docs), in the GPU's float32 order.
#[derive(Debug, Clone, PartialEq)]
pub struct Composited {
    /// `[3][P]`.
    pub baked: Vec<f32>,
    /// `[4][P]`.
    pub rgba: Vec<f32>,
    /// `[P]`.
    pub depth: Vec<f32>,
}

/// CPU reference of the kernel for planar `premultiplied [3][P]`, `final_t [P]`, `depth_sum [P]`.
pub fn composite_cpu(premultiplied: &[f32], final_t: &[f32], depth_sum: &[f32], background: [f32; 3]) -> Composited {
    let n = final_t.len();
    assert!(premultiplied.len() == 3 * n && depth_sum.len() == n, "planes of {n} pixels");
    let mut out = Composited { baked: vec![0.0; 3 * n], rgba: vec![0.0; 4 * n], depth: vec![0.0; n] };
    for p in 0..n {
        let t = final_t[p];
        for c in 0..3 {
            let v = premultiplied[c * n + p];
            out.baked[c * n + p] = v + t * background[c];
            out.rgba[c * n + p] = v;
        }
        let alpha = 1.0 - t;
        out.rgba[3 * n + p] = alpha;
        out.depth[p] = if alpha > 0.0 { depth_sum[p] / alpha } else { f32::INFINITY };
    }
    out
}

/// The composite pipeline (module docs).
#[derive(Debug, Clone)]
pub struct Composite {
    kernel: PlanarKernel<CompositeParams>,
}

impl Composite {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: PlanarKernel::new(ctx, &COMPOSITE)? })
    }

    /// Records the outputs of the render in `raster` (an RGB render with its depth plane, over
    /// background 0) over `background` (3 floats) into `out`.
    pub fn record(&self, rec: &mut Recorder, raster: &RasterOutputs, background: &Buffer<f32>, out: &CompositeOutputs) {
        let n = raster.width as usize * raster.height as usize;
        assert_eq!(out.pixels, n, "composite outputs were sized for {} pixels, not {n}", out.pixels);
        // The composite reads an RGB render with its depth plane.
        raster.image.assert_holds(3 * n, format_args!("the RGB planes of a composite of {n} pixels"));
        raster.final_t.assert_holds(n, format_args!("the final transmittance of a composite of {n} pixels"));
        raster.depth.assert_holds(n, format_args!("the depth plane of a composite of {n} pixels"));
        background.assert_holds(3, "an RGB background");
        if n == 0 {
            return;
        }
        let [(pr, _), (pg, pg_at), (pb, pb_at)] = self.kernel.planes(&raster.image, n);
        let [(br, _), (bg, bg_at), (bb, bb_at)] = self.kernel.planes(&out.baked, n);
        let [(rr, _), (rg, rg_at), (rb, rb_at), (ra, ra_at)] = self.kernel.planes(&out.rgba, n);
        let binds = [
            bind("PremultipliedR", pr),
            bind("PremultipliedG", pg),
            bind("PremultipliedB", pb),
            bind("FinalT", raster.final_t.range(0, n)),
            bind("DepthSum", raster.depth.range(0, n)),
            bind("Background", background),
            bind("BakedR", br),
            bind("BakedG", bg),
            bind("BakedB", bb),
            bind("RgbaR", rr),
            bind("RgbaG", rg),
            bind("RgbaB", rb),
            bind("RgbaA", ra),
            bind("Depth", out.depth.range(0, n)),
        ];
        let params = CompositeParams {
            pixel_count: as_u32(n, "composite pixels"),
            premultiplied_g_offset: pg_at,
            premultiplied_b_offset: pb_at,
            baked_g_offset: bg_at,
            baked_b_offset: bb_at,
            rgba_g_offset: rg_at,
            rgba_b_offset: rb_at,
            rgba_a_offset: ra_at,
        };
        rec.dispatch(&self.kernel.kernel, &binds, &params, groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }
}
