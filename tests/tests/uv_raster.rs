//! UV raster and sample grid (CPU, no GPU): hand-counted coverage, the row convention, the edge
//! rule on shared edges and vertices, seams, degenerate faces, random layouts against lattice
//! bounds and an independent per-texel reference, and the kept samples against closed-form
//! bilinear footprints.

use engine::kernels::texel::uv_raster::{rasterize_uv, sample_grid, UvRaster, NO_FACE};
use texavatars_tests::Rng;

/// Texel centre `(u, v)` of row `i`, column `j`: row 0 at `v = 1`.
fn centre(r: usize, i: usize, j: usize) -> [f64; 2] {
    [(j as f64 + 0.5) / r as f64, 1.0 - (i as f64 + 0.5) / r as f64]
}

/// Barycentrics of `p` by Cramer's rule in float64 (independent of the rasterizer's edge
/// functions).
fn bary(tri: &[[f32; 2]], p: [f64; 2]) -> [f64; 3] {
    let q = |k: usize| [f64::from(tri[k][0]), f64::from(tri[k][1])];
    let (a, b, c) = (q(0), q(1), q(2));
    let d = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
    let b1 = ((p[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (p[1] - a[1])) / d;
    let b2 = ((b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1])) / d;
    [1.0 - b1 - b2, b1, b2]
}

fn min3(b: [f64; 3]) -> f64 {
    b[0].min(b[1]).min(b[2])
}

fn unit(rng: &mut Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Shapes, uncovered texels, and for covered ones: `b_k ∈ [0, 1]`, `Σ b_k = 1` and
/// `Σ b_k uv_k` = the texel centre, all to 1e-6.
fn check_raster(raster: &UvRaster, uvs: &[[f32; 2]]) {
    let r = raster.resolution;
    assert_eq!((raster.face.len(), raster.barycentric.len(), raster.coverage.len()), (r * r, r * r, r * r));
    for i in 0..r {
        for j in 0..r {
            let t = i * r + j;
            let (f, b) = (raster.face[t], raster.barycentric[t]);
            if f == NO_FACE {
                assert_eq!((b, raster.coverage[t]), ([0.0; 3], 0.0), "uncovered texel ({i}, {j})");
                continue;
            }
            assert_eq!(raster.coverage[t], 1.0, "covered texel ({i}, {j})");
            assert!((f as usize) < uvs.len() / 3, "texel ({i}, {j}): face {f} out of range");
            assert!(b.iter().all(|&x| (0.0..=1.0).contains(&x)), "texel ({i}, {j}): barycentrics {b:?}");
            assert!(
                (b.iter().sum::<f32>() - 1.0).abs() <= 1e-6,
                "texel ({i}, {j}): barycentrics {b:?} do not sum to 1"
            );
            let tri = &uvs[3 * f as usize..3 * f as usize + 3];
            let c = centre(r, i, j);
            for axis in 0..2 {
                let got: f64 = (0..3).map(|k| f64::from(b[k]) * f64::from(tri[k][axis])).sum();
                assert!(
                    (got - c[axis]).abs() <= 1e-6,
                    "texel ({i}, {j}) face {f}: Σ b·uv = {got} on axis {axis}, centre {}",
                    c[axis]
                );
            }
        }
    }
}

fn faces_of(raster: &UvRaster) -> Vec<usize> {
    let mut count = vec![0; raster.face.iter().filter(|&&f| f != NO_FACE).map(|&f| f as usize + 1).max().unwrap_or(0)];
    for &f in raster.face.iter().filter(|&&f| f != NO_FACE) {
        count[f as usize] += 1;
    }
    count
}

#[test]
fn single_triangle_hand_counts() {
    // Corners (0,0), (1,0), (0,1): a centre is inside iff u + v ≤ 1, i.e. (j + 0.5)/R +
    // 1 − (i + 0.5)/R ≤ 1 ⟺ j ≤ i (the diagonal j = i lies exactly on the hypotenuse and is
    // included). Row i covers columns 0..=i: R(R+1)/2 texels — 10 at R = 4, 15 at R = 5 (where
    // the centres on the hypotenuse are only on it up to rounding).
    let tri = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
    for r in [1, 4, 5, 37] {
        let raster = rasterize_uv(&tri, r);
        check_raster(&raster, &tri);
        assert_eq!(raster.covered(), r * (r + 1) / 2, "R = {r}");
        for i in 0..r {
            for j in 0..r {
                assert_eq!(raster.face[i * r + j] == 0, j <= i, "R = {r}, texel ({i}, {j})");
            }
        }
    }
    // Corners (0.2,0.2), (0.8,0.2), (0.2,0.8) at R = 5 (centres 0.1, 0.3, …, 0.9): inside iff
    // u ≥ 0.2, v ≥ 0.2, u + v ≤ 1 (+1.5e-8 from rounding 0.2 and 0.8 to float32), so
    // u = 0.3: v ∈ {0.3, 0.5, 0.7}; u = 0.5: v ∈ {0.3, 0.5}; u = 0.7: v = 0.3 — 6 texels.
    let tri = [[0.2, 0.2], [0.8, 0.2], [0.2, 0.8]];
    let raster = rasterize_uv(&tri, 5);
    check_raster(&raster, &tri);
    assert_eq!(raster.covered(), 6);
    // (u, v) = (0.3, 0.3) is row 3, column 1.
    assert_eq!(raster.face[3 * 5 + 1], 0);
    // Clockwise corners cover the same texels with the same barycentrics per corner.
    let cw = [tri[0], tri[2], tri[1]];
    let raster_cw = rasterize_uv(&cw, 5);
    assert_eq!(raster_cw.face, raster.face);
    for (a, b) in raster.barycentric.iter().zip(&raster_cw.barycentric) {
        assert_eq!([a[0], a[2], a[1]], *b);
    }
}

#[test]
fn unit_square_shared_diagonal_lowest_face_wins() {
    let (a, b, c, d) = ([0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]);
    for r in [1, 2, 4, 5, 7, 37, 64] {
        // Split along u = v: centre (i, j) is on it iff i + j = R − 1, below it (v < u, face
        // ABC) iff i + j > R − 1. With ABC first it owns the diagonal: R(R+1)/2 texels; with
        // ACD first that one does. Every centre is covered exactly once.
        for (uvs, first_owns) in [([a, b, c, a, c, d], true), ([a, c, d, a, b, c], false)] {
            let raster = rasterize_uv(&uvs, r);
            check_raster(&raster, &uvs);
            assert_eq!(raster.covered(), r * r, "R = {r}: gaps on the diagonal");
            assert_eq!(faces_of(&raster)[0], r * (r + 1) / 2, "R = {r}: face 0 count");
            for i in 0..r {
                for j in 0..r {
                    let want = if first_owns { i + j + 1 >= r } else { i + j < r };
                    assert_eq!(raster.face[i * r + j] == 0, want, "R = {r}, texel ({i}, {j})");
                }
            }
        }
        // Split along u + v = 1: on it iff i = j; ABD (below) iff j < i.
        let uvs = [a, b, d, b, c, d];
        let raster = rasterize_uv(&uvs, r);
        check_raster(&raster, &uvs);
        assert_eq!(raster.covered(), r * r);
        for i in 0..r {
            for j in 0..r {
                assert_eq!(raster.face[i * r + j], u32::from(j > i), "R = {r}, texel ({i}, {j})");
            }
        }
    }
}

#[test]
fn fan_around_a_vertex_on_a_texel_centre() {
    // Four triangles around O = (0.5, 0.5): at odd R, O is the centre of texel (m, m),
    // m = (R − 1)/2, and both diagonals pass through centres. In integer offsets x = j − m,
    // y = m − i (y up): bottom y ≤ −|x|, right |y| ≤ x, top y ≥ |x|, left |y| ≤ −x; the owner
    // is the lowest-index face whose closed region holds the centre.
    let o = [0.5, 0.5];
    let (a, b, c, d) = ([0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]);
    let tris = [[a, b, o], [b, c, o], [c, d, o], [d, a, o]];
    let region = |k: usize, x: i64, y: i64| match k {
        0 => y <= -x.abs(),
        1 => y.abs() <= x,
        2 => y >= x.abs(),
        _ => y.abs() <= -x,
    };
    for order in [[0, 1, 2, 3], [3, 2, 1, 0], [2, 0, 3, 1]] {
        let uvs: Vec<[f32; 2]> = order.iter().flat_map(|&k| tris[k]).collect();
        for r in [1usize, 3, 7, 37] {
            let raster = rasterize_uv(&uvs, r);
            check_raster(&raster, &uvs);
            assert_eq!(raster.covered(), r * r, "order {order:?}, R = {r}");
            let m = (r as i64 - 1) / 2;
            for i in 0..r {
                for j in 0..r {
                    let (x, y) = (j as i64 - m, m - i as i64);
                    let want = order.iter().position(|&k| region(k, x, y)).unwrap();
                    assert_eq!(raster.face[i * r + j], want as u32, "order {order:?}, R = {r}, texel ({i}, {j})");
                }
            }
        }
    }
}

#[test]
fn mesh_with_vertices_on_texel_centres_has_no_gaps() {
    // A coarse irregular grid whose vertices sit on texel centres (so many centres lie on
    // edges and vertices), cells split along a random diagonal, faces in random corner order.
    // Interior edges and vertices are shared bit for bit, so no interior centre may be missed.
    // The hull runs through the first and last centres: at R = 64 the UVs are exact in float32
    // and every texel is covered; at R = 37 the outermost ring is off the hull by float32
    // rounding of the UVs (~1e-9), beyond the 1e-9 barycentric tolerance, so only the interior
    // is required. A centre strictly inside a face (b ≥ 1e-6) belongs to it.
    for (r, stops) in
        [(37usize, &[0usize, 3, 4, 9, 17, 18, 26, 31, 36][..]), (64, &[0, 3, 4, 9, 17, 18, 26, 31, 40, 47, 55, 63][..])]
    {
        let at = |ix: usize, iy: usize| -> [f32; 2] {
            let c = centre(r, stops[iy], stops[ix]);
            [c[0] as f32, c[1] as f32]
        };
        let mut rng = Rng::new(3);
        let mut uvs = Vec::new();
        for iy in 0..stops.len() - 1 {
            for ix in 0..stops.len() - 1 {
                let (p00, p10, p11, p01) = (at(ix, iy), at(ix + 1, iy), at(ix + 1, iy + 1), at(ix, iy + 1));
                let pair = if rng.next_u32().is_multiple_of(2) {
                    [[p00, p10, p11], [p00, p11, p01]]
                } else {
                    [[p00, p10, p01], [p10, p11, p01]]
                };
                for mut tri in pair {
                    tri.rotate_left(rng.next_u32() as usize % 3);
                    if rng.next_u32().is_multiple_of(2) {
                        tri.swap(1, 2);
                    }
                    uvs.extend(tri);
                }
            }
        }
        let raster = rasterize_uv(&uvs, r);
        check_raster(&raster, &uvs);
        if r == 64 {
            assert_eq!(raster.covered(), r * r);
        }
        for i in 1..r - 1 {
            for j in 1..r - 1 {
                assert_ne!(raster.face[i * r + j], NO_FACE, "R {r}: gap at interior texel ({i}, {j})");
            }
        }
        let mut strict = 0;
        for i in 0..r {
            for j in 0..r {
                for (f, tri) in uvs.chunks_exact(3).enumerate() {
                    if min3(bary(tri, centre(r, i, j))) >= 1e-6 {
                        assert_eq!(raster.face[i * r + j], f as u32, "R {r}: texel ({i}, {j})");
                        strict += 1;
                    }
                }
            }
        }
        assert!(strict > r * r / 2, "R {r}: only {strict} centres strictly inside a face");
    }
}

#[test]
fn row_zero_is_v_one() {
    for r in [10, 37] {
        // A triangle with v > 0.5 lies in rows < R/2; one with v < 0.5 in rows ≥ R/2; one with
        // u < 0.5 in columns < R/2.
        for (tri, half) in [
            ([[0.1, 0.6], [0.9, 0.6], [0.5, 0.95]], "top"),
            ([[0.1, 0.4], [0.9, 0.4], [0.5, 0.05]], "bottom"),
            ([[0.05, 0.1], [0.45, 0.5], [0.05, 0.9]], "left"),
        ] {
            let raster = rasterize_uv(&tri, r);
            check_raster(&raster, &tri);
            assert!(raster.covered() > r * r / 20, "{half}, R = {r}: covered {}", raster.covered());
            for (t, &f) in raster.face.iter().enumerate() {
                let (i, j) = (t / r, t % r);
                if f != NO_FACE {
                    let ok = match half {
                        "top" => 2 * i < r,
                        "bottom" => 2 * i >= r,
                        _ => 2 * j < r,
                    };
                    assert!(ok, "{half} triangle, R = {r}: covers texel ({i}, {j})");
                }
            }
        }
    }
}

#[test]
fn seams_per_corner_uvs_of_shared_vertices() {
    // Two faces sharing the 3D edge v1–v2, laid out as two separate UV islands: the shared
    // vertices have different UVs in each face (6 vt for 4 v, as an OBJ `f v/vt` gives them).
    let positions = [[0.0f64, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 1.0]];
    let vt = [[0.05f32, 0.1], [0.45, 0.1], [0.05, 0.9], [0.9, 0.2], [0.9, 0.9], [0.55, 0.5]];
    let faces_v = [[0usize, 1, 2], [1, 3, 2]];
    let faces_vt = [[0usize, 1, 2], [3, 4, 5]];
    let uvs: Vec<[f32; 2]> = faces_vt.iter().flatten().map(|&k| vt[k]).collect();
    let r = 41;
    let raster = rasterize_uv(&uvs, r);
    check_raster(&raster, &uvs);
    let counts = faces_of(&raster);
    assert!(counts.len() == 2 && counts[0] > 100 && counts[1] > 100, "counts {counts:?}");
    for i in 0..r {
        for j in 0..r {
            let t = i * r + j;
            let f = raster.face[t];
            if f == NO_FACE {
                continue;
            }
            let c = centre(r, i, j);
            assert_eq!(f, u32::from(c[0] > 0.5), "texel ({i}, {j}) in the wrong island");
            // The 3D point from the barycentrics against the affine map of the island, found
            // by inverting the island's UV frame.
            let f = f as usize;
            let b = raster.barycentric[t];
            let p: Vec<f64> =
                (0..3).map(|a| (0..3).map(|k| f64::from(b[k]) * positions[faces_v[f][k]][a]).sum()).collect();
            let w = bary(&uvs[3 * f..3 * f + 3], c);
            for a in 0..3 {
                let want: f64 = (0..3).map(|k| w[k] * positions[faces_v[f][k]][a]).sum();
                assert!((p[a] - want).abs() <= 1e-5, "texel ({i}, {j}) face {f} axis {a}: {} vs {want}", p[a]);
            }
        }
    }
}

#[test]
fn degenerate_uv_triangles_cover_nothing() {
    let collinear = [[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]];
    let coincident = [[0.3, 0.3]; 3];
    let two_same = [[0.2, 0.7], [0.2, 0.7], [0.8, 0.1]];
    let nan = [[f32::NAN, 0.1], [0.9, 0.1], [0.5, 0.9]];
    let inf = [[f32::INFINITY, 0.1], [0.9, 0.1], [0.5, 0.9]];
    let real = [[0.1, 0.1], [0.9, 0.1], [0.5, 0.9]];
    for r in [5, 37] {
        for tri in [collinear, coincident, two_same, nan, inf] {
            let raster = rasterize_uv(&tri, r);
            assert_eq!(raster.covered(), 0, "{tri:?}");
            assert!(raster.barycentric.iter().flatten().all(|&x| x == 0.0));
            assert!(raster.coverage.iter().all(|&x| x == 0.0));
        }
        // Degenerate faces before a real one take nothing from it.
        let alone = rasterize_uv(&real, r);
        let uvs: Vec<[f32; 2]> = [collinear, coincident, two_same, nan, inf, real].concat();
        let raster = rasterize_uv(&uvs, r);
        check_raster(&raster, &uvs);
        assert!(alone.covered() > 0);
        assert_eq!(raster.covered(), alone.covered());
        assert!(raster
            .face
            .iter()
            .zip(&alone.face)
            .all(|(&f, &g)| (f == NO_FACE) == (g == NO_FACE) && (f == NO_FACE || f == 5)));
        assert_eq!(raster.barycentric, alone.barycentric);
    }
    // A sliver of height 1e-7 on the row of centres v = 0.5 (row 18 at R = 37): it covers
    // those centres through its inclusive bottom edge, with finite barycentrics.
    let sliver = [[0.0, 0.5], [1.0, 0.5], [0.5, 0.5 + 1e-7]];
    let raster = rasterize_uv(&sliver, 37);
    check_raster(&raster, &sliver);
    assert!(raster.covered() > 0 && raster.face.iter().enumerate().all(|(t, &f)| f == NO_FACE || t / 37 == 18));
}

/// A jittered `n × n` grid of random triangles, one inside each cell, random orientation.
fn jittered_layout(rng: &mut Rng, n: usize) -> Vec<[f32; 2]> {
    let mut uvs = Vec::new();
    let cell = 1.0 / n as f64;
    for y in 0..n {
        for x in 0..n {
            for _ in 0..3 {
                let (u, v) = ((x as f64 + 0.02 + 0.96 * unit(rng)) * cell, (y as f64 + 0.02 + 0.96 * unit(rng)) * cell);
                uvs.push([u as f32, v as f32]);
            }
        }
    }
    uvs
}

#[test]
fn random_layout_coverage_matches_area_within_lattice_bounds() {
    // Per face, the count of lattice points (texel centres, spacing 1/R) in a closed convex
    // region differs from its area·R² by at most perimeter·R/2 + 1 (Nosarzewska's bound); the
    // tolerance only adds centres within 1e-9 of the boundary.
    let mut rng = Rng::new(17);
    for (n, r) in [(6usize, 101usize), (9, 256), (20, 333)] {
        let uvs = jittered_layout(&mut rng, n);
        let raster = rasterize_uv(&uvs, r);
        check_raster(&raster, &uvs);
        let counts = faces_of(&raster);
        let rf = r as f64;
        let (mut total_area, mut total_count) = (0.0, 0);
        for (f, tri) in uvs.chunks_exact(3).enumerate() {
            let p: Vec<[f64; 2]> = tri.iter().map(|c| [f64::from(c[0]), f64::from(c[1])]).collect();
            let area =
                ((p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1])).abs() / 2.0;
            let perimeter: f64 = (0..3)
                .map(|k| ((p[(k + 1) % 3][0] - p[k][0]).powi(2) + (p[(k + 1) % 3][1] - p[k][1]).powi(2)).sqrt())
                .sum();
            let count = counts.get(f).copied().unwrap_or(0);
            let excess = (count as f64 - area * rf * rf).abs() - (perimeter * rf / 2.0 + 1.0);
            assert!(
                excess <= 0.0,
                "n {n}, R {r}, face {f}: {count} texels for area·R² {:.1}, perimeter·R {:.1}",
                area * rf * rf,
                perimeter * rf
            );
            total_area += area;
            total_count += count;
        }
        assert_eq!(total_count, raster.covered());
        let rel = (total_count as f64 - total_area * rf * rf).abs() / (total_area * rf * rf);
        assert!(rel < 0.1, "n {n}, R {r}: covered {total_count} vs area·R² {:.0}", total_area * rf * rf);
    }
}

#[test]
fn random_overlapping_faces_match_a_per_texel_reference() {
    // Every texel against every face with Cramer's-rule barycentrics: the owner is the lowest
    // face containing the centre. Centres within 1e-6 of some face's boundary are ambiguous
    // between the two computations and skipped; they must stay rare.
    let mut rng = Rng::new(29);
    for r in [16usize, 37, 50] {
        let mut uvs = Vec::new();
        for _ in 0..40 {
            let (cu, cv, s) = (unit(&mut rng) * 1.4 - 0.2, unit(&mut rng) * 1.4 - 0.2, 0.02 + 0.4 * unit(&mut rng));
            for _ in 0..3 {
                uvs.push([
                    (cu + s * (2.0 * unit(&mut rng) - 1.0)) as f32,
                    (cv + s * (2.0 * unit(&mut rng) - 1.0)) as f32,
                ]);
            }
        }
        let raster = rasterize_uv(&uvs, r);
        check_raster(&raster, &uvs);
        let mut skipped = 0;
        for i in 0..r {
            for j in 0..r {
                let m: Vec<f64> = uvs.chunks_exact(3).map(|tri| min3(bary(tri, centre(r, i, j)))).collect();
                if m.iter().any(|x| x.abs() < 1e-6) {
                    skipped += 1;
                    continue;
                }
                let want = m.iter().position(|&x| x > 0.0).map_or(NO_FACE, |f| f as u32);
                assert_eq!(raster.face[i * r + j], want, "R {r}, texel ({i}, {j})");
            }
        }
        assert!(skipped * 100 < r * r, "R {r}: {skipped} ambiguous texels");
        assert!(raster.covered() > r * r / 4);
    }
}

// ---------------------------------------------------------------------------------------------
// Sample grid

/// `linspace(−1, 1, g)[k]` in float64 (`g = 1` gives −1).
fn grid_coord(g: usize, k: usize) -> f64 {
    if g == 1 {
        -1.0
    } else {
        -1.0 + 2.0 * k as f64 / (g - 1) as f64
    }
}

/// The two triangles of the UV rectangle spanning texel columns `[c0, c1)` and rows `[r0, r1)`
/// (edges on texel boundaries, so exactly those centres are covered, half a texel inside).
fn texel_rect(r: usize, c0: usize, c1: usize, r0: usize, r1: usize) -> Vec<[f32; 2]> {
    let rf = r as f32;
    let (u0, u1, v0, v1) = (c0 as f32 / rf, c1 as f32 / rf, 1.0 - r1 as f32 / rf, 1.0 - r0 as f32 / rf);
    vec![[u0, v0], [u1, v0], [u1, v1], [u0, v0], [u1, v1], [u0, v1]]
}

/// Coverage of a run of texels `[k0, k1)` along one axis sampled at `coord` with
/// `align_corners = False`: the sum of the tent weights `max(0, 1 − |pix − k|)`,
/// `pix = ((coord + 1)·R − 1)/2`.
fn tent_coverage(coord: f64, r: usize, k0: usize, k1: usize) -> f64 {
    let pix = ((coord + 1.0) * r as f64 - 1.0) / 2.0;
    (k0..k1).map(|k| (1.0 - (pix - k as f64).abs()).max(0.0)).sum()
}

/// Checks points and indices agree with the grid, ascending, and returns the kept indices.
fn check_grid(grid: &engine::kernels::texel::uv_raster::SampleGrid, g: usize) -> Vec<u32> {
    assert_eq!(grid.g, g);
    assert_eq!(grid.points.len(), grid.indices.len());
    assert!(grid.indices.windows(2).all(|w| w[0] < w[1]), "indices not ascending");
    for (p, &s) in grid.points.iter().zip(&grid.indices) {
        let (ix, iy) = (s as usize % g, s as usize / g);
        assert!(iy < g);
        assert!(
            (f64::from(p[0]) - grid_coord(g, ix)).abs() <= 1e-7 && (f64::from(p[1]) - grid_coord(g, iy)).abs() <= 1e-7,
            "index {s}: point {p:?}"
        );
    }
    grid.indices.clone()
}

#[test]
fn sample_grid_keeps_points_by_their_bilinear_footprint_on_a_rectangle() {
    // An off-centre, non-square rectangle of covered texels: coverage at (x, y) is the
    // product of the tent sums along columns (x) and rows (y, row 0 at y = −1). Swapping the
    // axes or flipping rows changes the kept set.
    for (r, g) in [(37usize, 23usize), (37, 37), (30, 45), (12, 100), (37, 2), (37, 1), (7, 3)] {
        let (c0, c1, r0, r1) = (r / 6, r - r / 10 - 1, 0, r / 2 + 1);
        let uvs = texel_rect(r, c0, c1, r0, r1);
        let raster = rasterize_uv(&uvs, r);
        for t in 0..r * r {
            let (i, j) = (t / r, t % r);
            assert_eq!(
                raster.face[t] != NO_FACE,
                (c0..c1).contains(&j) && (r0..r1).contains(&i),
                "R {r}: texel ({i}, {j})"
            );
        }
        for threshold in [0.99f32, 0.45, 0.27] {
            let grid = sample_grid(&raster, g, threshold);
            let got = check_grid(&grid, g);
            let mut want = Vec::new();
            for iy in 0..g {
                for ix in 0..g {
                    let c = tent_coverage(grid_coord(g, ix), r, c0, c1) * tent_coverage(grid_coord(g, iy), r, r0, r1);
                    assert!(
                        (c - f64::from(threshold)).abs() > 1e-6,
                        "R {r}, G {g}: sample ({ix}, {iy}) sits on the threshold; pick another case"
                    );
                    if c >= f64::from(threshold) {
                        want.push((iy * g + ix) as u32);
                    }
                }
            }
            assert_eq!(got, want, "R {r}, G {g}, threshold {threshold}");
            if g > 3 {
                assert!(
                    !want.is_empty() && want.len() < g * g / 2,
                    "R {r}, G {g}: {} kept — not a discriminating case",
                    want.len()
                );
            }
        }
        // Threshold 0 keeps every sample (coverage is never negative); above 1, none.
        assert_eq!(sample_grid(&raster, g, 0.0).indices, (0..(g * g) as u32).collect::<Vec<_>>());
        assert!(sample_grid(&raster, g, 1.01).indices.is_empty());
    }
}

#[test]
fn sample_grid_on_a_fully_covered_square() {
    // With every texel covered, the sampled coverage is fx·fy, where along an axis the part of
    // the bilinear footprint inside the map is 1 for pix ∈ [0, R − 1], pix + 1 below and
    // R − pix above (pix = ((x + 1)·R − 1)/2, align_corners = False).
    let inside = |coord: f64, r: usize| -> f64 {
        let pix = ((coord + 1.0) * r as f64 - 1.0) / 2.0;
        let rf = r as f64;
        if pix < 0.0 {
            (pix + 1.0).max(0.0)
        } else if pix > rf - 1.0 {
            (rf - pix).max(0.0)
        } else {
            1.0
        }
    };
    let (a, b, c, d) = ([0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]);
    let uvs = [a, b, c, a, c, d];
    for (r, g) in [(37usize, 23usize), (37, 37), (30, 45), (64, 512), (5, 40), (33, 2)] {
        let raster = rasterize_uv(&uvs, r);
        assert_eq!(raster.covered(), r * r);
        for threshold in [0.99f32, 0.9, 0.6] {
            let mut want = 0;
            for iy in 0..g {
                for ix in 0..g {
                    let cov = inside(grid_coord(g, ix), r) * inside(grid_coord(g, iy), r);
                    assert!((cov - f64::from(threshold)).abs() > 1e-6, "R {r}, G {g}: ({ix}, {iy}) on the threshold");
                    want += usize::from(cov >= f64::from(threshold));
                }
            }
            let grid = sample_grid(&raster, g, threshold);
            check_grid(&grid, g);
            assert_eq!(grid.points.len(), want, "R {r}, G {g}, threshold {threshold}");
            // Endpoints ±1 sit at pix = −1/2 and R − 1/2: coverage 1/2 per axis, never kept.
            assert!(want < g * g);
        }
    }
    // G = 1: the single point (−1, −1), coverage 1/2 · 1/2 = 1/4. G = 2: the four corners,
    // 1/4 each.
    let raster = rasterize_uv(&uvs, 37);
    assert_eq!(sample_grid(&raster, 1, 0.25).points, vec![[-1.0, -1.0]]);
    assert!(sample_grid(&raster, 1, 0.26).points.is_empty());
    let two = sample_grid(&raster, 2, 0.25);
    assert_eq!(two.points, vec![[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]]);
    assert_eq!(two.indices, vec![0, 1, 2, 3]);
    assert!(sample_grid(&raster, 2, 0.26).points.is_empty());
    // An empty raster keeps nothing at the default threshold and everything at 0.
    let empty = rasterize_uv(&[], 37);
    assert!(sample_grid(&empty, 23, 0.99).points.is_empty());
    assert_eq!(sample_grid(&empty, 23, 0.0).points.len(), 23 * 23);
    assert_eq!(sample_grid(&raster, 0, 0.99).points.len(), 0);
}
