//! Which compiled rasterizer kernels serve a [`super::rasterize::RasterFormat`]: a lookup by name
//! over the generated declarations. `glsl/shaders.toml` names them
//! `splat_rasterize_<rgb|c4>[_depth]_<variant>`: per format a forward and an adjoint-partials
//! kernel per [`ROW_VARIANTS`] entry that stage Gaussians through shared memory, the same pair at
//! [`FETCH_ROWS`] reading per-Gaussian records through texel buffers (`_r16_fetch`), the pass
//! that writes those records (`_pack`) and the adjoint's per-Gaussian reduce (`_reduce`,
//! `_fetch_reduce`); RGB with depth also has forwards behind a host's depth (`_occluded`).

use crate::kernel::KernelDecl;
use crate::kernels::by_name;

/// Pixels per invocation of the compiled staged rasterizer variants (`ROWS` in `rasterize.comp`).
pub const ROW_VARIANTS: [u32; 3] = [2, 8, 16];

/// Pixels per invocation of the compiled fetch variants ([`crate::LoadPath::Fetch`]).
pub const FETCH_ROWS: u32 = 16;

/// Floats per Gaussian of the fetch variants' records: three RGBA32F texels.
pub const RECORD_FLOATS: usize = 12;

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

/// One compiled format's kernels.
#[derive(Debug)]
pub(crate) struct Variant {
    /// `[forward, adjoint partials]` per [`ROW_VARIANTS`] entry.
    pub staged: [[&'static KernelDecl; 2]; 3],
    /// `[forward, adjoint partials]` of the fetch path, at [`FETCH_ROWS`].
    pub fetch: [&'static KernelDecl; 2],
    /// The fetch path's records.
    pub pack: &'static KernelDecl,
    /// The adjoint's per-Gaussian sums.
    pub reduce: &'static KernelDecl,
    /// The same, reading every input through texel buffers.
    pub fetch_reduce: &'static KernelDecl,
}

/// `splat_rasterize_rgb_depth`: the name every kernel of a format starts with, if one is built
/// for `channels` (3 or 4).
fn prefix(channels: usize, depth: bool) -> Option<String> {
    let colour = match channels {
        3 => "rgb",
        4 => "c4",
        _ => return None,
    };
    Some(format!("splat_rasterize_{colour}{}", if depth { "_depth" } else { "" }))
}

fn kernel(name: String) -> Option<&'static KernelDecl> {
    by_name(&name)
}

impl Variant {
    /// The kernels compiled for `channels` colours (and the depth plane), if any.
    pub fn find(channels: usize, depth: bool) -> Option<Self> {
        let p = prefix(channels, depth)?;
        let staged_pair = |rows: u32| Some([kernel(format!("{p}_r{rows}"))?, kernel(format!("{p}_r{rows}_backward"))?]);
        Some(Self {
            staged: [staged_pair(ROW_VARIANTS[0])?, staged_pair(ROW_VARIANTS[1])?, staged_pair(ROW_VARIANTS[2])?],
            fetch: [kernel(format!("{p}_r{FETCH_ROWS}_fetch"))?, kernel(format!("{p}_r{FETCH_ROWS}_fetch_backward"))?],
            pack: kernel(format!("{p}_pack"))?,
            reduce: kernel(format!("{p}_reduce"))?,
            fetch_reduce: kernel(format!("{p}_fetch_reduce"))?,
        })
    }
}

/// The forward kernels behind a host's depth buffer (`HOST_DEPTH`), built for RGB with the depth
/// plane only (what a host composites): staged per [`ROW_VARIANTS`] entry, and the fetch path.
#[derive(Debug)]
pub(crate) struct Occluded {
    pub staged: [&'static KernelDecl; 3],
    pub fetch: &'static KernelDecl,
}

impl Occluded {
    pub fn get() -> Self {
        let p = prefix(3, true).expect("RGB is a format");
        let find = |name: String| kernel(name).expect("the occluded rasterizer kernels are in glsl/shaders.toml");
        Self {
            staged: ROW_VARIANTS.map(|rows| find(format!("{p}_r{rows}_occluded"))),
            fetch: find(format!("{p}_r{FETCH_ROWS}_fetch_occluded")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_format_the_manifest_builds_resolves() {
        for channels in [3, 4] {
            for depth in [false, true] {
                assert!(Variant::find(channels, depth).is_some(), "{channels} channels, depth {depth}");
            }
        }
        assert!(Variant::find(5, false).is_none());
        let occluded = Occluded::get();
        assert_eq!(occluded.staged[2].name, "splat_rasterize_rgb_depth_r16_occluded");
    }
}
