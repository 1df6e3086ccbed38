//! Tile binning: from a [`Projection`], the per-tile lists of Gaussians in (depth, index)
//! order that the rasterizer walks, without reading anything back to the host.
//!
//! Passes (`glsl/splat/bin.comp`): depth keys and identity order → stable radix sort of the N
//! Gaussians by depth → tile counts in that order (rectangle rule of DESIGN §6, computed by the
//! same code that emits, so count and emission agree by construction) → exclusive scan (offsets and the
//! total, on the GPU) → emission of `(tile, Gaussian)` pairs in depth order, only below the
//! capacity → stable radix sort by tile alone (`ceil(log2(tiles))` bits) → per-tile
//! `[first, end)` ranges over the sorted ids.
//!
//! - Outputs ([`Bins`]): `tile_ranges [tiles][2]`, `sorted_ids [capacity]`, and
//!   `intersections[0]`, the total number of intersections — which may exceed the capacity;
//!   then the farthest ones are missing from the lists. Read it after the submission
//!   ([`Bins::overflowed`]) and grow with [`Bins::new`] before the next one.
//! - Scratch is owned by [`Bins`] and sized once for `max_gaussians`, `capacity` and the
//!   image's tile grid.

use crate::buffer::{Buffer, MemoryKind};
use crate::kernel::{Access, BindingDecl, Kernel, KernelDecl};
use crate::kernels::dispatch_args::DispatchArgs;
use crate::kernels::fill::Fill;
use crate::kernels::radix_sort::RadixSort;
use crate::kernels::scan::ExclusiveScan;
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Recorder};
use crate::{include_spirv, push_constants, Context, Result};

use super::project::Projection;
use super::tile_grid;

push_constants! {
    /// Push constants of `splat/bin.comp`.
    pub struct BinParams { pub n: u32, pub capacity: u32, pub tiles_x: u32, pub tiles_y: u32 }
}

const ORDER_READ: BindingDecl = BindingDecl { name: "Order", access: Access::Read };
const MEANS2D_READ: BindingDecl = BindingDecl { name: "Means2d", access: Access::Read };
const RADII_READ: BindingDecl = BindingDecl { name: "Radii", access: Access::Read };
const DEPTHS_READ: BindingDecl = BindingDecl { name: "Depths", access: Access::Read };
const TILE_KEYS_READ: BindingDecl = BindingDecl { name: "TileKeys", access: Access::Read };

/// Pass 1: depth keys and identity order.
pub static BIN_KEYS: KernelDecl = KernelDecl {
    name: "splat_bin_keys",
    spirv: include_spirv!("splat_bin_keys"),
    bindings: &[
        DEPTHS_READ,
        BindingDecl { name: "DepthKeys", access: Access::Write },
        BindingDecl { name: "Order", access: Access::Write },
    ],
};

/// Pass 2: tile counts in depth order.
pub static BIN_COUNT: KernelDecl = KernelDecl {
    name: "splat_bin_count",
    spirv: include_spirv!("splat_bin_count"),
    bindings: &[
        MEANS2D_READ,
        RADII_READ,
        ORDER_READ,
        BindingDecl { name: "TouchedSorted", access: Access::Write },
        DEPTHS_READ,
    ],
};

/// Pass 3: intersection emission.
pub static BIN_EMIT: KernelDecl = KernelDecl {
    name: "splat_bin_emit",
    spirv: include_spirv!("splat_bin_emit"),
    bindings: &[
        MEANS2D_READ,
        RADII_READ,
        ORDER_READ,
        BindingDecl { name: "Offsets", access: Access::Read },
        BindingDecl { name: "TileKeys", access: Access::Write },
        BindingDecl { name: "Values", access: Access::Write },
        DEPTHS_READ,
    ],
};

/// Pass 4: per-tile ranges.
pub static BIN_RANGES: KernelDecl = KernelDecl {
    name: "splat_bin_ranges",
    spirv: include_spirv!("splat_bin_ranges"),
    bindings: &[
        BindingDecl { name: "Count", access: Access::Read },
        TILE_KEYS_READ,
        BindingDecl { name: "TileRanges", access: Access::ReadWrite },
    ],
};

/// Tiles each Gaussian's rectangle covers, with the binning kernel's float32 operations and
/// rules (`means2d [N][2]`, `radii [N][2]`; ignores depth): what a binning will count.
pub fn tiles_touched_f32(means2d: &[f32], radii: &[i32], width: u32, height: u32) -> Vec<u32> {
    let (tiles_x, tiles_y) = tile_grid(width, height);
    let tile = super::TILE_SIZE as f32;
    let span = |m: f32, r: i32, tiles: u32| {
        let (lo, hi) = (((m - r as f32) / tile).floor(), ((m + r as f32) / tile).ceil());
        // Clamped to [0, tiles]: exact small integers; NaN (a NaN mean) counts as none.
        let clamp = |v: f32| if v.is_nan() { 0 } else { v.clamp(0.0, tiles as f32) as u32 };
        clamp(hi).saturating_sub(clamp(lo))
    };
    means2d
        .chunks_exact(2)
        .zip(radii.chunks_exact(2))
        .map(|(m, r)| if r[0] > 0 && r[1] > 0 { span(m[0], r[0], tiles_x) * span(m[1], r[1], tiles_y) } else { 0 })
        .collect()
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
    depth_keys: Buffer<u32>,
    order_in: Buffer<u32>,
    depth_keys_sorted: Buffer<u32>,
    order: Buffer<u32>,
    touched_sorted: Buffer<u32>,
    offsets: Buffer<u32>,
    tile_keys: Buffer<u32>,
    values: Buffer<u32>,
    tile_keys_sorted: Buffer<u32>,
    /// Gaussian ids, sorted by (tile, depth, index); the first `min(total, capacity)` are valid.
    pub sorted_ids: Buffer<u32>,
    /// `[tiles][2]`: `[first, end)` into [`Bins::sorted_ids`] per tile (row-major tiles).
    pub tile_ranges: Buffer<u32>,
    /// `[0]`: total intersections of the last binning (may exceed the capacity).
    pub intersections: Buffer<u32>,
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
        let new = |len: usize, name: &str| Buffer::<u32>::new(ctx, len, MemoryKind::DeviceLocal, name);
        Ok(Self {
            max_gaussians,
            capacity,
            tiles_x,
            tiles_y,
            depth_keys: new(n, "bin depth keys")?,
            order_in: new(n, "bin order in")?,
            depth_keys_sorted: new(n, "bin depth keys sorted")?,
            order: new(n, "bin depth order")?,
            touched_sorted: new(n, "bin tiles touched (depth order)")?,
            offsets: new(n, "bin offsets")?,
            tile_keys: new(cap, "bin tile keys")?,
            values: new(cap, "bin values")?,
            tile_keys_sorted: new(cap, "bin tile keys sorted")?,
            sorted_ids: new(cap, "bin sorted ids")?,
            tile_ranges: new(2 * (tiles_x * tiles_y).max(1) as usize, "bin tile ranges")?,
            intersections: Buffer::new(ctx, 1, MemoryKind::DeviceLocal, "bin intersections")?,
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
        Ok(Self {
            keys: Kernel::new(ctx, &BIN_KEYS)?,
            count: Kernel::new(ctx, &BIN_COUNT)?,
            emit: Kernel::new(ctx, &BIN_EMIT)?,
            ranges: Kernel::new(ctx, &BIN_RANGES)?,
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

    /// Records the binning of the first `n` projected Gaussians into `bins`.
    pub fn record(&self, rec: &mut Recorder, projection: &Projection, n: usize, bins: &Bins) {
        assert!(
            n <= bins.max_gaussians && n <= projection.capacity(),
            "binning {n} Gaussians exceeds the bins ({}) or the projection ({})",
            bins.max_gaussians,
            projection.capacity()
        );
        let tiles = bins.tiles_x * bins.tiles_y;
        let params = BinParams {
            n: as_u32(n, "Gaussians"),
            capacity: as_u32(bins.capacity, "intersection capacity"),
            tiles_x: bins.tiles_x,
            tiles_y: bins.tiles_y,
        };
        self.fill.record(rec, &bins.tile_ranges, 0, 2 * tiles as usize, 0);
        if n == 0 {
            self.fill.record(rec, &bins.intersections, 0, 1, 0);
            return;
        }
        let groups = groups_for(n, ELEMENTWISE_WORKGROUP as usize);
        rec.dispatch(
            &self.keys,
            &[bind("Depths", &projection.depths), bind("DepthKeys", &bins.depth_keys), bind("Order", &bins.order_in)],
            &params,
            groups,
        );
        self.sort.record(
            rec,
            &bins.depth_keys,
            &bins.order_in,
            &bins.depth_keys_sorted,
            &bins.order,
            n,
            32,
            &bins.sort_scratch,
        );
        let count = [
            bind("Means2d", &projection.means2d),
            bind("Radii", &projection.radii),
            bind("Order", &bins.order),
            bind("TouchedSorted", &bins.touched_sorted),
            bind("Depths", &projection.depths),
        ];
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
        let emit = [
            bind("Means2d", &projection.means2d),
            bind("Radii", &projection.radii),
            bind("Order", &bins.order),
            bind("Offsets", &bins.offsets),
            bind("TileKeys", &bins.tile_keys),
            bind("Values", &bins.values),
            bind("Depths", &projection.depths),
        ];
        rec.dispatch(&self.emit, &emit, &params, groups);
        let count = bins.intersections.whole();
        self.sort.record_indirect(
            rec,
            &bins.tile_keys,
            &bins.values,
            &bins.tile_keys_sorted,
            &bins.sorted_ids,
            bins.capacity,
            count,
            tile_key_bits(tiles),
            &bins.sort_scratch,
        );
        self.dispatch_args.record(
            rec,
            bins.intersections.whole(),
            bins.capacity,
            ELEMENTWISE_WORKGROUP,
            bins.args.whole(),
        );
        let ranges = [
            bind("Count", &bins.intersections),
            bind("TileKeys", &bins.tile_keys_sorted),
            bind("TileRanges", &bins.tile_ranges),
        ];
        rec.dispatch_indirect(&self.ranges, &ranges, &params, bins.args.whole());
    }
}
