//! Runner adapters for the splatting kernels: EWA projection and tile rasterization.

use engine::kernels::splat::bin::{rectangle_tiles_f32, Bins, TileBinning};
use engine::kernels::splat::project::{Geometry, Project, Projection, ProjectionGrad};
use engine::kernels::splat::rasterize::{
    RasterFormat, RasterGrads, RasterInputs, RasterOutputs, RasterPartials, RasterUpstream, Rasterize,
};
use engine::kernels::splat::{ProjectCamera, EPS_2D};

use super::dims::{C, D2, D3, D4, D6, H, N, W};
use super::tensors::{interleaved, planar, Outputs};
use super::texel::{download, scratch, upload};
use super::{f32_tensor, i32_tensor, KernelInfo, RunnerError, Session, TensorInfo};

const P_MEANS: TensorInfo = f32_tensor("means", &[N, D3]);
const P_COV6: TensorInfo = f32_tensor("cov6", &[N, D6]);
const P_VIEWMAT: TensorInfo = f32_tensor("viewmat", &[D4, D4]);
const P_K: TensorInfo = f32_tensor("K", &[D3, D3]);
const P_D_MEANS2D: TensorInfo = f32_tensor("d_means2d", &[N, D2]);
const P_D_DEPTHS: TensorInfo = f32_tensor("d_depths", &[N]);
const P_D_CONICS: TensorInfo = f32_tensor("d_conics", &[N, D3]);

/// EWA projection.
pub static PROJECTION: KernelInfo = KernelInfo {
    name: "projection",
    about: "EWA pinhole projection, gsplat conventions (eps2d 0.3, 3.33-sigma per-axis radii, radii 0 = culled)",
    params: &[
        ("width", "image width, pixels (required)"),
        ("height", "image height, pixels (required)"),
        ("near", "near plane (default 0.01)"),
        ("far", "far plane (default 1e10)"),
        ("eps2d", "2D dilation; only 0.3 is built (default 0.3)"),
    ],
    inputs: &[P_MEANS, P_COV6, P_VIEWMAT, P_K],
    outputs: &[
        i32_tensor("radii", &[N, D2]),
        f32_tensor("means2d", &[N, D2]),
        f32_tensor("depths", &[N]),
        f32_tensor("conics", &[N, D3]),
    ],
    upstream: &[P_D_MEANS2D, P_D_DEPTHS, P_D_CONICS],
    grads: &[f32_tensor("d_means", &[N, D3]), f32_tensor("d_cov6", &[N, D6])],
    unit: "Gaussians",
    run: run_projection,
};

fn camera(s: &Session<'_>) -> Result<ProjectCamera, RunnerError> {
    let view = s.f32(&P_VIEWMAT)?;
    let k = s.f32(&P_K)?;
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(RunnerError::BadParam {
            name: "K".into(),
            reason: format!("must be a pinhole [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {k:?}"),
        });
    }
    let mut m = [[0.0f32; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        row.copy_from_slice(&view[4 * i..4 * i + 4]);
    }
    let mut cam = ProjectCamera::new(
        m,
        k[0],
        k[4],
        k[2],
        k[5],
        s.input.size_param("width", None)?,
        s.input.size_param("height", None)?,
    );
    cam.near = s.input.param("near", Some(0.01))? as f32;
    cam.far = s.input.param("far", Some(1e10))? as f32;
    Ok(cam)
}

fn run_projection(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let (means, cov6) = (s.f32(&P_MEANS)?, s.f32(&P_COV6)?);
    let n = s.size("N");
    let cam = camera(s)?;
    let (d2, dd, dc) = if s.backward {
        (s.f32(&P_D_MEANS2D)?, s.f32(&P_D_DEPTHS)?, s.f32(&P_D_CONICS)?)
    } else {
        (Vec::new(), Vec::new(), Vec::new())
    };
    // The dilation is a push constant: gsplat's eps2d (default 0.3), e.g. Mip-Splatting's 0.1.
    let eps2d = s.input.param("eps2d", Some(f64::from(EPS_2D)))?;
    if !(eps2d.is_finite() && eps2d > 0.0) {
        return Err(RunnerError::BadParam { name: "eps2d".into(), reason: format!("{eps2d} must be finite and > 0") });
    }
    let kernel = Project::new(s.ctx)?.with_eps2d(eps2d as f32)?;
    let (means_b, cov_b) = (upload(s.ctx, &planar(&means, 3), "means")?, upload(s.ctx, &planar(&cov6, 6), "cov6")?);
    let (d2_b, dd_b, dc_b) =
        (upload(s.ctx, &d2, "d_means2d")?, upload(s.ctx, &dd, "d_depths")?, upload(s.ctx, &dc, "d_conics")?);
    let out = Projection::new(s.ctx, n)?;
    let (dm_b, dcov_b) = (scratch(s.ctx, 3 * n, "d_means")?, scratch(s.ctx, 6 * n, "d_cov6")?);
    let grad = ProjectionGrad { means2d: &d2_b, conics: &dc_b, depths: &dd_b, compensations: None };
    let (input, d_input) =
        (Geometry { means: &means_b, covariances: &cov_b }, Geometry { means: &dm_b, covariances: &dcov_b });
    s.execute(n, &|rec| kernel.record(rec, input, &cam, &out, n), &|rec| {
        kernel.record_backward(rec, input, &cam, &out, &grad, d_input, n)
    })?;
    let mut o = Outputs::default();
    let mut radii = s.ctx.download(&out.radii)?;
    radii.truncate(2 * n);
    o.i32("radii", vec![n, 2], radii);
    o.f32("means2d", vec![n, 2], download(s.ctx, &out.means2d, 2 * n)?);
    o.f32("depths", vec![n], download(s.ctx, &out.depths, n)?);
    o.f32("conics", vec![n, 3], download(s.ctx, &out.conics, 3 * n)?);
    if s.backward {
        o.f32("d_means", vec![n, 3], interleaved(&download(s.ctx, &dm_b, 3 * n)?, 3));
        o.f32("d_cov6", vec![n, 6], interleaved(&download(s.ctx, &dcov_b, 6 * n)?, 6));
    }
    Ok(o)
}

const R_MEANS2D: TensorInfo = f32_tensor("means2d", &[N, D2]);
const R_CONICS: TensorInfo = f32_tensor("conics", &[N, D3]);
const R_COLORS: TensorInfo = f32_tensor("colors", &[N, C]);
const R_OPACITIES: TensorInfo = f32_tensor("opacities", &[N]);
const R_DEPTHS: TensorInfo = f32_tensor("depths", &[N]);
const R_RADII: TensorInfo = i32_tensor("radii", &[N, D2]);
const R_BACKGROUND: TensorInfo = f32_tensor("background", &[C]);
const R_D_IMAGE: TensorInfo = f32_tensor("d_image", &[H, W, C]);
const R_D_ALPHA: TensorInfo = f32_tensor("d_alpha", &[H, W]);

/// Rasterization.
pub static RASTERIZE: KernelInfo = KernelInfo {
    name: "rasterize",
    about: "16x16-tile front-to-back compositing of 2D Gaussians over a background (C = 3 or 4 channels)",
    params: &[("width", "image width W, pixels (required)"), ("height", "image height H, pixels (required)")],
    inputs: &[R_MEANS2D, R_CONICS, R_COLORS, R_OPACITIES, R_DEPTHS, R_RADII, R_BACKGROUND],
    outputs: &[f32_tensor("image", &[H, W, C]), f32_tensor("alpha", &[H, W])],
    upstream: &[R_D_IMAGE, R_D_ALPHA],
    grads: &[
        f32_tensor("d_means2d", &[N, D2]),
        f32_tensor("d_conics", &[N, D3]),
        f32_tensor("d_colors", &[N, C]),
        f32_tensor("d_opacities", &[N]),
    ],
    unit: "pixels",
    run: run_rasterize,
};

fn run_rasterize(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let (means2d, conics, colors, opacities, depths, radii, background) = (
        s.f32(&R_MEANS2D)?,
        s.f32(&R_CONICS)?,
        s.f32(&R_COLORS)?,
        s.f32(&R_OPACITIES)?,
        s.f32(&R_DEPTHS)?,
        s.i32(&R_RADII)?,
        s.f32(&R_BACKGROUND)?,
    );
    let (n, c) = (s.size("N"), s.size("C"));
    let (width, height) = (s.input.size_param("width", None)?, s.input.size_param("height", None)?);
    let format = RasterFormat { channels: c, depth: false };
    if !format.is_built() {
        return Err(RunnerError::WrongShape {
            name: "colors".into(),
            expected: "[N, 3] or [N, 4]".into(),
            got: format!("[{n}, {c}]"),
        });
    }
    let pixels = (width * height) as usize;
    let (d_image, d_alpha) = if s.backward {
        let d_image = s.f32(&R_D_IMAGE)?;
        if (s.size("H"), s.size("W")) != (height as usize, width as usize) {
            return Err(RunnerError::WrongShape {
                name: "d_image".into(),
                expected: format!("[{height}, {width}, {c}] (height, width from the metadata)"),
                got: format!("[{}, {}, {c}]", s.size("H"), s.size("W")),
            });
        }
        (d_image, s.f32(&R_D_ALPHA)?)
    } else {
        (vec![0.0; pixels * c], vec![0.0; pixels])
    };
    let binning = TileBinning::new(s.ctx)?;
    let rasterize = Rasterize::new(s.ctx, format)?;
    let projection = Projection::new(s.ctx, n)?;
    if n > 0 {
        s.ctx.upload(&projection.means2d, 0, &means2d)?;
        s.ctx.upload(&projection.conics, 0, &conics)?;
        s.ctx.upload(&projection.depths, 0, &depths)?;
        s.ctx.upload(&projection.radii, 0, &radii)?;
    }
    // The 3.33σ rectangles bound what the opacity-aware binning emits, whatever its rounding.
    let capacity = rectangle_tiles_f32(&means2d, &radii, width, height).iter().map(|&t| t as usize).sum::<usize>();
    let bins = Bins::new(s.ctx, &binning, n, capacity, width, height)?;
    let partials = RasterPartials::new(s.ctx, format, capacity)?;
    let out = RasterOutputs::new(s.ctx, format, width, height)?;
    let (colors_b, opacities_b, bg_b) = (
        upload(s.ctx, &planar(&colors, c), "colors")?,
        upload(s.ctx, &opacities, "opacities")?,
        upload(s.ctx, &background, "background")?,
    );
    let (d_image_b, d_alpha_b) = (upload(s.ctx, &planar(&d_image, c), "d_image")?, upload(s.ctx, &d_alpha, "d_alpha")?);
    let (g2, gc, gcol, gop) = (
        scratch(s.ctx, 2 * n, "d_means2d")?,
        scratch(s.ctx, 3 * n, "d_conics")?,
        scratch(s.ctx, c * n, "d_colors")?,
        scratch(s.ctx, n, "d_opacities")?,
    );
    let inputs =
        RasterInputs { projection: &projection, colors: &colors_b, opacities: &opacities_b, background: &bg_b, n };
    let upstream = RasterUpstream { image: &d_image_b, alpha: &d_alpha_b, depth: None };
    let grads = RasterGrads { means2d: &g2, conics: &gc, colors: &gcol, opacities: &gop, depths: None };
    let forward = |rec: &mut engine::Recorder| {
        binning.record(rec, &projection, &opacities_b, n, &bins);
        rasterize.record(rec, &bins, &inputs, &out);
    };
    s.execute(pixels, &forward, &|rec| {
        rasterize.record_backward(rec, &bins, &inputs, &out, &upstream, &grads, &partials)
    })?;
    let mut o = Outputs::default();
    o.f32("image", vec![height as usize, width as usize, c], interleaved(&download(s.ctx, &out.image, c * pixels)?, c));
    o.f32("alpha", vec![height as usize, width as usize], download(s.ctx, &out.alpha, pixels)?);
    if s.backward {
        o.f32("d_means2d", vec![n, 2], download(s.ctx, &g2, 2 * n)?);
        o.f32("d_conics", vec![n, 3], download(s.ctx, &gc, 3 * n)?);
        o.f32("d_colors", vec![n, c], interleaved(&download(s.ctx, &gcol, c * n)?, c));
        o.f32("d_opacities", vec![n], download(s.ctx, &gop, n)?);
    }
    Ok(o)
}
