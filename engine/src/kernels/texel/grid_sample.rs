//! Bilinear grid sample with PyTorch `grid_sample` semantics (`align_corners = False`, zeros
//! padding) of a planar C-channel map at a list of points, and its adjoint to the map and to
//! the points.
//!
//! - Map: planar `[C][H][W]` (channel `c`, row `y`, column `x` at `(c·H + y)·W + x`); row 0 is
//!   `y = −1`. Points: `[N][2]` as `(x, y)` in `[−1, 1]`, x along W. Output: planar `[C][N]`,
//!   so the kernels after it read each attribute contiguously.
//! - `x_pix = ((x + 1)·W − 1)/2` (same for y); the four corners around it are weighted
//!   bilinearly and corners outside the map count as zero.
//! - Adjoint: `d_points` per point; `d_map` as a gather over an inverse map built once per set
//!   of points ([`GridSampleInverse`], recorded by [`GridSample::record_inverse`]: the 4N
//!   (point, corner) entries sorted stably by the texel they read, and per-texel ranges), so
//!   each texel sums its entries in point order with the forward's weights. No atomics: the
//!   same inputs give the same bytes on every run. The model's sample grid is fixed per
//!   template, so the trainer builds the inverse once.

use crate::buffer::{Buffer, MemoryKind};
use crate::kernel::Kernel;
use crate::kernels::fill::Fill;
use crate::kernels::radix_sort::{RadixSort, SortStage};
use crate::kernels::{as_u32, dispatch_elementwise, kernels};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

pub use crate::kernels::generated::{
    GridSampleParams, GRID_SAMPLE, GRID_SAMPLE_BACKWARD_MAP, GRID_SAMPLE_BACKWARD_POINTS, GRID_SAMPLE_INVERSE_KEYS,
    GRID_SAMPLE_INVERSE_RANGES,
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

/// What both directions read: the planar `map` of `shape` and its first `n` `points`.
#[derive(Debug, Clone, Copy)]
pub struct SampleInputs<'a> {
    /// `[C][H][W]`.
    pub map: &'a Buffer<f32>,
    /// The map's shape.
    pub shape: MapShape,
    /// `[N][2]`, `(x, y)` in `[−1, 1]`.
    pub points: &'a Buffer<f32>,
    /// Points sampled.
    pub n: usize,
}

impl SampleInputs<'_> {
    fn checked(self) -> Self {
        self.map.assert_holds(self.shape.len(), format_args!("the map {:?}", self.shape));
        self.points.assert_holds(2 * self.n, format_args!("{} points", self.n));
        self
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

/// Which (point, corner) entries read each texel of an `H × W` map, for one set of `N` points:
/// built on the GPU by [`GridSample::record_inverse`], read by [`GridSample::record_backward`].
#[derive(Debug)]
pub struct GridSampleInverse {
    /// `(height, width, points)`.
    dims: (usize, usize, usize),
    /// Texel keys, entries and sorted keys (the sort's values out: `sorted_entries`).
    sort: SortStage,
    /// `[4N]`: entries `4·point + corner` (corner `2·dy + dx`), sorted by texel, then entry.
    pub sorted_entries: Buffer<u32>,
    /// `[H·W][2]`: `[first, end)` into [`GridSampleInverse::sorted_entries`] per texel.
    pub texel_ranges: Buffer<u32>,
    sort_scratch: Buffer<u32>,
}

impl GridSampleInverse {
    /// Buffers for `n` points over an `height × width` map.
    pub fn new(ctx: &Context, sampler: &GridSample, height: usize, width: usize, n: usize) -> Result<Self> {
        let entries = (4 * n).max(1);
        let new = |len: usize, name: &str| Buffer::<u32>::new(ctx, len.max(1), MemoryKind::DeviceLocal, name);
        Ok(Self {
            dims: (height, width, n),
            sort: SortStage::new(
                ctx,
                entries,
                ["grid sample inverse keys", "grid sample inverse entries", "grid sample inverse sorted keys"],
            )?,
            sorted_entries: new(entries, "grid sample inverse sorted entries")?,
            texel_ranges: new(2 * height * width, "grid sample inverse texel ranges")?,
            sort_scratch: new(sampler.sort.scratch_requirements(entries), "grid sample inverse sort scratch")?,
        })
    }

    /// `(height, width, points)` this inverse serves.
    pub fn dims(&self) -> (usize, usize, usize) {
        self.dims
    }
}

/// Key bits that hold the texel ids `0..=texels` (`texels` itself marks an outside corner).
fn texel_key_bits(texels: usize) -> u32 {
    (usize::BITS - texels.leading_zeros()).max(1)
}

/// The grid-sample kernels.
#[derive(Debug, Clone)]
pub struct GridSample {
    forward: Kernel<GridSampleParams>,
    inverse_keys: Kernel<GridSampleParams>,
    inverse_ranges: Kernel<GridSampleParams>,
    backward_points: Kernel<GridSampleParams>,
    backward_map: Kernel<GridSampleParams>,
    sort: RadixSort,
    fill: Fill,
}

impl GridSample {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        let forward = Kernel::new(ctx, &GRID_SAMPLE)?;
        let [inverse_keys, inverse_ranges] = kernels(ctx, [&GRID_SAMPLE_INVERSE_KEYS, &GRID_SAMPLE_INVERSE_RANGES])?;
        let [backward_points, backward_map] = kernels(ctx, [&GRID_SAMPLE_BACKWARD_POINTS, &GRID_SAMPLE_BACKWARD_MAP])?;
        let (sort, fill) = (RadixSort::new(ctx)?, Fill::new(ctx)?);
        Ok(Self { forward, inverse_keys, inverse_ranges, backward_points, backward_map, sort, fill })
    }

    fn params(shape: MapShape, n: usize) -> GridSampleParams {
        GridSampleParams {
            n: as_u32(n, "points"),
            channels: as_u32(shape.channels, "channels"),
            height: as_u32(shape.height, "height"),
            width: as_u32(shape.width, "width"),
        }
    }

    /// Records `samples [C][N] = grid_sample(io.map, io.points)`.
    pub fn record(&self, rec: &mut Recorder, io: SampleInputs<'_>, samples: &Buffer<f32>) {
        let SampleInputs { map, shape, points, n } = io.checked();
        samples.assert_holds(shape.channels * n, format_args!("{} channels of {n} samples", shape.channels));
        if shape.channels == 0 {
            return;
        }
        let binds = [bind("Map", map), bind("Points", points), bind("Samples", samples)];
        dispatch_elementwise(rec, &self.forward, &binds, &Self::params(shape, n), n);
    }

    /// Records the build of `inverse` for its `N` points (the first `N` of `points`): needed
    /// once per set of points, before any [`GridSample::record_backward`] with them.
    pub fn record_inverse(&self, rec: &mut Recorder, points: &Buffer<f32>, inverse: &GridSampleInverse) {
        let (height, width, n) = inverse.dims();
        points.assert_holds(2 * n, format_args!("the inverse's {n} points"));
        let texels = height * width;
        self.fill.record(rec, &inverse.texel_ranges, 0, 2 * texels, 0);
        if n == 0 || texels == 0 {
            return;
        }
        let params = Self::params(MapShape { channels: 0, height, width }, n);
        let keys =
            [bind("Points", points), bind("Keys", &inverse.sort.keys_in), bind("Entries", &inverse.sort.values_in)];
        dispatch_elementwise(rec, &self.inverse_keys, &keys, &params, 4 * n);
        let io = inverse.sort.io(&inverse.sorted_entries);
        self.sort.record(rec, io, 4 * n, texel_key_bits(texels), &inverse.sort_scratch);
        let ranges = [bind("Keys", &inverse.sort.keys_out), bind("TexelRanges", &inverse.texel_ranges)];
        dispatch_elementwise(rec, &self.inverse_ranges, &ranges, &params, 4 * n);
    }

    /// Records the adjoint: writes `d_map` (a gather over `inverse`, built for these points and
    /// this map's size) and `d_points`.
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        io: SampleInputs<'_>,
        inverse: &GridSampleInverse,
        d_samples: &Buffer<f32>,
        d_map: &Buffer<f32>,
        d_points: &Buffer<f32>,
    ) {
        let SampleInputs { map, shape, points, n } = io.checked();
        assert_eq!(
            inverse.dims(),
            (shape.height, shape.width, n),
            "the inverse map was built for another map size or point count"
        );
        d_samples.assert_holds(
            shape.channels * n,
            format_args!("the gradients of {} channels of {n} samples", shape.channels),
        );
        d_map.assert_holds(shape.len(), format_args!("the gradient of the map {shape:?}"));
        d_points.assert_holds(2 * n, format_args!("the gradients of {n} points"));
        if shape.is_empty() {
            return;
        }
        let params = Self::params(shape, n);
        if n == 0 {
            // Nothing is sampled: the map gradient is zero (0.0f32 is all-zero bits).
            self.fill.record(rec, &d_map.cast::<u32>(), 0, shape.len(), 0);
            return;
        }
        let points_binds =
            [bind("Map", map), bind("Points", points), bind("SamplesGrad", d_samples), bind("PointsGrad", d_points)];
        dispatch_elementwise(rec, &self.backward_points, &points_binds, &params, n);
        let map_binds = [
            bind("Points", points),
            bind("Entries", &inverse.sorted_entries),
            bind("TexelRanges", &inverse.texel_ranges),
            bind("SamplesGrad", d_samples),
            bind("MapGrad", d_map),
        ];
        let texels = shape.height * shape.width;
        dispatch_elementwise(rec, &self.backward_map, &map_binds, &params, texels);
    }
}
