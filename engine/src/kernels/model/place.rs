//! Place: an avatar's Gaussians moved into a host's world by a similarity `M = [s·R | t]`, in
//! place (`model/place_gaussians.comp`): `μ' = s·R·μ + t`, `Σ' = (s·R)·Σ·(s·R)ᵀ`, on means
//! planar `[3][N]` and covariances planar `[6][N]` (`xx, xy, xz, yy, yz, zz`).
//!
//! Why the Gaussians and not the mesh: a sample near the edge of the UV layout mixes, in the
//! bilinear resampling, texels no face covers (their frame is the identity at position 0). Moving
//! the mesh moves the covered texels only, so such Gaussians would be pulled towards the world's
//! origin — by metres for a head placed metres away. Moving the sampled Gaussians is the exact
//! rigid (and scaled) motion of the avatar as trained.
//!
//! `M` is 3×4 row-major in the push constants; every sum is `((m₀·x + m₁·y) + m₂·z)` in float32
//! without fused multiply-adds, in [`place_cpu`]'s order (bit-exact). Forward only (nothing
//! trains through it). One Gaussian per invocation, 256 per workgroup, tiled past 65,535
//! workgroups; every plane is its own binding.

use crate::buffer::Buffer;
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::super::{as_u32, dispatch_elementwise, PlanarKernel};

pub use crate::kernels::generated::PlaceParams;

const MEAN_PLANES: [&str; 3] = ["MeanX", "MeanY", "MeanZ"];
const COV_PLANES: [&str; 6] = ["CovXX", "CovXY", "CovXZ", "CovYY", "CovYZ", "CovZZ"];

pub use crate::kernels::generated::PLACE_GAUSSIANS;

fn row_dot(m: &[f32; 12], r: usize, v: [f32; 3]) -> f32 {
    let mut x = m[4 * r] * v[0];
    x += m[4 * r + 1] * v[1];
    x += m[4 * r + 2] * v[2];
    x
}

/// CPU reference: means `[3][n]` and covariances `[6][n]` placed by `m`, in the kernel's order.
pub fn place_cpu(means: &mut [f32], covariances: &mut [f32], m: &[f32; 12]) {
    let n = means.len() / 3;
    assert!(means.len() == 3 * n && covariances.len() == 6 * n, "means [3][n] and covariances [6][n]");
    for i in 0..n {
        let p = [means[i], means[n + i], means[2 * n + i]];
        for r in 0..3 {
            means[r * n + i] = row_dot(m, r, p) + m[4 * r + 3];
        }
        let [xx, xy, xz, yy, yz, zz] = [0, 1, 2, 3, 4, 5].map(|c| covariances[c * n + i]);
        let columns = [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]];
        let a = [0, 1, 2].map(|r| columns.map(|col| row_dot(m, r, col)));
        let placed = [
            row_dot(m, 0, a[0]),
            row_dot(m, 0, a[1]),
            row_dot(m, 0, a[2]),
            row_dot(m, 1, a[1]),
            row_dot(m, 1, a[2]),
            row_dot(m, 2, a[2]),
        ];
        for (c, v) in placed.into_iter().enumerate() {
            covariances[c * n + i] = v;
        }
    }
}

/// The place pipeline (module docs).
#[derive(Debug, Clone)]
pub struct Place {
    kernel: PlanarKernel<PlaceParams>,
}

impl Place {
    /// Creates the pipeline.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self { kernel: PlanarKernel::new(ctx, &PLACE_GAUSSIANS)? })
    }

    /// Records the placement by `m` of the first `n` Gaussians of the planar `means` (`[3][n]`,
    /// plane stride `n`) and `covariances` (`[6][n]`, the first `6n` floats).
    pub fn record(&self, rec: &mut Recorder, means: &Buffer<f32>, covariances: &Buffer<f32>, n: usize, m: &[f32; 12]) {
        means.assert_holds(3 * n, format_args!("the means of {n} placed Gaussians"));
        covariances.assert_holds(6 * n, format_args!("the covariances of {n} placed Gaussians"));
        let mean: [_; 3] = self.kernel.planes(means, n);
        let cov: [_; 6] = self.kernel.planes(covariances, n);
        let params = PlaceParams {
            n: as_u32(n, "placed Gaussians"),
            mean_y_offset: mean[1].1,
            mean_z_offset: mean[2].1,
            cov_xy_offset: cov[1].1,
            cov_xz_offset: cov[2].1,
            cov_yy_offset: cov[3].1,
            cov_yz_offset: cov[4].1,
            cov_zz_offset: cov[5].1,
            m: *m,
        };
        let binds: Vec<_> = MEAN_PLANES
            .iter()
            .zip(mean)
            .chain(COV_PLANES.iter().zip(cov))
            .map(|(&name, (range, _))| bind(name, range))
            .collect();
        dispatch_elementwise(rec, &self.kernel.kernel, &binds, &params, n);
    }
}
