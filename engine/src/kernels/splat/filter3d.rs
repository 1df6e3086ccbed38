//! Mip-Splatting's 3D smoothing filter (`splat/filter3d.comp`; the CPU reference is
//! [`super::filter3d_cpu`]): each Gaussian's 3D covariance gets `+ v·I`, `v = s / ν²`, and its
//! opacity the factor `sqrt(det Σ / det(Σ + v·I))`, where `ν` is the highest sampling rate
//! (`max(fx, fy) / depth`, pixels per unit length) at which any training camera sees the Gaussian's
//! mean and `s` the variance scale ([`FILTER3D_VARIANCE_SCALE`]). No Gaussian then gets smaller
//! than the finest pixel any training camera saw it with, so rendering it finer shows no gaps.
//!
//! - Filter ([`Filter3d::record`]), one kernel: from means `[3][N]` and [`FilterCameras`] the
//!   `rates [N]`: the maximum of `ν` over the cameras the mean is in front of (`z > near`, each
//!   camera's own near plane) and inside the image with a margin of [`FILTER3D_MARGIN`] of its
//!   size; when no camera sees it, the maximum over the cameras it is in front of; 0 when it is
//!   in front of none (no filter). Recomputed from the lifted means every time: an avatar's
//!   Gaussians move every frame. Then from covariances `[6][N]` `(xx, xy, xz, yy, yz, zz)` and
//!   opacities `[N]` the filtered covariances and opacities (same layouts); the rates are written
//!   too, for the adjoint.
//! - Adjoint ([`Filter3d::record_backward`]): from the filtered ones' gradients writes the
//!   covariances' (stored-six-numbers convention: an off-diagonal's counts both entries) and the
//!   opacities'; the rate is held constant, as Mip-Splatting recomputes it without a gradient.
//!   Deterministic (no atomics).
//! - 64 Gaussians per workgroup; `6·N` floats within one binding, as for the projection. The
//!   filter's invocations take 4 Gaussians each, so that each camera read serves four tests.

use crate::buffer::{Buffer, MemoryKind};
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for, kernels};
use crate::recorder::{bind, Bind, Recorder};
use crate::{Context, Result};

use super::ProjectCamera;

pub use crate::kernels::generated::{
    Filter3dParams, SPLAT_FILTER3D as FILTER3D, SPLAT_FILTER3D_BACKWARD as FILTER3D_BACKWARD,
};

/// Mip-Splatting's variance scale `s`: the filter's variance in units of the finest pixel's
/// footprint squared (its code's `filter_3D = depth / focal · √0.2`).
pub const FILTER3D_VARIANCE_SCALE: f32 = 0.2;
/// Mip-Splatting's visibility margin: a mean up to 15 % of the image size outside it counts as
/// seen.
pub const FILTER3D_MARGIN: f32 = 0.15;

/// Gaussians per workgroup of either kernel (the filter: 16 invocations of 4; its adjoint: 64 of
/// one).
pub const FILTER3D_WORKGROUP: usize = 64;

/// The training cameras, uploaded once: `[K][20]`.
#[derive(Debug)]
pub struct FilterCameras {
    table: Buffer<f32>,
    count: usize,
}

impl FilterCameras {
    /// The table of `cameras` (at least one, each with finite positive focal lengths and a finite
    /// near plane).
    pub fn new(ctx: &Context, cameras: &[ProjectCamera]) -> Result<Self> {
        let refuse = |problem: String| crate::Error::Input { what: "the 3D filter's cameras".into(), problem };
        if cameras.is_empty() {
            return Err(refuse("none: the filter needs the training cameras".into()));
        }
        if let Some((k, c)) = cameras
            .iter()
            .enumerate()
            .find(|(_, c)| !(c.fx.is_finite() && c.fy.is_finite() && c.fx > 0.0 && c.fy > 0.0 && c.near.is_finite()))
        {
            return Err(refuse(format!(
                "camera {k} has fx {}, fy {}, near {}: the focal lengths must be finite and > 0, the near plane finite",
                c.fx, c.fy, c.near
            )));
        }
        let table = Self::floats(cameras);
        Ok(Self {
            table: Buffer::from_slice(ctx, &table, MemoryKind::DeviceLocal, "filter3d cameras")?,
            count: cameras.len(),
        })
    }

    /// The `[K][20]` floats of `cameras`, precomputed so that the rates' loop has no division:
    /// with `f = max(fx, fy)` and `(x, y, z)` a point in camera space, rows 0..2 give
    /// `(fx·x + cx·z, fy·y + cy·z, z / f)` = `(u', v', q)` (`u = u'/z` is the pixel column);
    /// row 3 is the image's bounds with [`FILTER3D_MARGIN`], times `f`, so that `u` is inside
    /// exactly when `u'` lies between its `x` and `y` times `q` (as `z = f·q > 0`); row 4's `x`
    /// is the near plane over `f`. The rate is `1 / q`.
    pub fn floats(cameras: &[ProjectCamera]) -> Vec<f32> {
        cameras
            .iter()
            .flat_map(|c| {
                let [r0, r1, r2] = [0, 1, 2].map(|i| c.world_to_camera[i].map(f64::from));
                let (fx, fy, cx, cy) = (f64::from(c.fx), f64::from(c.fy), f64::from(c.cx), f64::from(c.cy));
                let f = fx.max(fy);
                let u = [0, 1, 2, 3].map(|k| fx * r0[k] + cx * r2[k]);
                let v = [0, 1, 2, 3].map(|k| fy * r1[k] + cy * r2[k]);
                let q = r2.map(|x| x / f);
                let m = f64::from(FILTER3D_MARGIN);
                let (w, h) = (f64::from(c.width), f64::from(c.height));
                let bounds = [-m * w * f, (1.0 + m) * w * f, -m * h * f, (1.0 + m) * h * f];
                let near = [f64::from(c.near) / f, 0.0, 0.0, 0.0];
                [u, v, q, bounds, near].into_iter().flatten().map(|x| x as f32)
            })
            .collect()
    }

    /// Cameras in the table.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the table is empty (never: [`FilterCameras::new`] refuses none).
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }
}

/// The scene's Gaussians the filter reads, and the layout of its outputs and gradients.
#[derive(Debug, Clone, Copy)]
pub struct FilterGaussians<'a> {
    /// Planar `[6][N]`.
    pub covariances: &'a Buffer<f32>,
    /// `[N]`.
    pub opacities: &'a Buffer<f32>,
}

impl<'a> FilterGaussians<'a> {
    /// The first `n` Gaussians' covariances and opacities, bound as `names`.
    fn binds(self, n: usize, [covariances, opacities]: [&'static str; 2]) -> [Bind<'a>; 2] {
        [bind(covariances, self.covariances.range(0, 6 * n)), bind(opacities, self.opacities.range(0, n))]
    }
}

/// The two kernels.
#[derive(Debug)]
pub struct Filter3d {
    forward: Kernel<Filter3dParams>,
    backward: Kernel<Filter3dParams>,
    variance_scale: f32,
}

impl Filter3d {
    /// The pipelines, filtering with variance scale `variance_scale` (finite, ≥ 0; 0 passes
    /// every Gaussian through).
    pub fn new(ctx: &Context, variance_scale: f32) -> Result<Self> {
        if !(variance_scale.is_finite() && variance_scale >= 0.0) {
            return Err(crate::Error::Input {
                what: "the 3D filter's variance scale".into(),
                problem: format!("{variance_scale} must be finite and ≥ 0"),
            });
        }
        let [forward, backward] = kernels(ctx, [&FILTER3D, &FILTER3D_BACKWARD])?;
        Ok(Self { forward, backward, variance_scale })
    }

    fn params(&self, n: usize, cameras: Option<&FilterCameras>) -> Filter3dParams {
        Filter3dParams {
            n: as_u32(n, "Gaussians"),
            cameras: cameras.map_or(0, |c| as_u32(c.count, "cameras")),
            variance_scale: self.variance_scale,
        }
    }

    fn check(gaussians: FilterGaussians<'_>, rates: &Buffer<f32>, n: usize, what: &str) {
        gaussians.covariances.assert_holds(6 * n, format_args!("the {what}covariances of {n} Gaussians"));
        gaussians.opacities.assert_holds(n, format_args!("the {what}opacities of {n} Gaussians"));
        rates.assert_holds(n, format_args!("the sampling rates of {n} Gaussians"));
    }

    /// Records the filter of the first `n` Gaussians of `input` (their means `[3][N]` seen by
    /// `cameras`) into `out`, and their sampling rates into `rates` (module docs).
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        rec: &mut Recorder,
        means: &Buffer<f32>,
        cameras: &FilterCameras,
        input: FilterGaussians<'_>,
        rates: &Buffer<f32>,
        out: FilterGaussians<'_>,
        n: usize,
    ) {
        means.assert_holds(3 * n, format_args!("the means of {n} Gaussians"));
        Self::check(input, rates, n, "");
        Self::check(out, rates, n, "filtered ");
        if n == 0 {
            return;
        }
        let [c, o] = input.binds(n, ["Covariances", "Opacities"]);
        let [fc, fo] = out.binds(n, ["FilteredCovariances", "FilteredOpacities"]);
        let (m, table) = (bind("Means", means.range(0, 3 * n)), bind("Cameras", &cameras.table));
        let binds = [c, o, bind("Rates", rates.range(0, n)), fc, fo, m, table];
        rec.dispatch(&self.forward, &binds, &self.params(n, Some(cameras)), groups_for(n, FILTER3D_WORKGROUP));
    }

    /// Records the adjoint: `d_input` from `d_out`, the gradients of [`Filter3d::record`]'s
    /// outputs (same `input`, and the `rates` it wrote).
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        input: FilterGaussians<'_>,
        rates: &Buffer<f32>,
        d_out: FilterGaussians<'_>,
        d_input: FilterGaussians<'_>,
        n: usize,
    ) {
        Self::check(input, rates, n, "");
        Self::check(d_out, rates, n, "upstream gradients of the filtered ");
        Self::check(d_input, rates, n, "gradients of the ");
        if n == 0 {
            return;
        }
        let [c, o] = input.binds(n, ["Covariances", "Opacities"]);
        let [dfc, dfo] = d_out.binds(n, ["FilteredCovariancesGrad", "FilteredOpacitiesGrad"]);
        let [dc, dop] = d_input.binds(n, ["CovariancesGrad", "OpacitiesGrad"]);
        let binds = [c, o, bind("Rates", rates.range(0, n)), dfc, dfo, dc, dop];
        rec.dispatch(&self.backward, &binds, &self.params(n, None), groups_for(n, FILTER3D_WORKGROUP));
    }
}
