//! EWA projection of 3D Gaussians to the image plane, and its adjoint to the 3D means and
//! covariances (DESIGN §6; the CPU reference is [`super::project_cpu`]).
//!
//! - Inputs ([`Geometry`]): `means` planar `[3][N]`, `covariances` planar `[6][N]` as
//!   `(xx, xy, xz, yy, yz, zz)`, a [`ProjectCamera`].
//! - Outputs ([`Projection`]): `means2d [N][2]` pixels, `conics [N][3]` `(a, b, c)` with
//!   `σ = ½(a·dx² + c·dy²) + b·dx·dy`, `depths [N]` camera z, `radii [N][2]` i32 (`(0, 0)` =
//!   culled; the other outputs are then 0).
//! - Adjoint: from `d_means2d`, `d_conics`, `d_depths` (same layouts) writes `d_means [3][N]`
//!   and `d_covariances [6][N]` (an off-diagonal's gradient counts both matrix entries); zero
//!   for culled Gaussians. Deterministic (no atomics).
//! - [`ProjectMode::Antialiased`] (gsplat's `rasterize_mode="antialiased"`): also writes
//!   `compensations [N]` = `sqrt(max(0, det S / det(S + ε·I)))` of the undilated 2D covariance
//!   `S` (ε = [`EPS_2D`] unless [`Project::with_eps2d`] says otherwise), the factor a caller multiplies each Gaussian's opacity by so that the
//!   dilation does not thicken and brighten Gaussians smaller than a pixel; 0 for culled ones.
//!   Its adjoint also reads `d_compensations [N]`. [`ProjectMode::Classic`] is the projection
//!   as it always was, bit for bit (its kernels are compiled without the antialiased code).
//! - N is bounded by one binding: `6·N` floats within `maxStorageBufferRange` (5.5 M
//!   Gaussians on lavapipe's 128 MiB; NVIDIA's 4 GiB range is no limit in practice).

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for};
use crate::recorder::{bind, Bind, Recorder};
use crate::{Context, Result};

use super::{ProjectCamera, EPS_2D};

pub use crate::kernels::generated::ProjectParams;

/// Invocations per workgroup of the projection kernels (one Gaussian each).
pub const PROJECT_WORKGROUP: usize = 64;

pub use crate::kernels::generated::{
    SPLAT_PROJECT as PROJECT, SPLAT_PROJECT_ANTIALIASED as PROJECT_ANTIALIASED,
    SPLAT_PROJECT_ANTIALIASED_BACKWARD as PROJECT_ANTIALIASED_BACKWARD, SPLAT_PROJECT_BACKWARD as PROJECT_BACKWARD,
};

/// What the projection does with the screen-space dilation `Σ2D + ε·I` (module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ProjectMode {
    /// Dilate only (3DGS and gsplat's `classic`).
    #[default]
    Classic,
    /// Dilate and write the opacity compensation (gsplat's `antialiased`).
    Antialiased,
}

/// The projection's per-Gaussian outputs, sized for a capacity of Gaussians.
#[derive(Debug)]
pub struct Projection {
    /// `[N][2]` pixel-space means.
    pub means2d: Buffer<f32>,
    /// `[N][3]` conics.
    pub conics: Buffer<f32>,
    /// `[N]` camera-space depths.
    pub depths: Buffer<f32>,
    /// `[N][2]` per-axis radii (i32).
    pub radii: Buffer<i32>,
    /// `[N]` opacity compensations ([`ProjectMode::Antialiased`] only writes them).
    pub compensations: Buffer<f32>,
}

impl Projection {
    /// Device-local outputs for up to `capacity` Gaussians.
    pub fn new(ctx: &Context, capacity: usize) -> Result<Self> {
        let len = capacity.max(1);
        Ok(Self {
            means2d: Buffer::new(ctx, 2 * len, crate::MemoryKind::DeviceLocal, "splat means2d")?,
            conics: Buffer::new(ctx, 3 * len, crate::MemoryKind::DeviceLocal, "splat conics")?,
            depths: Buffer::new(ctx, len, crate::MemoryKind::DeviceLocal, "splat depths")?,
            radii: Buffer::new(ctx, 2 * len, crate::MemoryKind::DeviceLocal, "splat radii")?,
            compensations: Buffer::new(ctx, len, crate::MemoryKind::DeviceLocal, "splat compensations")?,
        })
    }

    /// Gaussians these buffers hold.
    pub fn capacity(&self) -> usize {
        self.depths.len()
    }
}

/// What the projection reads of the Gaussians, and the layout of its gradient to them.
#[derive(Debug, Clone, Copy)]
pub struct Geometry<'a> {
    /// Planar `[3][N]`.
    pub means: &'a Buffer<f32>,
    /// Planar `[6][N]`, `(xx, xy, xz, yy, yz, zz)`.
    pub covariances: &'a Buffer<f32>,
}

impl<'a> Geometry<'a> {
    /// The first `n` Gaussians' means and covariances, bound as `names`.
    fn binds(self, n: usize, [means, covariances]: [&'static str; 2]) -> [Bind<'a>; 2] {
        [bind(means, self.means.range(0, 3 * n)), bind(covariances, self.covariances.range(0, 6 * n))]
    }
}

/// Upstream gradients of a [`Projection`] (same layouts).
#[derive(Debug)]
pub struct ProjectionGrad<'a> {
    /// `[N][2]`.
    pub means2d: &'a Buffer<f32>,
    /// `[N][3]`.
    pub conics: &'a Buffer<f32>,
    /// `[N]`.
    pub depths: &'a Buffer<f32>,
    /// `[N]`: the compensations' upstream gradient, which [`ProjectMode::Antialiased`] needs
    /// and [`ProjectMode::Classic`] refuses.
    pub compensations: Option<&'a Buffer<f32>>,
}

/// The projection kernels.
#[derive(Debug)]
pub struct Project {
    mode: ProjectMode,
    eps2d: f32,
    forward: Kernel<ProjectParams>,
    backward: Kernel<ProjectParams>,
}

impl Project {
    /// Creates the pipelines of [`ProjectMode::Classic`].
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_mode(ctx, ProjectMode::Classic)
    }

    /// Creates the pipelines of `mode`.
    pub fn with_mode(ctx: &Context, mode: ProjectMode) -> Result<Self> {
        let (forward, backward) = match mode {
            ProjectMode::Classic => (&PROJECT, &PROJECT_BACKWARD),
            ProjectMode::Antialiased => (&PROJECT_ANTIALIASED, &PROJECT_ANTIALIASED_BACKWARD),
        };
        Ok(Self { mode, eps2d: EPS_2D, forward: Kernel::new(ctx, forward)?, backward: Kernel::new(ctx, backward)? })
    }

    /// These pipelines dilating by `eps2d` (finite, > 0) instead of [`EPS_2D`], e.g.
    /// [`super::EPS_2D_MIP`]: a push constant, the same kernels.
    pub fn with_eps2d(self, eps2d: f32) -> Result<Self> {
        if !(eps2d.is_finite() && eps2d > 0.0) {
            return Err(crate::Error::Input {
                what: "the projection's 2D dilation".into(),
                problem: format!("{eps2d} must be finite and > 0"),
            });
        }
        Ok(Self { eps2d, ..self })
    }

    /// The mode these pipelines project in.
    pub fn mode(&self) -> ProjectMode {
        self.mode
    }

    /// The dilation `ε` of `Σ2D + ε·I`.
    pub fn eps2d(&self) -> f32 {
        self.eps2d
    }

    /// Push constants for `n` Gaussians seen by `camera`.
    pub fn params(&self, camera: &ProjectCamera, n: usize) -> ProjectParams {
        assert!(
            camera.width > 0 && camera.height > 0,
            "image size {}×{} must be positive",
            camera.width,
            camera.height
        );
        let v = camera.world_to_camera;
        let (tiles_x, tiles_y) = camera.tiles();
        ProjectParams {
            view_row0: v[0],
            view_row1: v[1],
            view_row2: v[2],
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
            near_plane: camera.near,
            far_plane: camera.far,
            eps2d: self.eps2d,
            n: as_u32(n, "Gaussians"),
            width: camera.width,
            height: camera.height,
            tiles_x,
            tiles_y,
        }
    }

    fn check_inputs(Geometry { means, covariances }: Geometry<'_>, projection: &Projection, n: usize) {
        means.assert_holds(3 * n, format_args!("the means of {n} Gaussians"));
        covariances.assert_holds(6 * n, format_args!("the covariances of {n} Gaussians"));
        assert!(n <= projection.capacity(), "projection outputs hold {} Gaussians, not {n}", projection.capacity());
    }

    /// Records the projection of the first `n` Gaussians into `out` (and their compensations
    /// in [`ProjectMode::Antialiased`]).
    pub fn record(&self, rec: &mut Recorder, input: Geometry<'_>, camera: &ProjectCamera, out: &Projection, n: usize) {
        Self::check_inputs(input, out, n);
        if n == 0 {
            return;
        }
        let [means, covariances] = input.binds(n, ["Means", "Covariances"]);
        let mut binds = vec![
            means,
            covariances,
            bind("Means2d", &out.means2d),
            bind("Conics", &out.conics),
            bind("Depths", &out.depths),
            bind("Radii", &out.radii),
        ];
        if self.mode == ProjectMode::Antialiased {
            binds.push(bind("Compensations", &out.compensations));
        }
        rec.dispatch(&self.forward, &binds, &self.params(camera, n), groups_for(n, PROJECT_WORKGROUP));
    }

    /// Records the adjoint: `d_input`'s `[3][N]` means and `[6][N]` covariances from `grad`,
    /// using the forward's `radii` to know which Gaussians were culled.
    #[allow(clippy::too_many_arguments)]
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        input: Geometry<'_>,
        camera: &ProjectCamera,
        forward: &Projection,
        grad: &ProjectionGrad<'_>,
        d_input: Geometry<'_>,
        n: usize,
    ) {
        Self::check_inputs(input, forward, n);
        grad.means2d.assert_holds(2 * n, format_args!("the upstream means2d gradient of {n} Gaussians"));
        grad.conics.assert_holds(3 * n, format_args!("the upstream conic gradient of {n} Gaussians"));
        grad.depths.assert_holds(n, format_args!("the upstream depth gradient of {n} Gaussians"));
        match (self.mode, grad.compensations) {
            (ProjectMode::Antialiased, Some(d)) => {
                d.assert_holds(n, format_args!("the upstream compensation gradient of {n} Gaussians"))
            }
            (ProjectMode::Antialiased, None) => panic!("the antialiased projection's adjoint needs d_compensations"),
            (ProjectMode::Classic, Some(_)) => panic!("the classic projection has no compensations to differentiate"),
            (ProjectMode::Classic, None) => {}
        }
        d_input.means.assert_holds(3 * n, format_args!("the mean gradients of {n} Gaussians"));
        d_input.covariances.assert_holds(6 * n, format_args!("the covariance gradients of {n} Gaussians"));
        if n == 0 {
            return;
        }
        let ([means, covariances], [d_means, d_covariances]) =
            (input.binds(n, ["Means", "Covariances"]), d_input.binds(n, ["MeansGrad", "CovariancesGrad"]));
        let mut binds = vec![
            means,
            covariances,
            bind("Radii", &forward.radii),
            bind("Means2dGrad", grad.means2d),
            bind("ConicsGrad", grad.conics),
            bind("DepthsGrad", grad.depths),
            d_means,
            d_covariances,
        ];
        binds.extend(grad.compensations.map(|d| bind("CompensationsGrad", d)));
        rec.dispatch(&self.backward, &binds, &self.params(camera, n), groups_for(n, PROJECT_WORKGROUP));
    }
}
