//! The fixed texel-space tables of a template mesh (DESIGN §5 step 1 and §6), computed once on
//! the CPU: which face covers each texel and where, and the list of kept sample points.
//!
//! # UV raster — [`rasterize_uv`]
//! - Input: `corner_uvs`, three per face (per-corner UVs as OBJ `vt` gives them, so seams are
//!   allowed and nothing assumes vertices and UVs correspond); face `f`'s corners are
//!   `3f, 3f + 1, 3f + 2`. `v` points up, as in the OBJ.
//! - Output: [`UvRaster`], `R × R` texels in row-major order (texel `(i, j)` at `i·R + j`).
//!   Texel `(i, j)` has its centre at `u = (j + 0.5)/R`, `v = 1 − (i + 0.5)/R`: row 0 is
//!   `v = 1` (image convention), column 0 is `u = 0`.
//! - Per texel: the covering face, the barycentrics `(b0, b1, b2)` of the centre w.r.t. that
//!   face's corners 0, 1, 2 in UV space (the 3D point is `b0·v0 + b1·v1 + b2·v2`; each
//!   `b_k ∈ [0, 1]`, `Σ b_k = 1` to float32 rounding), and coverage 1. An uncovered texel has
//!   face [`NO_FACE`], barycentrics `[0, 0, 0]` and coverage 0.
//! - Edge rule: a centre is inside a face when every barycentric is `≥ −1e-9` (inclusive, with
//!   a tiny relative tolerance), and when several faces contain it the **lowest face index
//!   wins**. The barycentrics of a centre accepted through the tolerance are clamped to `≥ 0`
//!   and renormalized. Each edge function is evaluated from the edge's endpoints in a
//!   canonical (lexicographic) order, so two faces sharing an edge (the same two UVs) get
//!   exactly opposite values at every centre and a centre is never missed by both: a tiled
//!   region has no gaps, whichever way the centres round. The tolerance covers what
//!   consistency per edge cannot: centres within rounding of a shared vertex, and centres
//!   that are exactly on an edge in real arithmetic but not after rounding their coordinates.
//!   It is below float32 rounding of the UVs (~6e-8), so whether a centre on an island's
//!   outer boundary is covered depends on how that boundary's UVs rounded; shared edges and
//!   vertices are unaffected, because both sides see the same bits.
//! - Faces with zero UV area, or a non-finite UV, cover nothing. Parts of faces outside
//!   `[0, 1]²` are clipped.
//! - Cost: one bounding-box scan per face with affine edge functions, `O(F + Σ bbox texels)`.
//!
//! # Sample grid — [`sample_grid`]
//! - `G × G` points at `linspace(−1, 1, G)` in both axes (`G = 1` gives the single point `−1`,
//!   as `torch.linspace` does), `x` along texel columns (`u`), `y` along rows (`y = −1` at
//!   row 0, i.e. `v = 1`). Grid index of `(ix, iy)`: `iy·G + ix`.
//! - A point is kept when the raster's coverage, sampled there with PyTorch `grid_sample`
//!   semantics (bilinear, `align_corners = False`, zeros padding, the one definition in
//!   [`grid_sample_cpu`]), is `≥ min_coverage` (DESIGN default 0.99). So `min_coverage = 0`
//!   keeps every point. The decision is made at the float32 points that are stored, i.e. the
//!   points the GPU samples at.
//! - Output: [`SampleGrid`], kept points only, in ascending grid index.

use crate::kernels::texel::grid_sample::{grid_sample_cpu, MapShape};

/// Face index of an uncovered texel.
pub const NO_FACE: u32 = u32::MAX;

/// Barycentric tolerance of the inside test: far above the float64 rounding of the edge
/// functions (~1e-16 relative) and far below anything a texel centre can resolve.
const INSIDE_TOLERANCE: f64 = 1e-9;

/// The covering face and barycentrics of every texel centre (see the module contract).
#[derive(Debug, Clone, PartialEq)]
pub struct UvRaster {
    /// `R`: the map is `R × R`.
    pub resolution: usize,
    /// Covering face per texel, [`NO_FACE`] where none; `R²`, row-major, row 0 at `v = 1`.
    pub face: Vec<u32>,
    /// Barycentrics of the centre w.r.t. the covering face's corners 0, 1, 2; zeros where
    /// uncovered.
    pub barycentric: Vec<[f32; 3]>,
    /// 1.0 where covered, 0.0 elsewhere.
    pub coverage: Vec<f32>,
}

impl UvRaster {
    /// Number of covered texels.
    pub fn covered(&self) -> usize {
        self.face.iter().filter(|&&f| f != NO_FACE).count()
    }
}

/// An affine edge function `a·u + b·v + c`, signed so that it is positive inside its face.
#[derive(Debug, Clone, Copy)]
struct EdgeFn {
    a: f64,
    b: f64,
    c: f64,
}

impl EdgeFn {
    /// The edge `p → q` of a face with orientation `orient` (±1). The coefficients come from the
    /// endpoints in lexicographic order and the sign is applied afterwards; negation is exact,
    /// so the neighbour across the edge evaluates exactly the opposite value.
    fn new(p: [f64; 2], q: [f64; 2], orient: f64) -> Self {
        let forward = p[0] < q[0] || (p[0] == q[0] && p[1] <= q[1]);
        let (p, q, s) = if forward { (p, q, orient) } else { (q, p, -orient) };
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        // (q − p) × (x − p) = −dy·u + dx·v + (dy·p_u − dx·p_v)
        let (a, b, c) = (-dy, dx, dy * p[0] - dx * p[1]);
        Self { a: s * a, b: s * b, c: s * c }
    }

    /// The part constant along a row; evaluating as `a·u + row(v)` in this one order everywhere
    /// keeps the two faces of an edge bitwise opposite.
    fn row(&self, v: f64) -> f64 {
        self.b * v + self.c
    }
}

/// One face, ready to test texel centres against.
#[derive(Debug, Clone, Copy)]
struct Face {
    /// Edge functions opposite corners 0, 1, 2: their values are the unnormalized barycentrics.
    edges: [EdgeFn; 3],
    /// Smallest accepted edge value: `−INSIDE_TOLERANCE·|2·area|`.
    min_weight: f64,
    /// UV bounding box `[u_min, u_max, v_min, v_max]`.
    bounds: [f64; 4],
}

impl Face {
    fn new(uv: &[[f32; 2]]) -> Option<Self> {
        let p: [[f64; 2]; 3] = [0, 1, 2].map(|k| [f64::from(uv[k][0]), f64::from(uv[k][1])]);
        if !p.iter().flatten().all(|x| x.is_finite()) {
            return None;
        }
        let area2 = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
        if area2 == 0.0 || !area2.is_finite() {
            return None;
        }
        let orient = area2.signum();
        let edges = [EdgeFn::new(p[1], p[2], orient), EdgeFn::new(p[2], p[0], orient), EdgeFn::new(p[0], p[1], orient)];
        let (us, vs) = (p.map(|c| c[0]), p.map(|c| c[1]));
        let bounds = [
            us[0].min(us[1]).min(us[2]),
            us[0].max(us[1]).max(us[2]),
            vs[0].min(vs[1]).min(vs[2]),
            vs[0].max(vs[1]).max(vs[2]),
        ];
        Some(Self { edges, min_weight: -INSIDE_TOLERANCE * area2.abs(), bounds })
    }

    /// Barycentrics of the centre `(u, ·)` of a row whose constant parts are `row`, if inside.
    fn barycentric(&self, u: f64, row: [f64; 3]) -> Option<[f32; 3]> {
        let w = [0, 1, 2].map(|k| self.edges[k].a * u + row[k]);
        if !w.iter().all(|&x| x >= self.min_weight) {
            return None;
        }
        let w = w.map(|x| x.max(0.0));
        let sum = w[0] + w[1] + w[2];
        // Inside with a nonzero area, the weights sum to ≈ 2·|area| > 0; the guard only keeps a
        // pathological sliver from producing NaN.
        if sum <= 0.0 {
            return None;
        }
        Some(w.map(|x| (x / sum) as f32))
    }

    /// Texel index range `[lo, hi)` along one axis whose centres `(k + 0.5)/R` can lie in
    /// `[lo_coord, hi_coord]` (coordinates in texel units along that axis), widened by one
    /// texel so the tolerance band is never clipped; the inside test decides.
    fn span(lo_coord: f64, hi_coord: f64, r: usize) -> (usize, usize) {
        let rf = r as f64;
        let lo = ((lo_coord - 0.5).ceil() - 1.0).clamp(0.0, rf);
        let hi = ((hi_coord - 0.5).floor() + 2.0).clamp(0.0, rf);
        (lo as usize, hi as usize)
    }
}

/// Texel centre coordinates: `u` per column and `v` per row (module contract).
fn centres(r: usize) -> (Vec<f64>, Vec<f64>) {
    let rf = r as f64;
    let u = (0..r).map(|j| (j as f64 + 0.5) / rf).collect();
    let v = (0..r).map(|i| 1.0 - (i as f64 + 0.5) / rf).collect();
    (u, v)
}

/// Rasterizes the UV layout at `resolution × resolution` (module contract).
///
/// # Panics
/// If `corner_uvs.len()` is not a multiple of 3, or there are `u32::MAX` faces or more.
pub fn rasterize_uv(corner_uvs: &[[f32; 2]], resolution: usize) -> UvRaster {
    assert!(corner_uvs.len().is_multiple_of(3), "corner_uvs holds 3 UVs per face, got {}", corner_uvs.len());
    let faces = corner_uvs.len() / 3;
    assert!(faces < NO_FACE as usize, "{faces} faces do not fit below NO_FACE");
    let r = resolution;
    let rf = r as f64;
    let (us, vs) = centres(r);
    let mut face = vec![NO_FACE; r * r];
    let mut barycentric = vec![[0.0f32; 3]; r * r];
    // Faces in ascending order and a texel is written only while unclaimed: the lowest face
    // index containing a centre wins.
    for (f, uv) in corner_uvs.chunks_exact(3).enumerate() {
        let Some(tri) = Face::new(uv) else { continue };
        let [u_min, u_max, v_min, v_max] = tri.bounds;
        let (j0, j1) = Face::span(u_min * rf, u_max * rf, r);
        // Rows run downwards in v: row i's centre is at (1 − v)·R = i + 0.5.
        let (i0, i1) = Face::span((1.0 - v_max) * rf, (1.0 - v_min) * rf, r);
        for (i, &v) in (i0..i1).zip(&vs[i0..i1]) {
            let row = tri.edges.map(|e| e.row(v));
            let texels = i * r + j0..i * r + j1;
            for ((owner, bary), &u) in face[texels.clone()].iter_mut().zip(&mut barycentric[texels]).zip(&us[j0..j1]) {
                if *owner != NO_FACE {
                    continue;
                }
                if let Some(b) = tri.barycentric(u, row) {
                    *owner = f as u32;
                    *bary = b;
                }
            }
        }
    }
    let coverage = face.iter().map(|&f| if f == NO_FACE { 0.0 } else { 1.0 }).collect();
    UvRaster { resolution: r, face, barycentric, coverage }
}

/// The kept sample points of the `G × G` grid (module contract).
#[derive(Debug, Clone, PartialEq)]
pub struct SampleGrid {
    /// `G`: the full grid is `G × G`.
    pub g: usize,
    /// Kept points `(x, y)` in `[−1, 1]`, in ascending grid index.
    pub points: Vec<[f32; 2]>,
    /// Grid index `iy·G + ix` of each kept point.
    pub indices: Vec<u32>,
}

/// `linspace(−1, 1, g)` rounded once to float32. Two-sided like `torch.linspace` (the first
/// half counted up from −1, the rest down from 1), so the grid is exactly symmetric about 0.
fn linspace(g: usize) -> Vec<f32> {
    if g == 1 {
        return vec![-1.0];
    }
    let step = 2.0 / (g as f64 - 1.0);
    (0..g).map(|k| if k < g / 2 { -1.0 + step * k as f64 } else { 1.0 - step * (g - 1 - k) as f64 } as f32).collect()
}

/// Samples the raster's coverage at the `g × g` grid and keeps the points where it is
/// `≥ min_coverage` (module contract).
///
/// # Panics
/// If `g²` does not fit in `u32`.
pub fn sample_grid(raster: &UvRaster, g: usize, min_coverage: f32) -> SampleGrid {
    assert!(g.checked_mul(g).is_some_and(|n| u32::try_from(n).is_ok()), "a {g}×{g} grid does not fit u32 indices");
    let axis = linspace(g);
    let all: Vec<[f32; 2]> = axis.iter().flat_map(|&y| axis.iter().map(move |&x| [x, y])).collect();
    let r = raster.resolution;
    let map: Vec<f64> = raster.coverage.iter().map(|&c| f64::from(c)).collect();
    let points64: Vec<[f64; 2]> = all.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
    let sampled = grid_sample_cpu(&map, MapShape { channels: 1, height: r, width: r }, &points64);
    let threshold = f64::from(min_coverage);
    let (mut points, mut indices) = (Vec::new(), Vec::new());
    for (s, (&p, &c)) in all.iter().zip(&sampled).enumerate() {
        if c >= threshold {
            points.push(p);
            indices.push(s as u32);
        }
    }
    SampleGrid { g, points, indices }
}

/// The face containing each sample point in UV space and the point's barycentrics there, for
/// lifting each sample with the frame of its own face (the local-UV sampling ablation).
///
/// Point `(x, y)` in `[−1, 1]` lies at `u = (x + 1)/2`, `v = (1 − y)/2` (the sample grid's
/// convention). The candidates are the faces covering the 4 × 4 texels around the point (every
/// texel its bilinear footprint reads, and one more on each side); the lowest-index candidate
/// containing the point (the raster's inside test and tolerance) wins. A point inside none of them
/// (in a seam's gap, past an island's rim) takes the candidate it is least outside of (the
/// largest smallest barycentric), its barycentrics clamped to `≥ 0` and renormalized. A point with
/// no covered texel near gets [`NO_FACE`] and zeros.
pub fn locate_points(corner_uvs: &[[f32; 2]], raster: &UvRaster, points: &[[f32; 2]]) -> (Vec<u32>, Vec<[f32; 3]>) {
    let r = raster.resolution as i64;
    let mut faces = Vec::with_capacity(points.len());
    let mut barycentrics = Vec::with_capacity(points.len());
    let mut candidates = Vec::with_capacity(16);
    for p in points {
        let (u, v) = ((f64::from(p[0]) + 1.0) / 2.0, (1.0 - f64::from(p[1])) / 2.0);
        let (col, row) = ((u * r as f64 - 0.5).floor() as i64, ((1.0 - v) * r as f64 - 0.5).floor() as i64);
        candidates.clear();
        for i in (row - 1..=row + 2).filter(|i| (0..r).contains(i)) {
            for j in (col - 1..=col + 2).filter(|j| (0..r).contains(j)) {
                let f = raster.face[(i * r + j) as usize];
                if f != NO_FACE {
                    candidates.push(f);
                }
            }
        }
        candidates.sort_unstable();
        candidates.dedup();
        let mut best: Option<(f64, u32, [f64; 3])> = None;
        for &f in &candidates {
            let Some(tri) = Face::new(&corner_uvs[3 * f as usize..3 * f as usize + 3]) else { continue };
            let w = [0, 1, 2].map(|k| tri.edges[k].a * u + tri.edges[k].row(v));
            let sum = w[0] + w[1] + w[2];
            if w.iter().all(|&x| x >= tri.min_weight) {
                best = Some((f64::INFINITY, f, w));
                break;
            }
            let least = w.iter().copied().fold(f64::INFINITY, f64::min) / sum;
            if best.is_none_or(|(b, _, _)| least > b) {
                best = Some((least, f, w));
            }
        }
        match best {
            Some((_, f, w)) => {
                let w = w.map(|x| x.max(0.0));
                let sum = w[0] + w[1] + w[2];
                faces.push(f);
                barycentrics.push(if sum > 0.0 { w.map(|x| (x / sum) as f32) } else { [1.0, 0.0, 0.0] });
            }
            None => {
                faces.push(NO_FACE);
                barycentrics.push([0.0; 3]);
            }
        }
    }
    (faces, barycentrics)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SplitMix64;
    use std::time::Instant;

    /// Every texel against every face with the same predicate: the bounding-box scan must
    /// not clip anything, including faces hanging off `[0, 1]²` and sub-texel faces.
    fn rasterize_naive(corner_uvs: &[[f32; 2]], r: usize) -> UvRaster {
        let (us, vs) = centres(r);
        let mut face = vec![NO_FACE; r * r];
        let mut barycentric = vec![[0.0f32; 3]; r * r];
        for i in 0..r {
            for j in 0..r {
                for (f, uv) in corner_uvs.chunks_exact(3).enumerate() {
                    let Some(tri) = Face::new(uv) else { continue };
                    if let Some(b) = tri.barycentric(us[j], tri.edges.map(|e| e.row(vs[i]))) {
                        face[i * r + j] = f as u32;
                        barycentric[i * r + j] = b;
                        break;
                    }
                }
            }
        }
        let coverage = face.iter().map(|&f| if f == NO_FACE { 0.0 } else { 1.0 }).collect();
        UvRaster { resolution: r, face, barycentric, coverage }
    }

    #[test]
    fn bounding_box_scan_matches_a_scan_of_every_texel() {
        let mut rng = SplitMix64::new(7);
        for r in [1, 2, 5, 16, 37] {
            let mut uvs = Vec::new();
            for f in 0..60 {
                // Mix of large faces reaching outside the unit square and sub-texel ones.
                let (c, s) = if f % 3 == 0 {
                    (rng.range(-0.3, 1.3), rng.range(0.1, 1.0))
                } else {
                    (rng.range(0.0, 1.0), rng.range(0.0, 3.0) / r as f32)
                };
                for _ in 0..3 {
                    uvs.push([c + rng.range(-s, s), c * 0.7 + 0.1 + rng.range(-s, s)]);
                }
            }
            assert_eq!(rasterize_uv(&uvs, r), rasterize_naive(&uvs, r), "R = {r}");
        }
    }

    #[test]
    fn an_edge_evaluates_to_exact_opposites_from_its_two_faces() {
        let mut rng = SplitMix64::new(11);
        for _ in 0..1000 {
            let p = [f64::from(rng.f32()), f64::from(rng.f32())];
            let q = [f64::from(rng.f32()), f64::from(rng.f32())];
            let (u, v) = (f64::from(rng.f32()), f64::from(rng.f32()));
            let (e, e_rev) = (EdgeFn::new(p, q, 1.0), EdgeFn::new(q, p, 1.0));
            assert_eq!((e.a * u + e.row(v)).to_bits(), (-(e_rev.a * u + e_rev.row(v))).to_bits());
        }
    }

    #[test]
    fn span_covers_every_centre_in_range() {
        for r in [1usize, 3, 10] {
            for lo10 in -15..=(10 * r as i32 + 15) {
                for w10 in 0..25 {
                    let (lo, hi) = (f64::from(lo10) / 10.0, f64::from(lo10 + w10) / 10.0);
                    let (a, b) = Face::span(lo, hi, r);
                    for k in 0..r {
                        let c = k as f64 + 0.5;
                        if c >= lo && c <= hi {
                            assert!(a <= k && k < b, "R {r}: centre {c} in [{lo}, {hi}] outside span [{a}, {b})");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn linspace_matches_torch_endpoints_and_symmetry() {
        assert_eq!(linspace(0), Vec::<f32>::new());
        assert_eq!(linspace(1), vec![-1.0]);
        assert_eq!(linspace(2), vec![-1.0, 1.0]);
        assert_eq!(linspace(3), vec![-1.0, 0.0, 1.0]);
        for g in [4, 7, 23, 512] {
            let x = linspace(g);
            assert_eq!((x[0], x[g - 1]), (-1.0, 1.0));
            for k in 0..g {
                assert_eq!(x[k], -x[g - 1 - k], "G {g}, k {k}");
                assert!((f64::from(x[k]) - (-1.0 + 2.0 * k as f64 / (g - 1) as f64)).abs() < 1e-7);
            }
        }
    }

    /// A regular `n × n` grid of cells, two triangles each: `2n²` faces tiling `[0, 1]²`.
    fn grid_mesh(n: usize) -> Vec<[f32; 2]> {
        let at = |i: usize, j: usize| [i as f32 / n as f32, j as f32 / n as f32];
        let mut uvs = Vec::with_capacity(6 * n * n);
        for y in 0..n {
            for x in 0..n {
                uvs.extend([at(x, y), at(x + 1, y), at(x + 1, y + 1), at(x, y), at(x + 1, y + 1), at(x, y + 1)]);
            }
        }
        uvs
    }

    #[test]
    fn located_points_lie_in_their_face_at_their_barycentrics() {
        let mut rng = SplitMix64::new(11);
        let uvs = grid_mesh(9);
        let raster = rasterize_uv(&uvs, 32);
        let points: Vec<[f32; 2]> = (0..500).map(|_| [rng.range(-0.999, 0.999), rng.range(-0.999, 0.999)]).collect();
        let (faces, bary) = locate_points(&uvs, &raster, &points);
        for ((p, &f), b) in points.iter().zip(&faces).zip(&bary) {
            let (u, v) = ((p[0] + 1.0) / 2.0, (1.0 - p[1]) / 2.0);
            let c = &uvs[3 * f as usize..3 * f as usize + 3];
            let at = [0, 1].map(|a| b[0] * c[0][a] + b[1] * c[1][a] + b[2] * c[2][a]);
            assert!((at[0] - u).abs() < 1e-5 && (at[1] - v).abs() < 1e-5, "{p:?}: face {f} {b:?} gives {at:?}");
            assert!(b.iter().all(|&x| x >= 0.0) && (b.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            // The lowest-index face containing it, as a scan of every face finds it.
            let first = (0..uvs.len() / 3)
                .find(|&g| {
                    Face::new(&uvs[3 * g..3 * g + 3]).is_some_and(|t| {
                        let (u, v) = (f64::from(u), f64::from(v));
                        (0..3).all(|k| t.edges[k].a * u + t.edges[k].row(v) >= t.min_weight)
                    })
                })
                .unwrap();
            assert_eq!(f as usize, first, "{p:?}");
        }
        // Off the mesh (a quarter of the map uncovered): the nearest face, clamped; nothing near: none.
        let corner: Vec<[f32; 2]> = grid_mesh(4).iter().map(|uv| [uv[0] * 0.5, uv[1] * 0.5]).collect();
        let raster = rasterize_uv(&corner, 16);
        let (faces, bary) = locate_points(&corner, &raster, &[[0.02, 0.5], [0.9, -0.9]]);
        assert_ne!(faces[0], NO_FACE, "just past the rim: the rim's face");
        assert!(bary[0].iter().all(|&x| x >= 0.0) && (bary[0].iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!((faces[1], bary[1]), (NO_FACE, [0.0; 3]));
    }

    /// Timing only, no assertions on it: `cargo test --release --lib uv_raster -- --ignored --nocapture`.
    #[test]
    #[ignore = "timing; run on demand"]
    fn timing_r1024() {
        for n in [71, 224] {
            let uvs = grid_mesh(n);
            let start = Instant::now();
            let raster = rasterize_uv(&uvs, 1024);
            let raster_s = start.elapsed().as_secs_f64();
            let start = Instant::now();
            let grid = sample_grid(&raster, 512, 0.99);
            let grid_s = start.elapsed().as_secs_f64();
            assert_eq!(raster.covered(), 1024 * 1024);
            println!(
                "R=1024, {} faces: rasterize_uv {:.1} ms; sample_grid G=512 {:.1} ms ({} kept)",
                uvs.len() / 3,
                raster_s * 1e3,
                grid_s * 1e3,
                grid.points.len()
            );
        }
    }
}
