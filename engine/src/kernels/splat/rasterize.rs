//! Front-to-back tile rasterization of binned 2D Gaussians, and its adjoint (DESIGN §6; the
//! CPU reference is [`super::rasterize_cpu`]).
//!
//! - Inputs: [`Bins`] (tile ranges, sorted ids), the [`super::project::Projection`]'s `means2d`, `conics`
//!   (and `depths` for the depth plane), `colors` planar `[C][N]`, `opacities [N]`, a
//!   background of `C` floats. C ∈ {3, 4} (`raster_kernels.rs`, a `CHANNELS` define each); an
//!   optional accumulated-depth plane.
//! - Outputs ([`RasterOutputs`]): `image` planar `[C][H][W]` `= Σ wᵢcᵢ + T·bg`, `alpha [H][W]
//!   = 1 − T`, `depth [H][W] = Σ wᵢzᵢ` (when rendered; divide by alpha for the expected
//!   depth), and for the adjoint `final_t [H][W]` and `last_index [H][W]`.
//! - Adjoint, two passes and no atomics: from `d_image`, `d_alpha` (and `d_depth`), each tile
//!   sums its pixels' gradients of every entry of its list (per subgroup, then across subgroups
//!   in a fixed order) into one partial per intersection, written at the intersection's
//!   emission slot in [`RasterPartials`] (caller-sized scratch, one plane per gradient
//!   component); then one invocation per Gaussian adds its partials in emission order
//!   ([`Bins`]' module docs) and *writes* `d_means2d [N][2]`, `d_conics [N][3]`,
//!   `d_colors [C][N]`, `d_opacities [N]` (and `d_depths [N]`). The same inputs give the same
//!   bytes on every run.
//! - Loads ([`LoadPath`]: the device's, unless [`Rasterize::with_loads`] names one): GPUs stage
//!   each batch of a tile's Gaussians in shared memory. On CPU drivers, where a storage-buffer
//!   or shared-memory load whose address the compiler cannot prove constant is a loop over the
//!   lanes (llvmpipe; the GEMM's fetch kernels have the details), a first pass writes each Gaussian's record — mean, conic, opacity, cull bound,
//!   values, non-finite ones transparent — into [`Bins::records`] (three RGBA32F texels), and
//!   the forward and adjoint read each entry with a texel fetch of its id and three of its
//!   record: the same floats in the same order. The fetch adjoint has no barrier (on a CPU
//!   driver a barrier turns a kernel into coroutines whose state lives in memory): each subgroup
//!   writes its own partial per intersection ([`RasterPartials`] holds
//!   [`Rasterize::partials_per_slot`] per intersection there) and the reduce adds them in
//!   subgroup order first. So the fetch kernels do the staged kernels' float operations in the
//!   same order; on lavapipe at its native width they give the same bits as the 16-row staged
//!   kernels (tested; at other vector widths its optimizer compiles the two differently, to
//!   ulp-level differences).

use crate::buffer::TexelFormat;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, bind_texels, Bind, Recorder};
use crate::{Context, DeviceProfile, LoadPath, Result};

use super::bin::Bins;
use super::host_depth::HostDepthPlane;
pub use super::raster_buffers::{
    RasterFormat, RasterGrads, RasterInputs, RasterOutputs, RasterPartials, RasterUpstream,
};
use super::raster_kernels::{Occluded, Variant};
pub use super::raster_kernels::{FETCH_ROWS, PARTIAL_NAMES, RECORD_FLOATS, ROW_VARIANTS};

pub use crate::kernels::generated::{OccludedParams, RasterReduceParams, RasterizeParams};

/// The fetch path's pipelines.
#[derive(Debug)]
struct FetchKernels {
    pack: Kernel<RasterizeParams>,
    forward: Kernel<RasterizeParams>,
    backward: Kernel<RasterizeParams>,
    reduce: Kernel<RasterReduceParams>,
    max_texels: u64,
    partials_per_slot: usize,
}

impl FetchKernels {
    /// Whether `texels` texels fit one texel view.
    fn holds(&self, texels: usize) -> bool {
        texels as u64 <= self.max_texels
    }
}

/// The forward pipelines behind a host's depth buffer ([`Rasterize::with_occlusion`]).
#[derive(Debug)]
struct OccludedKernels {
    staged: Kernel<OccludedParams>,
    fetch: Option<Kernel<OccludedParams>>,
}

/// The rasterizer's pipelines for one [`RasterFormat`].
#[derive(Debug)]
pub struct Rasterize {
    format: RasterFormat,
    rows: u32,
    forward: Kernel<RasterizeParams>,
    backward: Kernel<RasterizeParams>,
    fetch: Option<FetchKernels>,
    reduce: Kernel<RasterReduceParams>,
    occluded: Option<OccludedKernels>,
}

impl Rasterize {
    /// Pipelines for `format`, with the pixels per invocation [`Rasterize::rows_for`] picks and
    /// the device's load path ([`crate::Capabilities::load_path`]).
    pub fn new(ctx: &Context, format: RasterFormat) -> Result<Self> {
        Self::with_loads(ctx, format, Self::rows_for(ctx), ctx.caps().load_path())
    }

    /// Pixels per invocation of the staged kernels for this device: 8 on a CPU driver (where
    /// they are the fetch path's fallback), whose subgroup reductions and shared-memory loads are
    /// lane loops, so each one should cover many pixels (the staged 16-row kernels ran faster
    /// there but GPU-assisted validation's compile of them took over 15 minutes); 2 on a GPU,
    /// where they are a few shuffles and more invocations per tile hide latency. (Chosen without
    /// a GPU to measure on: `benches/benches/splat.rs` times each with `SPLAT_BENCH_ROWS`.)
    pub fn rows_for(ctx: &Context) -> u32 {
        match ctx.caps().profile() {
            DeviceProfile::Cpu => 8,
            DeviceProfile::Gpu => 2,
        }
    }

    /// Staged pipelines for `format` with `rows` pixels per invocation (one of [`ROW_VARIANTS`]).
    pub fn with_rows(ctx: &Context, format: RasterFormat, rows: u32) -> Result<Self> {
        Self::with_loads(ctx, format, rows, LoadPath::Staged)
    }

    /// Pipelines for `format` with `loads`: staged kernels with `rows` pixels per invocation (one
    /// of [`ROW_VARIANTS`]) and, for [`LoadPath::Fetch`], the fetch kernels at [`FETCH_ROWS`], which a frame
    /// takes wherever its buffers fit texel views (the staged ones otherwise).
    pub fn with_loads(ctx: &Context, format: RasterFormat, rows: u32, loads: LoadPath) -> Result<Self> {
        let Some(variant) = Variant::find(format.channels, format.depth) else {
            panic!("the rasterizer is built for 3 or 4 channels, not {}", format.channels);
        };
        let Some(at) = ROW_VARIANTS.iter().position(|&r| r == rows) else {
            panic!("the rasterizer is built for {ROW_VARIANTS:?} pixels per invocation, not {rows}");
        };
        let [forward, backward] = &variant.staged[at];
        let fetch = match loads {
            LoadPath::Staged => None,
            LoadPath::Fetch => Some(Self::fetch_kernels(ctx, &variant)?),
        };
        Ok(Self {
            format,
            rows,
            forward: Kernel::new(ctx, forward)?,
            backward: Kernel::new(ctx, backward)?,
            fetch,
            reduce: Kernel::new(ctx, variant.reduce)?,
            occluded: None,
        })
    }

    /// Adds the forward pipelines behind a host's depth buffer ([`Rasterize::record_behind`]),
    /// built for [`RasterFormat::RGB_DEPTH`] only (the occlusion test reads each Gaussian's depth).
    pub fn with_occlusion(mut self, ctx: &Context) -> Result<Self> {
        assert_eq!(self.format, RasterFormat::RGB_DEPTH, "occlusion by a host's depth is built for RGB with depth");
        let at = ROW_VARIANTS.iter().position(|&r| r == self.rows).expect("rows were checked on creation");
        let occluded = Occluded::get();
        let fetch = match self.fetch {
            Some(_) => Some(Kernel::new(ctx, occluded.fetch)?),
            None => None,
        };
        self.occluded = Some(OccludedKernels { staged: Kernel::new(ctx, occluded.staged[at])?, fetch });
        Ok(self)
    }

    fn fetch_kernels(ctx: &Context, variant: &Variant) -> Result<FetchKernels> {
        let [forward, backward] = &variant.fetch;
        Ok(FetchKernels {
            pack: Kernel::new(ctx, variant.pack)?,
            forward: Kernel::new(ctx, forward)?,
            backward: Kernel::new(ctx, backward)?,
            reduce: Kernel::new(ctx, variant.fetch_reduce)?,
            max_texels: ctx.caps().max_texel_buffer_elements,
            partials_per_slot: Self::partials_per_slot(ctx, LoadPath::Fetch),
        })
    }

    /// Partials per intersection the adjoint with `loads` writes on this device: one per subgroup
    /// of a tile's workgroup for the fetch path (the staged kernels add the subgroups in shared memory).
    pub fn partials_per_slot(ctx: &Context, loads: LoadPath) -> usize {
        match loads {
            LoadPath::Staged => 1,
            LoadPath::Fetch => (256 / FETCH_ROWS).div_ceil(ctx.caps().subgroup_size.max(1)) as usize,
        }
    }

    /// The path these pipelines take where the frame's buffers allow, in words (for labels).
    pub fn describe(&self) -> String {
        match self.loads() {
            LoadPath::Staged => format!("staged loads, {} pixels per invocation", self.rows),
            LoadPath::Fetch => format!("fetch loads, {FETCH_ROWS} pixels per invocation"),
        }
    }

    /// The loads these pipelines use where the frame's buffers allow.
    pub fn loads(&self) -> LoadPath {
        if self.fetch.is_some() {
            LoadPath::Fetch
        } else {
            LoadPath::Staged
        }
    }

    /// Pixels per invocation of these pipelines' staged kernels (the fetch ones have [`FETCH_ROWS`]).
    pub fn rows(&self) -> u32 {
        self.rows
    }

    /// The format these pipelines render.
    pub fn format(&self) -> RasterFormat {
        self.format
    }

    fn check(&self, bins: &Bins, inputs: &RasterInputs<'_>, out: &RasterOutputs) {
        let n = inputs.n;
        let c = self.format.channels;
        assert_eq!(
            bins.tiles(),
            super::tile_grid(out.width, out.height),
            "bins were sized for another image size than {}×{}",
            out.width,
            out.height
        );
        assert!(inputs.projection.capacity() >= n, "projection holds fewer than {n} Gaussians");
        inputs.colors.assert_holds(c * n, format_args!("the {c} colours of {n} Gaussians"));
        inputs.opacities.assert_holds(n, format_args!("the opacities of {n} Gaussians"));
        inputs.background.assert_holds(c, format_args!("a background of {c} channels"));
        let (width, height) = (out.width, out.height);
        let pixels = width as usize * height as usize;
        out.image.assert_holds(c * pixels, format_args!("the {c} colour planes of a {width}×{height} render"));
        out.alpha.assert_holds(pixels, format_args!("the alpha plane of a {width}×{height} render"));
        if self.format.depth {
            out.depth.assert_holds(pixels, format_args!("the depth plane of a {width}×{height} render"));
        }
    }

    fn params(inputs: &RasterInputs<'_>, out: &RasterOutputs, partials_per_slot: usize) -> RasterizeParams {
        RasterizeParams {
            n: as_u32(inputs.n.max(1), "Gaussians"),
            width: out.width,
            height: out.height,
            tiles_x: out.width.div_ceil(super::TILE_SIZE),
            partials_per_slot: as_u32(partials_per_slot, "partials per intersection"),
        }
    }

    fn inputs<'a>(&self, bins: &'a Bins, inputs: &RasterInputs<'a>) -> Vec<Bind<'a>> {
        let mut binds = vec![
            bind("TileRanges", &bins.tile_ranges),
            bind("Values", &bins.sorted_ids),
            bind("Means2d", &inputs.projection.means2d),
            bind("Conics", &inputs.projection.conics),
            bind("Opacities", inputs.opacities),
            bind("Colors", inputs.colors),
            bind("Background", inputs.background),
        ];
        if self.format.depth {
            binds.push(bind("Depths", &inputs.projection.depths));
        }
        binds
    }

    /// The fetch kernels, where these pipelines have them and the frame's sorted ids and records
    /// fit one texel view each (buffers are bound whole, at offset 0).
    fn fetch_path(&self, bins: &Bins) -> Option<&FetchKernels> {
        let fetch = self.fetch.as_ref()?;
        (fetch.holds(bins.sorted_ids.len()) && fetch.holds(bins.records.len() / 4)).then_some(fetch)
    }

    /// Records the pack of the first `inputs.n` Gaussians' records into `bins.records`.
    fn record_pack(&self, rec: &mut Recorder, fetch: &FetchKernels, bins: &Bins, inputs: &RasterInputs<'_>) {
        let n = inputs.n;
        assert!(
            bins.records.len() >= RECORD_FLOATS * n,
            "the bins' records hold {} floats, not {RECORD_FLOATS} for each of {n} Gaussians (bins sized for a device \
             that stages its loads; pass LoadPath::Staged)",
            bins.records.len()
        );
        let mut binds = vec![
            bind("Means2d", &inputs.projection.means2d),
            bind("Conics", &inputs.projection.conics),
            bind("Opacities", inputs.opacities),
            bind("Colors", inputs.colors),
            bind("RecordsOut", &bins.records),
        ];
        if self.format.depth {
            binds.push(bind("Depths", &inputs.projection.depths));
        }
        let params =
            RasterizeParams { n: as_u32(n, "Gaussians"), width: 0, height: 0, tiles_x: 0, partials_per_slot: 0 };
        rec.dispatch(&fetch.pack, &binds, &params, groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }

    /// The fetch kernels' input bindings (the records [`Rasterize::record_pack`] wrote).
    fn fetch_inputs<'a>(bins: &'a Bins, inputs: &RasterInputs<'a>) -> Vec<Bind<'a>> {
        vec![
            bind("TileRanges", &bins.tile_ranges),
            bind_texels("Values", &bins.sorted_ids, TexelFormat::U32),
            bind_texels("Records", &bins.records, TexelFormat::F32x4),
            bind("Background", inputs.background),
        ]
    }

    /// Records the forward render of `bins` into `out`.
    pub fn record(&self, rec: &mut Recorder, bins: &Bins, inputs: &RasterInputs<'_>, out: &RasterOutputs) {
        self.record_behind(rec, bins, inputs, out, None);
    }

    /// [`Rasterize::record`] behind the host's depth plane `host` (`Some`, the render's size): a
    /// Gaussian behind the host's surface at a pixel does not contribute there
    /// ([`super::host_depth`]). Forward only; a plane needs [`Rasterize::with_occlusion`].
    pub fn record_behind(
        &self,
        rec: &mut Recorder,
        bins: &Bins,
        inputs: &RasterInputs<'_>,
        out: &RasterOutputs,
        host: Option<&HostDepthPlane<'_>>,
    ) {
        self.check(bins, inputs, out);
        let occluded = host.map(|h| {
            let kernels = self.occluded.as_ref().expect("build the rasterizer with_occlusion to record behind a depth");
            let pixels = out.width as usize * out.height as usize;
            h.depth.assert_holds(pixels, format_args!("the host depth of {pixels} pixels"));
            if let Err(e) = h.convention.check() {
                panic!("{e}");
            }
            (kernels, h)
        });
        if out.width == 0 || out.height == 0 {
            return;
        }
        let fetch = self.fetch_path(bins);
        let (kernel, mut binds) = match fetch {
            Some(fetch) => {
                self.record_pack(rec, fetch, bins, inputs);
                (&fetch.forward, Self::fetch_inputs(bins, inputs))
            }
            None => (&self.forward, self.inputs(bins, inputs)),
        };
        binds.extend([
            bind("Image", &out.image),
            bind("Alpha", &out.alpha),
            bind("FinalT", &out.final_t),
            bind("LastIndex", &out.last_index),
        ]);
        if self.format.depth {
            binds.push(bind("DepthImage", &out.depth));
        }
        let (tiles_x, tiles_y) = bins.tiles();
        let params = Self::params(inputs, out, 1);
        let Some((kernels, host)) = occluded else {
            rec.dispatch_grid(kernel, &binds, &params, [tiles_x, tiles_y, 1]);
            return;
        };
        binds.push(bind("HostDepth", host.depth));
        let (linear, [host_a, host_b, host_c]) = host.convention.constants();
        let kernel = match fetch {
            Some(_) => kernels.fetch.as_ref().expect("fetch kernels are built with their occluded twin"),
            None => &kernels.staged,
        };
        let params = OccludedParams {
            n: params.n,
            width: params.width,
            height: params.height,
            tiles_x: params.tiles_x,
            partials_per_slot: params.partials_per_slot,
            host_linear: u32::from(linear),
            host_a,
            host_b,
            host_c,
        };
        rec.dispatch_grid(kernel, &binds, &params, [tiles_x, tiles_y, 1]);
    }

    /// Records the adjoint of [`Rasterize::record`] (same `bins`, `inputs` — whose `n` is the
    /// binning's — and `out`, all as that forward left them, including the fetch path's
    /// records in `bins`): partials into `partials`, then the gradients, written.
    #[allow(clippy::too_many_arguments)]
    pub fn record_backward(
        &self,
        rec: &mut Recorder,
        bins: &Bins,
        inputs: &RasterInputs<'_>,
        out: &RasterOutputs,
        upstream: &RasterUpstream<'_>,
        grads: &RasterGrads<'_>,
        partials: &RasterPartials,
    ) {
        self.check(bins, inputs, out);
        let (n, c) = (inputs.n, self.format.channels);
        let pixels = out.width as usize * out.height as usize;
        upstream
            .image
            .assert_holds(c * pixels, format_args!("the upstream gradient of {c} colour planes of {pixels} pixels"));
        upstream.alpha.assert_holds(pixels, format_args!("the upstream alpha gradient of {pixels} pixels"));
        grads.means2d.assert_holds(2 * n, format_args!("the means2d gradients of {n} Gaussians"));
        grads.conics.assert_holds(3 * n, format_args!("the conic gradients of {n} Gaussians"));
        grads.colors.assert_holds(c * n, format_args!("the colour gradients of {n} Gaussians"));
        grads.opacities.assert_holds(n, format_args!("the opacity gradients of {n} Gaussians"));
        assert!(
            partials.capacity >= bins.capacity() && partials.planes.len() == 6 + c + usize::from(self.format.depth),
            "the partials hold {} intersections of {} planes; the bins {} of this format",
            partials.capacity,
            partials.planes.len(),
            bins.capacity()
        );
        let depth = self.format.depth.then(|| {
            let d_depth = upstream.depth.expect("the depth plane is rendered: pass its upstream gradient");
            let d_depths = grads.depths.expect("the depth plane is rendered: pass a depths gradient buffer");
            d_depth.assert_holds(pixels, format_args!("the upstream depth gradient of {pixels} pixels"));
            d_depths.assert_holds(n, format_args!("the depth gradients of {n} Gaussians"));
            (d_depth, d_depths)
        });
        if n == 0 {
            return;
        }
        // Partials per intersection the adjoint's first pass wrote.
        let mut per_slot = 1;
        if pixels > 0 {
            let fetch = self.fetch_path(bins).filter(|t| partials.per_slot >= t.partials_per_slot);
            let (kernel, mut binds) = match fetch {
                Some(fetch) => {
                    per_slot = fetch.partials_per_slot;
                    // The fetch kernel writes only the partials of entries some pixel reaches.
                    let bytes = (bins.capacity() * per_slot * 4) as u64;
                    if bytes > 0 {
                        for plane in &partials.planes {
                            rec.fill_words(plane.raw(), 0, bytes, 0);
                        }
                    }
                    // The forward's records: same bins and inputs, so the same fetch path.
                    let mut binds = Self::fetch_inputs(bins, inputs);
                    binds.push(bind_texels("SortedSlots", &bins.sorted_slots, TexelFormat::U32));
                    (&fetch.backward, binds)
                }
                None => {
                    let mut binds = self.inputs(bins, inputs);
                    binds.push(bind("SortedSlots", &bins.sorted_slots));
                    (&self.backward, binds)
                }
            };
            binds.extend([
                bind("FinalT", &out.final_t),
                bind("LastIndex", &out.last_index),
                bind("ImageGrad", upstream.image),
                bind("AlphaGrad", upstream.alpha),
            ]);
            if let Some((d_depth, _)) = depth {
                binds.push(bind("DepthImageGrad", d_depth));
            }
            binds.extend(partials.binds());
            let (tiles_x, tiles_y) = bins.tiles();
            rec.dispatch_grid(kernel, &binds, &Self::params(inputs, out, per_slot), [tiles_x, tiles_y, 1]);
        }
        let fetch_reduce = self
            .fetch
            .as_ref()
            .filter(|t| partials.planes.iter().all(|plane| t.holds(plane.len())) && t.holds(bins.order.len()));
        let (reduce, mut binds) = match fetch_reduce {
            Some(fetch) => {
                let mut binds = vec![
                    bind_texels("Order", &bins.order, TexelFormat::U32),
                    bind_texels("Offsets", &bins.offsets, TexelFormat::U32),
                    bind_texels("TouchedSorted", &bins.touched_sorted, TexelFormat::U32),
                ];
                binds.extend(partials.fetch_binds());
                (&fetch.reduce, binds)
            }
            None => {
                let mut binds = vec![
                    bind("Order", &bins.order),
                    bind("Offsets", &bins.offsets),
                    bind("TouchedSorted", &bins.touched_sorted),
                ];
                binds.extend(partials.binds());
                (&self.reduce, binds)
            }
        };
        binds.extend([
            bind("Means2dGrad", grads.means2d),
            bind("ConicsGrad", grads.conics),
            bind("OpacitiesGrad", grads.opacities),
            bind("ColorsGrad", grads.colors),
        ]);
        if let Some((_, d_depths)) = depth {
            binds.push(bind("DepthsGrad", d_depths));
        }
        let params = RasterReduceParams {
            n: as_u32(n, "Gaussians"),
            capacity: as_u32(bins.capacity(), "intersection capacity"),
            partials_per_slot: as_u32(per_slot, "partials per intersection"),
        };
        rec.dispatch(reduce, &binds, &params, groups_for(n, ELEMENTWISE_WORKGROUP as usize));
    }
}
