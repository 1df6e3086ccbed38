//! Bilinear grid sample with PyTorch `grid_sample` semantics (`align_corners = False`, zeros
//! padding) of a planar C-channel map at a list of points, and its adjoint to the map and to
//! the points.
//!
//! - Map: planar `[C][H][W]` (channel `c`, row `y`, column `x` at `(c·H + y)·W + x`); row 0 is
//!   `y = −1`. Points: `[N][2]` as `(x, y)` in `[−1, 1]`, x along W. Output: planar `[C][N]`,
//!   so the kernels after it read each attribute contiguously.
//! - `x_pix = ((x + 1)·W − 1)/2` (same for y); the four corners around it are weighted
//!   bilinearly and corners outside the map count as zero.
//! - Adjoint: `d_map` by scatter-add — float32 atomic add where the device has it, a
//!   compare-and-swap loop otherwise — so its summation order (not its value) varies between
//!   runs; `d_points` per point, deterministic.

use crate::buffer::Buffer;
use crate::kernel::{Access, BindingDecl, Kernel, KernelDecl};
use crate::kernels::fill::Fill;
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Recorder};
use crate::{include_spirv, push_constants, Context, Result};

push_constants! {
    /// Push constants of `grid_sample.comp`.
    pub struct GridSampleParams { pub n: u32, pub channels: u32, pub height: u32, pub width: u32 }
}

const MAP: BindingDecl = BindingDecl { name: "Map", access: Access::Read };
const POINTS: BindingDecl = BindingDecl { name: "Points", access: Access::Read };

/// Forward kernel.
pub static GRID_SAMPLE: KernelDecl = KernelDecl {
    name: "grid_sample",
    spirv: include_spirv!("grid_sample"),
    bindings: &[MAP, POINTS, BindingDecl { name: "Samples", access: Access::Write }],
};

const BACKWARD_BINDINGS: &[BindingDecl] = &[
    MAP,
    POINTS,
    BindingDecl { name: "SamplesGrad", access: Access::Read },
    BindingDecl { name: "MapGrad", access: Access::ReadWrite },
    BindingDecl { name: "PointsGrad", access: Access::Write },
];

/// Adjoint with float32 atomic add.
pub static GRID_SAMPLE_BACKWARD_ATOMIC: KernelDecl = KernelDecl {
    name: "grid_sample_backward_atomic",
    spirv: include_spirv!("grid_sample_backward_atomic"),
    bindings: BACKWARD_BINDINGS,
};

/// Adjoint with a compare-and-swap loop.
pub static GRID_SAMPLE_BACKWARD_CAS: KernelDecl = KernelDecl {
    name: "grid_sample_backward_cas",
    spirv: include_spirv!("grid_sample_backward_cas"),
    bindings: BACKWARD_BINDINGS,
};

/// Shape of a planar map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapShape {
    /// Channels.
    pub channels: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

impl MapShape {
    /// Elements of the map.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// True when the map has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The four corners `(y, x, weight)` of a point and the fractional offsets `(fx, fy)`.
fn corners(shape: MapShape, p: [f64; 2]) -> ([(i64, i64, f64); 4], f64, f64) {
    let xp = ((p[0] + 1.0) * shape.width as f64 - 1.0) / 2.0;
    let yp = ((p[1] + 1.0) * shape.height as f64 - 1.0) / 2.0;
    let (x0, y0) = (xp.floor(), yp.floor());
    let (fx, fy) = (xp - x0, yp - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    (
        [
            (y0, x0, (1.0 - fx) * (1.0 - fy)),
            (y0, x0 + 1, fx * (1.0 - fy)),
            (y0 + 1, x0, (1.0 - fx) * fy),
            (y0 + 1, x0 + 1, fx * fy),
        ],
        fx,
        fy,
    )
}

fn at(map: &[f64], shape: MapShape, c: usize, y: i64, x: i64) -> f64 {
    if y < 0 || x < 0 || y >= shape.height as i64 || x >= shape.width as i64 {
        0.0
    } else {
        map[(c * shape.height + y as usize) * shape.width + x as usize]
    }
}

/// CPU reference (float64): planar output `[C][N]`.
pub fn grid_sample_cpu(map: &[f64], shape: MapShape, points: &[[f64; 2]]) -> Vec<f64> {
    assert_eq!(map.len(), shape.len(), "map length and shape disagree");
    let n = points.len();
    let mut out = vec![0.0; shape.channels * n];
    for (s, &p) in points.iter().enumerate() {
        let (corner, _, _) = corners(shape, p);
        for c in 0..shape.channels {
            out[c * n + s] = corner.iter().map(|&(y, x, w)| w * at(map, shape, c, y, x)).sum();
        }
    }
    out
}

/// CPU reference (float64) of the adjoint: `(d_map [C][H][W], d_points [N][2])` for the loss
/// `Σ d_samples · samples` (`d_samples` planar `[C][N]`).
pub fn grid_sample_backward_cpu(
    map: &[f64],
    shape: MapShape,
    points: &[[f64; 2]],
    d_samples: &[f64],
) -> (Vec<f64>, Vec<[f64; 2]>) {
    let n = points.len();
    assert_eq!(d_samples.len(), shape.channels * n, "d_samples is planar [C][N]");
    let mut d_map = vec![0.0; shape.len()];
    let mut d_points = vec![[0.0; 2]; n];
    for (s, &p) in points.iter().enumerate() {
        let (corner, fx, fy) = corners(shape, p);
        let (y0, x0) = (corner[0].0, corner[0].1);
        for c in 0..shape.channels {
            let g = d_samples[c * n + s];
            for &(y, x, w) in &corner {
                if y >= 0 && x >= 0 && y < shape.height as i64 && x < shape.width as i64 {
                    d_map[(c * shape.height + y as usize) * shape.width + x as usize] += g * w;
                }
            }
            let v = |dy: i64, dx: i64| at(map, shape, c, y0 + dy, x0 + dx);
            let d_xp = (1.0 - fy) * (v(0, 1) - v(0, 0)) + fy * (v(1, 1) - v(1, 0));
            let d_yp = (1.0 - fx) * (v(1, 0) - v(0, 0)) + fx * (v(1, 1) - v(0, 1));
            d_points[s][0] += g * d_xp * shape.width as f64 / 2.0;
            d_points[s][1] += g * d_yp * shape.height as f64 / 2.0;
        }
    }
    (d_map, d_points)
}

/// The grid-sample kernels.
#[derive(Debug, Clone)]
pub struct GridSample {
    forward: Kernel<GridSampleParams>,
    backward: Kernel<GridSampleParams>,
    zero: Fill,
    uses_atomic_float: bool,
}

impl GridSample {
    /// Creates the pipelines; the adjoint uses float32 atomic add when the device offers it.
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_atomics(ctx, ctx.caps().float32_atomic_add)
    }

    /// As [`GridSample::new`], choosing the adjoint's accumulation explicitly (`false`: the
    /// compare-and-swap loop, which every device runs).
    pub fn with_atomics(ctx: &Context, atomic_float: bool) -> Result<Self> {
        assert!(!atomic_float || ctx.caps().float32_atomic_add, "float32 atomic add is not enabled on this device");
        let backward = if atomic_float { &GRID_SAMPLE_BACKWARD_ATOMIC } else { &GRID_SAMPLE_BACKWARD_CAS };
        Ok(Self {
            forward: Kernel::new(ctx, &GRID_SAMPLE)?,
            backward: Kernel::new(ctx, backward)?,
            zero: Fill::new(ctx)?,
            uses_atomic_float: atomic_float,
        })
    }

    /// Whether the adjoint accumulates with float32 atomic add (else compare-and-swap).
    pub fn uses_atomic_float(&self) -> bool {
        self.uses_atomic_float
    }

    fn params(shape: MapShape, n: usize) -> GridSampleParams {
        GridSampleParams {
            n: as_u32(n, "points"),
            channels: as_u32(shape.channels, "channels"),
            height: as_u32(shape.height, "height"),
            width: as_u32(shape.width, "width"),
        }
    }

    fn check(map: &Buffer<f32>, shape: MapShape, points: &Buffer<f32>, n: usize) {
        assert!(
            map.len() >= shape.len(),
            "map \"{}\" holds {} floats; {shape:?} needs {}",
            map.name(),
            map.len(),
            shape.len()
        );
        assert!(
            points.len() >= 2 * n,
            "points \"{}\" holds {} floats; {n} points need {}",
            points.name(),
            points.len(),
            2 * n
        );
    }

    /// Records `samples [C][N] = grid_sample(map, points)`.
    pub fn record(
        &self,
        rec: &mut Recorder,
        map: &Buffer<f32>,
        shape: MapShape,
        points: &Buffer<f32>,
        samples: &Buffer<f32>,
        n: usize,
    ) {
        Self::check(map, shape, points, n);
        assert!(
            samples.len() >= shape.channels * n,
            "samples \"{}\" too small for {}×{n}",
            samples.name(),
            shape.channels
        );
        if n == 0 || shape.channels == 0 {
            return;
        }
        let binds = [bind("Map", map), bind("Points", points), bind("Samples", samples)];
        rec.dispatch(&self.forward, &binds, &Self::params(shape, n), groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }

    /// Records the adjoint: zeroes `d_map`, then accumulates into it and writes `d_points`.
    #[allow(clippy::too_many_arguments)]
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        map: &Buffer<f32>,
        shape: MapShape,
        points: &Buffer<f32>,
        d_samples: &Buffer<f32>,
        d_map: &Buffer<f32>,
        d_points: &Buffer<f32>,
        n: usize,
    ) {
        Self::check(map, shape, points, n);
        assert!(d_samples.len() >= shape.channels * n, "d_samples \"{}\" too small", d_samples.name());
        assert!(d_map.len() >= shape.len() && d_points.len() >= 2 * n, "d_map or d_points too small");
        // 0.0f32 is all-zero bits.
        self.zero.record(rec, &d_map.cast::<u32>(), 0, shape.len(), 0);
        if n == 0 || shape.channels == 0 {
            return;
        }
        let binds = [
            bind("Map", map),
            bind("Points", points),
            bind("SamplesGrad", d_samples),
            bind("MapGrad", d_map),
            bind("PointsGrad", d_points),
        ];
        rec.dispatch(&self.backward, &binds, &Self::params(shape, n), groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }
}
