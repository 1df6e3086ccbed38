//! The kernels a host frame adds, against their CPU references at the edge sizes of DESIGN §9 —
//! 0, 1, odd, one past a workgroup, one past 65,535 workgroups: the composite of a render over
//! background 0 (baked image, premultiplied RGBA, expected depth with +∞ where alpha is 0) and
//! the similarity that places an avatar's Gaussians, and the pack of RGBA into a host image's texels
//! (8-bit and half float). All are forward only (nothing trains through them), so they have no
//! adjoint to check.

use engine::kernels::model::place::{place_cpu, Place};
use engine::kernels::splat::composite::{composite_cpu, Composite, CompositeOutputs};
use engine::kernels::splat::pack_rgba::{pack_rgba_cpu, to_half, PackRgba, PlanarImage, RgbaTexels};
use engine::kernels::splat::rasterize::{RasterFormat, RasterOutputs};
use engine::recorder::MAX_GROUPS_PER_ROW;
use texavatars_tests::{alloc_holding, gpu, record_and_read, upload, Rng};

const PAST_ROW_LIMIT: usize = MAX_GROUPS_PER_ROW as usize * 256 + 1;

fn uniform(rng: &mut Rng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * (rng.next_u32() as f32 / u32::MAX as f32)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn the_composite_matches_its_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let composite = Composite::new(&gpu).unwrap();
    // (width, height): 0 pixels, 1, odd, one past a workgroup, one past 65,535 workgroups.
    for (w, h) in [(0u32, 3u32), (1, 1), (13, 7), (257, 1), (PAST_ROW_LIMIT as u32, 1)] {
        let n = w as usize * h as usize;
        let mut rng = Rng::new(n as u64 ^ 0xC0FF);
        // T = 1 exactly (nothing reached), T = 0 is impossible (the rasterizer stops above 1e-4)
        // but the kernel must still divide safely; the rest random.
        let final_t: Vec<f32> = (0..n).map(|p| if p % 5 == 0 { 1.0 } else { uniform(&mut rng, 1e-4, 1.0) }).collect();
        let premultiplied: Vec<f32> = (0..3 * n).map(|_| uniform(&mut rng, 0.0, 1.0)).collect();
        let depth_sum: Vec<f32> = (0..n).map(|p| (1.0 - final_t[p]) * uniform(&mut rng, 0.5, 9.0)).collect();
        let background = [0.25, 0.5, 1.0];
        let mut raster = RasterOutputs::new(&gpu, RasterFormat::RGB_DEPTH, w, h).unwrap();
        let up = |v: &[f32], name: &str| upload(&gpu, v, name);
        if n > 0 {
            raster.image = up(&premultiplied, "premultiplied");
            raster.final_t = up(&final_t, "final t");
            raster.depth = up(&depth_sum, "depth sum");
        }
        let bg = up(&background, "background");
        let out = CompositeOutputs::new(&gpu, n).unwrap();
        let [baked, rgba, depth] =
            record_and_read(&gpu, [&out.baked, &out.rgba, &out.depth], |rec| composite.record(rec, &raster, &bg, &out));
        let want = composite_cpu(&premultiplied, &final_t, &depth_sum, background);
        assert_eq!(bits(&baked[..3 * n]), bits(&want.baked), "{w}×{h}: baked image");
        assert_eq!(bits(&rgba[..4 * n]), bits(&want.rgba), "{w}×{h}: rgba");
        assert_eq!(bits(&depth[..n]), bits(&want.depth), "{w}×{h}: depth");
        for p in (0..n).step_by(5) {
            assert_eq!((rgba[3 * n + p], depth[p]), (0.0, f32::INFINITY), "{w}×{h}: pixel {p} no Gaussian reached");
        }
    }
}

#[test]
fn the_composite_reference_is_the_compositing_rule() {
    // Premultiplied (0.2, 0.1, 0) at alpha 0.4 over background (1, 1, 1): 0.2 + 0.6, …; the
    // expected depth Σwz / α = 1.2 / 0.4.
    let c = composite_cpu(&[0.2, 0.1, 0.0], &[0.6], &[1.2], [1.0, 1.0, 1.0]);
    let close = |a: f32, b: f32| (a - b).abs() < 1e-6;
    assert!(close(c.baked[0], 0.8) && close(c.baked[1], 0.7) && close(c.baked[2], 0.6), "{:?}", c.baked);
    assert!(close(c.rgba[3], 0.4) && close(c.depth[0], 3.0), "{:?} {:?}", c.rgba, c.depth);
}

#[test]
fn placing_gaussians_matches_its_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let place = Place::new(&gpu).unwrap();
    let (s, angle) = (1.7f32, 0.6f32);
    let (sin, cos) = angle.sin_cos();
    // s·R about z, then t.
    let m = [s * cos, -s * sin, 0.0, 0.5, s * sin, s * cos, 0.0, -2.0, 0.0, 0.0, s, 3.25];
    for n in [0usize, 1, 255, 257, PAST_ROW_LIMIT] {
        let mut rng = Rng::new(n as u64 ^ 0x51);
        let means: Vec<f32> = (0..3 * n).map(|_| uniform(&mut rng, -2.0, 2.0)).collect();
        let covariances: Vec<f32> = (0..6 * n).map(|_| uniform(&mut rng, -1.0, 1.0)).collect();
        // Three guard floats past each tensor keep their values.
        let with_guard = |v: &[f32]| [v, &[-7.5; 3]].concat();
        let up = |v: &[f32], name: &str| upload(&gpu, &with_guard(v), name);
        let (mean_buffer, cov_buffer) = (up(&means, "means"), up(&covariances, "covariances"));
        let [got_means, got_cov] = record_and_read(&gpu, [&mean_buffer, &cov_buffer], |rec| {
            place.record(rec, &mean_buffer, &cov_buffer, n, &m)
        });
        let (mut want_means, mut want_cov) = (means.clone(), covariances.clone());
        place_cpu(&mut want_means, &mut want_cov, &m);
        assert_eq!(bits(&got_means[..3 * n]), bits(&want_means), "n = {n}: means");
        assert_eq!(bits(&got_cov[..6 * n]), bits(&want_cov), "n = {n}: covariances");
        assert!(got_means[3 * n..].iter().chain(&got_cov[6 * n..]).all(|&x| x == -7.5), "n = {n}: a guard was written");
    }
}

#[test]
fn the_place_reference_is_a_similarity() {
    // A quarter turn about z, scale 2, then (1, 0, 0): mean (1, 0, 0) → (1, 2, 0); the covariance
    // diag(1, 4, 9) → 4·diag(4, 1, 9).
    let m = [0.0, -2.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0];
    let (mut means, mut cov) = (vec![1.0, 0.0, 0.0], vec![1.0, 0.0, 0.0, 4.0, 0.0, 9.0]);
    place_cpu(&mut means, &mut cov, &m);
    assert_eq!(means, [1.0, 2.0, 0.0]);
    assert_eq!(cov, [16.0, 0.0, 0.0, 4.0, 0.0, 36.0]);
}

#[test]
fn the_rgba_pack_matches_its_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let pack = PackRgba::new(&gpu).unwrap();
    for n in [0usize, 1, 255, 257, PAST_ROW_LIMIT] {
        let mut rng = Rng::new(n as u64 ^ 0xAB);
        let specials = [f32::NAN, f32::INFINITY, -0.0, 0.0, 1.0, 2.0, -1.0, 0.5 / 255.0, 65504.0, 1e-6];
        let rgba: Vec<f32> = (0..4 * n)
            .map(|i| if i % 9 == 0 { specials[(i / 9) % specials.len()] } else { uniform(&mut rng, -0.25, 1.25) })
            .collect();
        let src = alloc_holding(&gpu, (4 * n).max(1), &rgba, "rgba");
        for format in [RgbaTexels::Unorm8, RgbaTexels::Half] {
            let words = format.words_per_pixel() * n;
            // Three guard words past the texels keep their values.
            let dst = upload(&gpu, &vec![0xDEAD_BEEFu32; words + 3], "texels");
            let [got] = record_and_read(&gpu, [&dst], |rec| {
                pack.record(rec, PlanarImage { planes: &src, pixels: n }, format, &dst)
            });
            let want = pack_rgba_cpu(&rgba, format);
            // Ties (8-bit) and half rounding may land one step away on a GPU (the contract).
            let mut off = 0usize;
            for (i, (&g, &w)) in got[..words].iter().zip(&want).enumerate() {
                let (lanes, width): (Vec<(u32, u32)>, u32) = match format {
                    RgbaTexels::Unorm8 => ((0..4).map(|b| ((g >> (8 * b)) & 0xff, (w >> (8 * b)) & 0xff)).collect(), 8),
                    RgbaTexels::Half => {
                        ((0..2).map(|h| ((g >> (16 * h)) & 0xffff, (w >> (16 * h)) & 0xffff)).collect(), 16)
                    }
                };
                for (a, b) in lanes {
                    let d = a.abs_diff(b);
                    assert!(d <= 1, "{format:?} n = {n}: word {i}: {a:#x} vs {b:#x} ({width}-bit lanes)");
                    off += d as usize;
                }
            }
            assert!(off <= n / 9 + 1, "{format:?} n = {n}: {off} lanes one step off");
            assert!(got[words..].iter().all(|&w| w == 0xDEAD_BEEF), "{format:?} n = {n}: a guard word was written");
        }
    }
}

#[test]
fn the_half_conversion_rounds_to_nearest_even() {
    for (x, h) in [
        (0.0f32, 0x0000u16),
        (-0.0, 0x8000),
        (1.0, 0x3c00),
        (-2.0, 0xc000),
        (65504.0, 0x7bff),
        (65520.0, 0x7c00),
        (f32::INFINITY, 0x7c00),
        (5.960_464_5e-8, 0x0001),
        (1.0 + 1.0 / 2048.0, 0x3c00),
        (1.0 + 3.0 / 2048.0, 0x3c02),
        (0.333_333_34, 0x3555),
    ] {
        assert_eq!(to_half(x), h, "{x}");
    }
    assert_eq!(to_half(f32::NAN) & 0x7c00, 0x7c00);
    assert_ne!(to_half(f32::NAN) & 0x3ff, 0);
}
