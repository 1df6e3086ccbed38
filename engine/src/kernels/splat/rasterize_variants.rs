//! The rasterizer's compiled variants (`glsl/splat/rasterize.comp`, `rasterize_reduce.comp`) and
//! their bindings: per [`super::rasterize::RasterFormat`], a forward and an adjoint-partials
//! kernel per [`ROW_VARIANTS`] entry that stage Gaussians through shared memory, the same pair
//! at [`TEXEL_ROWS`] reading per-Gaussian records through texel buffers (`RASTER_TEXELS`), the
//! pass that writes those records (`RASTER_PACK`) and the adjoint's per-Gaussian reduce.

use crate::include_spirv;
use crate::kernel::{binding as b, Access, BindingDecl, KernelDecl};

/// Pixels per invocation of the compiled staged rasterizer variants (`ROWS` in `rasterize.comp`).
pub const ROW_VARIANTS: [u32; 3] = [2, 8, 16];

/// Pixels per invocation of the compiled texel variants.
pub const TEXEL_ROWS: u32 = 16;

/// Floats per Gaussian of the texel variants' records: three RGBA32F texels.
pub const RECORD_FLOATS: usize = 12;

const COMMON: [BindingDecl; 7] = [
    b("TileRanges", Access::Read),
    b("Values", Access::Read),
    b("Means2d", Access::Read),
    b("Conics", Access::Read),
    b("Opacities", Access::Read),
    b("Colors", Access::Read),
    b("Background", Access::Read),
];
// `Values`, `Records` (and the adjoint's `SortedSlots`, every input of its texel reduce) are texel
// buffers in the texel variants' SPIR-V.
const TEXEL_COMMON: [BindingDecl; 4] = [
    b("TileRanges", Access::Read),
    b("Values", Access::Read),
    b("Records", Access::Read),
    b("Background", Access::Read),
];
const PACK_IN: [BindingDecl; 4] =
    [b("Means2d", Access::Read), b("Conics", Access::Read), b("Opacities", Access::Read), b("Colors", Access::Read)];
const RECORDS_OUT: BindingDecl = b("RecordsOut", Access::Write);
const DEPTHS: BindingDecl = b("Depths", Access::Read);
const FORWARD_OUT: [BindingDecl; 4] =
    [b("Image", Access::Write), b("Alpha", Access::Write), b("FinalT", Access::Write), b("LastIndex", Access::Write)];
const BACKWARD_IN: [BindingDecl; 5] = [
    b("FinalT", Access::Read),
    b("LastIndex", Access::Read),
    b("ImageGrad", Access::Read),
    b("AlphaGrad", Access::Read),
    b("SortedSlots", Access::Read),
];
const DEPTH_FORWARD: BindingDecl = b("DepthImage", Access::Write);
const HOST_DEPTH: BindingDecl = b("HostDepth", Access::Read);
const DEPTH_BACKWARD: BindingDecl = b("DepthImageGrad", Access::Read);

/// The partial planes' binding names, in plane order: mean x, y, conic a, b, c, opacity, then
/// one per value plane (colours, then depth).
pub const PARTIAL_NAMES: [&str; 11] = [
    "PartialMeanX",
    "PartialMeanY",
    "PartialConicA",
    "PartialConicB",
    "PartialConicC",
    "PartialOpacity",
    "PartialValue0",
    "PartialValue1",
    "PartialValue2",
    "PartialValue3",
    "PartialValue4",
];
/// The first `M` partial planes with `access`.
const fn partials<const M: usize>(access: Access) -> [BindingDecl; M] {
    let mut all = [b("", access); M];
    let mut i = 0;
    while i < M {
        all[i] = b(PARTIAL_NAMES[i], access);
        i += 1;
    }
    all
}
const REDUCE_IN: [BindingDecl; 3] =
    [b("Order", Access::Read), b("Offsets", Access::Read), b("TouchedSorted", Access::Read)];
const REDUCE_OUT: [BindingDecl; 4] = [
    b("Means2dGrad", Access::Write),
    b("ConicsGrad", Access::Write),
    b("OpacitiesGrad", Access::Write),
    b("ColorsGrad", Access::Write),
];
const DEPTHS_GRAD: BindingDecl = b("DepthsGrad", Access::Write);

macro_rules! concat_bindings {
    ($($part:expr),*) => {{
        const LEN: usize = 0 $(+ $part.len())*;
        const ALL: [BindingDecl; LEN] = {
            let mut all = [COMMON[0]; LEN];
            let mut at = 0;
            $(
                let part: &[BindingDecl] = &$part;
                let mut i = 0;
                while i < part.len() {
                    all[at] = part[i];
                    at += 1;
                    i += 1;
                }
            )*
            all
        };
        &ALL
    }};
}

macro_rules! variant {
    ($name:literal, $bindings:expr) => {
        KernelDecl { name: $name, spirv: include_spirv!($name), bindings: $bindings }
    };
}

const FORWARD: &[BindingDecl] = concat_bindings!(COMMON, FORWARD_OUT);
const FORWARD_DEPTH: &[BindingDecl] = concat_bindings!(COMMON, [DEPTHS], FORWARD_OUT, [DEPTH_FORWARD]);
const BACKWARD_C3: &[BindingDecl] = concat_bindings!(COMMON, BACKWARD_IN, partials::<9>(Access::Write));
const BACKWARD_C3_DEPTH: &[BindingDecl] =
    concat_bindings!(COMMON, [DEPTHS], BACKWARD_IN, [DEPTH_BACKWARD], partials::<10>(Access::Write));
const BACKWARD_C4: &[BindingDecl] = concat_bindings!(COMMON, BACKWARD_IN, partials::<10>(Access::Write));
const BACKWARD_C4_DEPTH: &[BindingDecl] =
    concat_bindings!(COMMON, [DEPTHS], BACKWARD_IN, [DEPTH_BACKWARD], partials::<11>(Access::Write));
const REDUCE_C3: &[BindingDecl] = concat_bindings!(REDUCE_IN, partials::<9>(Access::Read), REDUCE_OUT);
const REDUCE_C3_DEPTH: &[BindingDecl] =
    concat_bindings!(REDUCE_IN, partials::<10>(Access::Read), REDUCE_OUT, [DEPTHS_GRAD]);
const REDUCE_C4: &[BindingDecl] = concat_bindings!(REDUCE_IN, partials::<10>(Access::Read), REDUCE_OUT);
const REDUCE_C4_DEPTH: &[BindingDecl] =
    concat_bindings!(REDUCE_IN, partials::<11>(Access::Read), REDUCE_OUT, [DEPTHS_GRAD]);
const TEXEL_FORWARD: &[BindingDecl] = concat_bindings!(TEXEL_COMMON, FORWARD_OUT);
const TEXEL_FORWARD_DEPTH: &[BindingDecl] = concat_bindings!(TEXEL_COMMON, FORWARD_OUT, [DEPTH_FORWARD]);
const TEXEL_BACKWARD_C3: &[BindingDecl] = concat_bindings!(TEXEL_COMMON, BACKWARD_IN, partials::<9>(Access::Write));
const TEXEL_BACKWARD_C3_DEPTH: &[BindingDecl] =
    concat_bindings!(TEXEL_COMMON, BACKWARD_IN, [DEPTH_BACKWARD], partials::<10>(Access::Write));
const TEXEL_BACKWARD_C4: &[BindingDecl] = concat_bindings!(TEXEL_COMMON, BACKWARD_IN, partials::<10>(Access::Write));
const TEXEL_BACKWARD_C4_DEPTH: &[BindingDecl] =
    concat_bindings!(TEXEL_COMMON, BACKWARD_IN, [DEPTH_BACKWARD], partials::<11>(Access::Write));
const FORWARD_OCCLUDED: &[BindingDecl] = concat_bindings!(COMMON, [DEPTHS], FORWARD_OUT, [DEPTH_FORWARD], [HOST_DEPTH]);
const TEXEL_FORWARD_OCCLUDED: &[BindingDecl] =
    concat_bindings!(TEXEL_COMMON, FORWARD_OUT, [DEPTH_FORWARD], [HOST_DEPTH]);
const PACK: &[BindingDecl] = concat_bindings!(PACK_IN, [RECORDS_OUT]);
const PACK_DEPTH: &[BindingDecl] = concat_bindings!(PACK_IN, [DEPTHS], [RECORDS_OUT]);

/// One compiled format's kernels.
#[derive(Debug)]
pub(crate) struct Variant {
    /// Colour channels.
    pub channels: usize,
    /// Whether the accumulated-depth plane is rendered.
    pub depth: bool,
    /// `[forward, adjoint partials]` per [`ROW_VARIANTS`] entry.
    pub staged: [[KernelDecl; 2]; 3],
    /// `[forward, adjoint partials]` of the texel path, at [`TEXEL_ROWS`].
    pub texels: [KernelDecl; 2],
    /// The texel path's records.
    pub pack: KernelDecl,
    /// The adjoint's per-Gaussian sums.
    pub reduce: KernelDecl,
    /// The same, reading every input as texels.
    pub texel_reduce: KernelDecl,
}

/// Every compiled format (`glsl/shaders.toml`); add a channel count there and here.
pub(crate) static VARIANTS: [Variant; 4] = [
    Variant {
        channels: 3,
        depth: false,
        staged: [
            [variant!("splat_rasterize_rgb_r2", FORWARD), variant!("splat_rasterize_rgb_r2_backward", BACKWARD_C3)],
            [variant!("splat_rasterize_rgb_r8", FORWARD), variant!("splat_rasterize_rgb_r8_backward", BACKWARD_C3)],
            [variant!("splat_rasterize_rgb_r16", FORWARD), variant!("splat_rasterize_rgb_r16_backward", BACKWARD_C3)],
        ],
        texels: [
            variant!("splat_rasterize_rgb_r16_texels", TEXEL_FORWARD),
            variant!("splat_rasterize_rgb_r16_texels_backward", TEXEL_BACKWARD_C3),
        ],
        pack: variant!("splat_rasterize_rgb_pack", PACK),
        reduce: variant!("splat_rasterize_rgb_reduce", REDUCE_C3),
        texel_reduce: variant!("splat_rasterize_rgb_texels_reduce", REDUCE_C3),
    },
    Variant {
        channels: 3,
        depth: true,
        staged: [
            [
                variant!("splat_rasterize_rgb_depth_r2", FORWARD_DEPTH),
                variant!("splat_rasterize_rgb_depth_r2_backward", BACKWARD_C3_DEPTH),
            ],
            [
                variant!("splat_rasterize_rgb_depth_r8", FORWARD_DEPTH),
                variant!("splat_rasterize_rgb_depth_r8_backward", BACKWARD_C3_DEPTH),
            ],
            [
                variant!("splat_rasterize_rgb_depth_r16", FORWARD_DEPTH),
                variant!("splat_rasterize_rgb_depth_r16_backward", BACKWARD_C3_DEPTH),
            ],
        ],
        texels: [
            variant!("splat_rasterize_rgb_depth_r16_texels", TEXEL_FORWARD_DEPTH),
            variant!("splat_rasterize_rgb_depth_r16_texels_backward", TEXEL_BACKWARD_C3_DEPTH),
        ],
        pack: variant!("splat_rasterize_rgb_depth_pack", PACK_DEPTH),
        reduce: variant!("splat_rasterize_rgb_depth_reduce", REDUCE_C3_DEPTH),
        texel_reduce: variant!("splat_rasterize_rgb_depth_texels_reduce", REDUCE_C3_DEPTH),
    },
    Variant {
        channels: 4,
        depth: false,
        staged: [
            [variant!("splat_rasterize_c4_r2", FORWARD), variant!("splat_rasterize_c4_r2_backward", BACKWARD_C4)],
            [variant!("splat_rasterize_c4_r8", FORWARD), variant!("splat_rasterize_c4_r8_backward", BACKWARD_C4)],
            [variant!("splat_rasterize_c4_r16", FORWARD), variant!("splat_rasterize_c4_r16_backward", BACKWARD_C4)],
        ],
        texels: [
            variant!("splat_rasterize_c4_r16_texels", TEXEL_FORWARD),
            variant!("splat_rasterize_c4_r16_texels_backward", TEXEL_BACKWARD_C4),
        ],
        pack: variant!("splat_rasterize_c4_pack", PACK),
        reduce: variant!("splat_rasterize_c4_reduce", REDUCE_C4),
        texel_reduce: variant!("splat_rasterize_c4_texels_reduce", REDUCE_C4),
    },
    Variant {
        channels: 4,
        depth: true,
        staged: [
            [
                variant!("splat_rasterize_c4_depth_r2", FORWARD_DEPTH),
                variant!("splat_rasterize_c4_depth_r2_backward", BACKWARD_C4_DEPTH),
            ],
            [
                variant!("splat_rasterize_c4_depth_r8", FORWARD_DEPTH),
                variant!("splat_rasterize_c4_depth_r8_backward", BACKWARD_C4_DEPTH),
            ],
            [
                variant!("splat_rasterize_c4_depth_r16", FORWARD_DEPTH),
                variant!("splat_rasterize_c4_depth_r16_backward", BACKWARD_C4_DEPTH),
            ],
        ],
        texels: [
            variant!("splat_rasterize_c4_depth_r16_texels", TEXEL_FORWARD_DEPTH),
            variant!("splat_rasterize_c4_depth_r16_texels_backward", TEXEL_BACKWARD_C4_DEPTH),
        ],
        pack: variant!("splat_rasterize_c4_depth_pack", PACK_DEPTH),
        reduce: variant!("splat_rasterize_c4_depth_reduce", REDUCE_C4_DEPTH),
        texel_reduce: variant!("splat_rasterize_c4_depth_texels_reduce", REDUCE_C4_DEPTH),
    },
];

/// The forward kernels behind a host's depth buffer (`HOST_DEPTH`), built for RGB with the depth
/// plane only (what a host composites): staged per [`ROW_VARIANTS`] entry, and the texel path.
#[derive(Debug)]
pub(crate) struct Occluded {
    pub staged: [KernelDecl; 3],
    pub texels: KernelDecl,
}

pub(crate) static OCCLUDED: Occluded = Occluded {
    staged: [
        variant!("splat_rasterize_rgb_depth_r2_occluded", FORWARD_OCCLUDED),
        variant!("splat_rasterize_rgb_depth_r8_occluded", FORWARD_OCCLUDED),
        variant!("splat_rasterize_rgb_depth_r16_occluded", FORWARD_OCCLUDED),
    ],
    texels: variant!("splat_rasterize_rgb_depth_r16_texels_occluded", TEXEL_FORWARD_OCCLUDED),
};
