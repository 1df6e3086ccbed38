//! Tile binning: from a [`Projection`] and the opacities, the per-tile lists of Gaussians in
//! (depth, index) order that the rasterizer walks, without reading anything back to the host.
//!
//! Passes (`glsl/splat/bin.comp`): depth keys and identity order → stable radix sort of the N
//! Gaussians by depth → tile counts in that order → exclusive scan (offsets and the total, on
//! the GPU) → emission of `(tile, Gaussian, slot)` in depth order, only below the capacity →
//! stable radix sort by tile alone (`ceil(log2(tiles))` bits) of the emission slots → per-tile
//! `[first, end)` ranges and the sorted Gaussian ids.
//!
//! - Which tiles a Gaussian touches: those of the projection's 3.33σ rectangle (its radii, the
//!   gsplat contract of DESIGN §6) whose pixel centres come within its opacity-aware ellipse
//!   `o·e^{−σ} ≥ 1/255`, tested exactly per tile with an allowance for the rasterizer's float32
//!   rounding, so a dropped tile is one where every pixel skips the Gaussian and the image equals
//!   the rectangle rule's. One function counts and emits, so the two agree by construction. A
//!   non-finite mean, depth, conic or opacity, or an opacity under 1/255, touches no tile; a
//!   conic that is not positive definite keeps its whole rectangle. [`tiles_touched_f32`]
//!   mirrors the rule on the host, [`rectangle_tiles_f32`] gives the rectangle rule's counts.
//! - Outputs ([`Bins`]): `tile_ranges [tiles][2]`, `sorted_ids [capacity]`, and
//!   `intersections[0]`, the total number of intersections — which may exceed the capacity;
//!   then the farthest ones are missing from the lists. Read it after the submission
//!   ([`Bins::overflowed`]) and grow with [`Bins::new`] before the next one.
//! - For deterministic adjoints ([`super::rasterize`]): a Gaussian's intersections are
//!   contiguous in emission order (`offsets[i] .. offsets[i] + touched[i]` for the Gaussian
//!   `order[i]`), and `sorted_slots[j]` is the emission slot of sorted entry `j`, so per-entry
//!   partials written at `sorted_slots[j]` are reduced per Gaussian in a fixed order.
//! - Scratch is owned by [`Bins`] and sized once for `max_gaussians`, `capacity` and the
//!   image's tile grid.

use crate::buffer::{Buffer, MemoryKind};
use crate::kernel::Kernel;
use crate::kernels::dispatch_args::DispatchArgs;
use crate::kernels::fill::Fill;
use crate::kernels::radix_sort::{RadixSort, SortStage};
use crate::kernels::scan::ExclusiveScan;
use crate::kernels::{as_u32, groups_for, kernels, GpuCount, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Recorder};
use crate::{Context, LoadPath, Result};

use super::project::Projection;
use super::rasterize::RECORD_FLOATS;
use super::tile_grid;

pub use crate::kernels::generated::{
    BinParams, SPLAT_BIN_COUNT as BIN_COUNT, SPLAT_BIN_EMIT as BIN_EMIT, SPLAT_BIN_KEYS as BIN_KEYS,
    SPLAT_BIN_RANGES as BIN_RANGES,
};

/// The 2D inputs of a binning, as the host sees them (`means2d [N][2]`, `conics [N][3]`,
/// `opacities [N]`, `radii [N][2]`; depth is not consulted: the CPU mirrors assume it valid).
#[derive(Debug, Clone, Copy)]
pub struct Footprints2d<'a> {
    /// `[N][2]` pixels.
    pub means2d: &'a [f32],
    /// `[N][3]` `(a, b, c)`.
    pub conics: &'a [f32],
    /// `[N]`.
    pub opacities: &'a [f32],
    /// `[N][2]` per-axis radii (the projection's 3.33σ rectangle).
    pub radii: &'a [i32],
}

/// Tiles `[lo, hi)` per axis of the 3.33σ rectangle, with the binning kernel's float32
/// operations; `None` for a Gaussian without positive radii or with a non-finite mean.
fn rectangle(mean: [f32; 2], radius: [i32; 2], tiles: (u32, u32)) -> Option<([u32; 2], [u32; 2])> {
    if radius[0] <= 0 || radius[1] <= 0 || !mean[0].is_finite() || !mean[1].is_finite() {
        return None;
    }
    let tile = super::TILE_SIZE as f32;
    let span = |m: f32, r: i32, n: u32| {
        let clamp = |v: f32| v.clamp(0.0, n as f32) as u32;
        (clamp(((m - r as f32) / tile).floor()), clamp(((m + r as f32) / tile).ceil()))
    };
    let (x, y) = (span(mean[0], radius[0], tiles.0), span(mean[1], radius[1], tiles.1));
    Some(([x.0, y.0], [x.1, y.1]))
}

/// Tiles each Gaussian's 3.33σ rectangle covers (the rule before the opacity-aware test, for
/// comparison; `means2d [N][2]`, `radii [N][2]`).
pub fn rectangle_tiles_f32(means2d: &[f32], radii: &[i32], width: u32, height: u32) -> Vec<u32> {
    let tiles = tile_grid(width, height);
    means2d
        .chunks_exact(2)
        .zip(radii.chunks_exact(2))
        .map(|(m, r)| match rectangle([m[0], m[1]], [r[0], r[1]], tiles) {
            Some((lo, hi)) => (hi[0] - lo[0]) * (hi[1] - lo[1]),
            None => 0,
        })
        .collect()
}

/// Least of `½(p·u² + q·w²) + b·u·w` over `w ∈ [w_lo, w_hi]` at a fixed `u` (`q > 0`).
fn edge_minimum(p: f32, b: f32, q: f32, u: f32, w_lo: f32, w_hi: f32) -> f32 {
    let w = (-b * u / q).clamp(w_lo, w_hi);
    0.5 * (p * u * u + q * w * w) + b * u * w
}

/// Whether tile `(tx, ty)` holds a pixel centre where a Gaussian at `mean` with `conic` and
/// opacity limit `limit = ln(255·o)` can be visible: the rule of `glsl/splat/bin.comp`, in the
/// same float32 operations (the GPU's `log` and fused operations may round differently).
fn tile_touched(mean: [f32; 2], conic: [f32; 3], limit: f32, tile: [u32; 2], width: u32, height: u32) -> bool {
    let [a, b, c] = conic;
    if !(a > 0.0 && c > 0.0 && a * c - b * b > 0.0) {
        return true;
    }
    let size = super::TILE_SIZE;
    let first = [(tile[0] * size) as f32 + 0.5, (tile[1] * size) as f32 + 0.5];
    let last = [((tile[0] + 1) * size).min(width) as f32 - 0.5, ((tile[1] + 1) * size).min(height) as f32 - 0.5];
    let lo = [first[0] - mean[0], first[1] - mean[1]];
    let hi = [last[0] - mean[0], last[1] - mean[1]];
    let inside = lo[0] <= 0.0 && hi[0] >= 0.0 && lo[1] <= 0.0 && hi[1] >= 0.0;
    let least = if inside {
        0.0
    } else {
        edge_minimum(a, b, c, lo[0], lo[1], hi[1])
            .min(edge_minimum(a, b, c, hi[0], lo[1], hi[1]))
            .min(edge_minimum(c, b, a, lo[1], lo[0], hi[0]).min(edge_minimum(c, b, a, hi[1], lo[0], hi[0])))
    };
    let far = [lo[0].abs().max(hi[0].abs()), lo[1].abs().max(hi[1].abs())];
    let terms = 0.5 * (a.abs() * far[0] * far[0] + c.abs() * far[1] * far[1]) + b.abs() * far[0] * far[1];
    least <= limit + 1e-3 + 1e-5 * terms
}

/// The tiles (row-major ids, in emission order) Gaussian `g` of `f` touches under the binning
/// rule (module docs), mirrored in float32 on the host.
pub fn touched_tiles_f32(f: &Footprints2d<'_>, g: usize, width: u32, height: u32) -> Vec<u32> {
    let mean = [f.means2d[2 * g], f.means2d[2 * g + 1]];
    let conic = [f.conics[3 * g], f.conics[3 * g + 1], f.conics[3 * g + 2]];
    let opacity = f.opacities[g];
    let tiles = tile_grid(width, height);
    let binnable = conic.iter().all(|v| v.is_finite()) && opacity.is_finite() && opacity >= 1.0 / 255.0;
    let Some((lo, hi)) = rectangle(mean, [f.radii[2 * g], f.radii[2 * g + 1]], tiles).filter(|_| binnable) else {
        return Vec::new();
    };
    let limit = (255.0 * opacity).ln();
    (lo[1]..hi[1])
        .flat_map(|ty| (lo[0]..hi[0]).map(move |tx| [tx, ty]))
        .filter(|&tile| tile_touched(mean, conic, limit, tile, width, height))
        .map(|[tx, ty]| ty * tiles.0 + tx)
        .collect()
}

/// Tiles each Gaussian touches under the binning rule, mirrored in float32 on the host: what a
/// binning will count.
pub fn tiles_touched_f32(f: &Footprints2d<'_>, width: u32, height: u32) -> Vec<u32> {
    (0..f.opacities.len()).map(|g| touched_tiles_f32(f, g, width, height).len() as u32).collect()
}

/// Key bits that distinguish `tiles` tile ids (at least 1).
pub fn tile_key_bits(tiles: u32) -> u32 {
    (32 - tiles.saturating_sub(1).leading_zeros()).max(1)
}

/// The binning kernels.
#[derive(Debug)]
pub struct TileBinning {
    keys: Kernel<BinParams>,
    count: Kernel<BinParams>,
    emit: Kernel<BinParams>,
    ranges: Kernel<BinParams>,
    sort: RadixSort,
    scan: ExclusiveScan,
    fill: Fill,
    dispatch_args: DispatchArgs,
}

/// Everything one binning writes, sized once.
#[derive(Debug)]
pub struct Bins {
    max_gaussians: usize,
    capacity: usize,
    tiles_x: u32,
    tiles_y: u32,
    width: u32,
    height: u32,
    depth_sort: SortStage,
    /// Gaussians in (depth, index) order.
    pub order: Buffer<u32>,
    /// Tiles touched by Gaussian `order[i]`.
    pub touched_sorted: Buffer<u32>,
    /// Exclusive scan of `touched_sorted`: the first emission slot of Gaussian `order[i]`.
    pub offsets: Buffer<u32>,
    /// Keys, emission slots and sorted keys of the tile sort (its values out: `sorted_slots`).
    tile_sort: SortStage,
    emit_ids: Buffer<u32>,
    /// Emission slot of each sorted entry (module docs); the first `min(total, capacity)` are valid.
    pub sorted_slots: Buffer<u32>,
    /// Gaussian ids, sorted by (tile, depth, index); the first `min(total, capacity)` are valid.
    pub sorted_ids: Buffer<u32>,
    /// `[tiles][2]`: `[first, end)` into [`Bins::sorted_ids`] per tile (row-major tiles).
    pub tile_ranges: Buffer<u32>,
    /// `[0]`: total intersections of the last binning (may exceed the capacity).
    pub intersections: Buffer<u32>,
    /// `[max_gaussians][12]` floats: the rasterizer's per-Gaussian records, its scratch, written
    /// by every render on devices whose load path is [`LoadPath::Fetch`] (the device's
    /// [`crate::Capabilities::load_path`]; one float elsewhere).
    pub records: Buffer<f32>,
    args: Buffer<u32>,
    sort_scratch: Buffer<u32>,
    scan_scratch: Buffer<u32>,
}

impl Bins {
    /// Buffers for up to `max_gaussians` Gaussians, `capacity` intersections, and a
    /// `width × height` image.
    pub fn new(
        ctx: &Context,
        binning: &TileBinning,
        max_gaussians: usize,
        capacity: usize,
        width: u32,
        height: u32,
    ) -> Result<Self> {
        let (tiles_x, tiles_y) = tile_grid(width, height);
        let n = max_gaussians.max(1);
        let cap = capacity.max(1);
        let record_floats = match ctx.caps().load_path() {
            LoadPath::Fetch => RECORD_FLOATS * n,
            LoadPath::Staged => 1,
        };
        let new = |len: usize, name: &str| Buffer::<u32>::new(ctx, len, MemoryKind::DeviceLocal, name);
        Ok(Self {
            max_gaussians,
            capacity,
            tiles_x,
            tiles_y,
            width,
            height,
            depth_sort: SortStage::new(ctx, n, ["bin depth keys", "bin order in", "bin depth keys sorted"])?,
            order: new(n, "bin depth order")?,
            touched_sorted: new(n, "bin tiles touched (depth order)")?,
            offsets: new(n, "bin offsets")?,
            tile_sort: SortStage::new(ctx, cap, ["bin tile keys", "bin emission slots", "bin tile keys sorted"])?,
            emit_ids: new(cap, "bin emitted ids")?,
            sorted_slots: new(cap, "bin sorted slots")?,
            sorted_ids: new(cap, "bin sorted ids")?,
            tile_ranges: new(2 * (tiles_x * tiles_y).max(1) as usize, "bin tile ranges")?,
            intersections: Buffer::new(ctx, 1, MemoryKind::DeviceLocal, "bin intersections")?,
            records: Buffer::new(ctx, record_floats, MemoryKind::DeviceLocal, "raster records")?,
            args: new(3, "bin ranges dispatch args")?,
            sort_scratch: new(binning.sort.scratch_requirements(n.max(cap)), "bin sort scratch")?,
            scan_scratch: new(binning.scan.scratch_requirements(n), "bin scan scratch")?,
        })
    }

    /// Intersections the lists can hold.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Gaussians a binning may take.
    pub fn max_gaussians(&self) -> usize {
        self.max_gaussians
    }

    /// Tiles per row and column.
    pub fn tiles(&self) -> (u32, u32) {
        (self.tiles_x, self.tiles_y)
    }

    /// Whether a total read back from [`Bins::intersections`] did not fit.
    pub fn overflowed(&self, total: u32) -> bool {
        total as usize > self.capacity
    }
}

impl TileBinning {
    /// Creates the pipelines (and the sort and scan they use).
    pub fn new(ctx: &Context) -> Result<Self> {
        let [keys, count, emit, ranges] = kernels(ctx, [&BIN_KEYS, &BIN_COUNT, &BIN_EMIT, &BIN_RANGES])?;
        Ok(Self {
            keys,
            count,
            emit,
            ranges,
            sort: RadixSort::new(ctx)?,
            scan: ExclusiveScan::new(ctx)?,
            fill: Fill::new(ctx)?,
            dispatch_args: DispatchArgs::new(ctx)?,
        })
    }

    /// The most intersections (or Gaussians) one sort takes on this device.
    pub fn max_capacity(&self) -> usize {
        self.sort.max_pairs()
    }

    /// Records the binning of the first `n` projected Gaussians with their `opacities` (`[N]`,
    /// what the rasterizer composites) into `bins`.
    pub fn record(&self, rec: &mut Recorder, projection: &Projection, opacities: &Buffer<f32>, n: usize, bins: &Bins) {
        assert!(
            n <= bins.max_gaussians && n <= projection.capacity(),
            "binning {n} Gaussians exceeds the bins ({}) or the projection ({})",
            bins.max_gaussians,
            projection.capacity()
        );
        opacities.assert_holds(n, format_args!("the opacities of {n} binned Gaussians"));
        let tiles = bins.tiles_x * bins.tiles_y;
        let params = BinParams {
            n: as_u32(n, "Gaussians"),
            capacity: as_u32(bins.capacity, "intersection capacity"),
            tiles_x: bins.tiles_x,
            tiles_y: bins.tiles_y,
            width: bins.width,
            height: bins.height,
        };
        self.fill.record(rec, &bins.tile_ranges, 0, 2 * tiles as usize, 0);
        if n == 0 {
            self.fill.record(rec, &bins.intersections, 0, 1, 0);
            return;
        }
        let groups = groups_for(n, ELEMENTWISE_WORKGROUP as usize);
        rec.dispatch(
            &self.keys,
            &[
                bind("Depths", &projection.depths),
                bind("DepthKeys", &bins.depth_sort.keys_in),
                bind("Order", &bins.depth_sort.values_in),
            ],
            &params,
            groups,
        );
        self.sort.record(rec, bins.depth_sort.io(&bins.order), n, 32, &bins.sort_scratch);
        let footprint = [
            bind("Means2d", &projection.means2d),
            bind("Radii", &projection.radii),
            bind("Order", &bins.order),
            bind("Depths", &projection.depths),
            bind("Conics", &projection.conics),
            bind("Opacities", opacities),
        ];
        let mut count = footprint.to_vec();
        count.push(bind("TouchedSorted", &bins.touched_sorted));
        rec.dispatch(&self.count, &count, &params, groups);
        self.scan.record(
            rec,
            &bins.touched_sorted,
            &bins.offsets,
            n,
            Some(bins.intersections.whole()),
            &bins.scan_scratch,
        );
        if bins.capacity == 0 {
            return;
        }
        let mut emit = footprint.to_vec();
        emit.extend([
            bind("Offsets", &bins.offsets),
            bind("TileKeys", &bins.tile_sort.keys_in),
            bind("EmitIds", &bins.emit_ids),
            bind("Slots", &bins.tile_sort.values_in),
        ]);
        rec.dispatch(&self.emit, &emit, &params, groups);
        let count = GpuCount::new(bins.intersections.whole(), bins.capacity);
        let tile_sort = bins.tile_sort.io(&bins.sorted_slots);
        self.sort.record_indirect(rec, tile_sort, count, tile_key_bits(tiles), &bins.sort_scratch);
        self.dispatch_args.record(rec, count, ELEMENTWISE_WORKGROUP, bins.args.whole());
        let ranges = [
            bind("Count", &bins.intersections),
            bind("TileKeys", &bins.tile_sort.keys_out),
            bind("TileRanges", &bins.tile_ranges),
            bind("SortedSlots", &bins.sorted_slots),
            bind("EmitIds", &bins.emit_ids),
            bind("SortedIds", &bins.sorted_ids),
        ];
        rec.dispatch_indirect(&self.ranges, &ranges, &params, bins.args.whole());
    }
}
