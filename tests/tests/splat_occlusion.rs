//! The rasterizer behind a host's depth buffer (forward only): against the float64 CPU reference
//! with the depth test (`rasterize_occluded_cpu`) on every load path this device has, with a
//! plane through the scene and a box in front of part of it; a surface in front of everything
//! hides everything, one behind everything changes no bit; a NaN host depth hides nothing; and
//! the same surface stored as linear view depth, standard Z and reversed Z (finite and infinite
//! far planes) gives the same picture.

use engine::kernels::splat::bin::{Bins, TileBinning};
use engine::kernels::splat::host_depth::{DepthConvention, HostDepthPlane};
use engine::kernels::splat::rasterize::{RasterFormat, RasterInputs, RasterOutputs, Rasterize};
use engine::kernels::splat::rasterize_cpu::{rasterize_occluded_cpu, RasterSetup};
use texavatars_tests::splat::{draw_colors, radii, raster_paths};
use texavatars_tests::{assert_rel_l2, f32s, gpu, record_and_read, upload, Gpu, Rng};

const W: u32 = 61;
const H: u32 = 47;
const BACKGROUND: [f32; 3] = [0.2, 0.4, 0.9];
/// Gaussian depths avoid a band around the host surfaces, so float32 decoding cannot flip a test.
const PLANE_Z: f32 = 2.5;
const BOX_Z: f32 = 1.25;

texavatars_tests::splat_scene!();

fn random_splats(n: usize) -> Scene {
    let mut rng = Rng::new(0x0CC1);
    let mut s = Scene::with_colors_for(n);
    for i in 0..n {
        s.means2d.extend([rng.unit() * W as f32, rng.unit() * H as f32]);
        let (sx, sy) = (0.8 + 3.0 * rng.unit(), 0.8 + 3.0 * rng.unit());
        let (a, c) = (sx * sx + 0.3, sy * sy + 0.3);
        s.conics.extend([1.0 / a, 0.0, 1.0 / c]);
        s.radii.extend(radii(a, c));
        draw_colors(&mut s.colors, i, &mut rng);
        s.opacities.push(0.2 + 0.7 * rng.unit());
        let mut z = 0.5 + 4.5 * rng.unit();
        for surface in [PLANE_Z, BOX_Z] {
            if (z - surface).abs() < 0.05 {
                z += 0.1;
            }
        }
        s.depths.push(z);
    }
    s
}

/// View depth per pixel: the plane over the left half, the box (in front) over a rectangle
/// that straddles it, nothing (+∞) elsewhere.
fn host_surface() -> Vec<f64> {
    (0..H)
        .flat_map(|y| {
            (0..W).map(move |x| {
                if (20..44).contains(&x) && (10..30).contains(&y) {
                    f64::from(BOX_Z)
                } else if x < W / 2 {
                    f64::from(PLANE_Z)
                } else {
                    f64::INFINITY
                }
            })
        })
        .collect()
}

struct Frame {
    image: Vec<f32>,
    alpha: Vec<f32>,
    depth: Vec<f32>,
}

fn paths(gpu: &Gpu) -> Vec<Rasterize> {
    raster_paths(gpu)
        .into_iter()
        .map(|(rows, loads)| {
            Rasterize::with_loads(gpu, RasterFormat::RGB_DEPTH, rows, loads).unwrap().with_occlusion(gpu).unwrap()
        })
        .collect()
}

/// Renders `s` with `k`, behind `host` (values in `convention`) when given.
fn render(gpu: &Gpu, k: &Rasterize, s: &Scene, host: Option<(&[f32], DepthConvention)>) -> Frame {
    let n = s.n();
    let up = |v: &[f32], name: &str| upload(gpu, v, name);
    let binning = TileBinning::new(gpu).unwrap();
    let projection = s.projection(gpu);
    let bins = Bins::new(gpu, &binning, n, 1 << 16, W, H).unwrap();
    let out = RasterOutputs::new(gpu, RasterFormat::RGB_DEPTH, W, H).unwrap();
    let (colors, opacities, bg) = (up(&s.colors, "colors"), up(&s.opacities, "opacities"), up(&BACKGROUND, "bg"));
    let inputs = RasterInputs { projection: &projection, colors: &colors, opacities: &opacities, background: &bg, n };
    let host_buffer = host.map(|(values, _)| up(values, "host depth"));
    let [image, alpha, depth] = record_and_read(gpu, [&out.image, &out.alpha, &out.depth], |rec| {
        binning.record(rec, &projection, &opacities, n, &bins);
        match (&host_buffer, host) {
            (Some(depth), Some((_, convention))) => {
                k.record_behind(rec, &bins, &inputs, &out, Some(&HostDepthPlane { depth, convention }))
            }
            _ => k.record(rec, &bins, &inputs, &out),
        }
    });
    Frame { image, alpha, depth }
}

fn setup() -> RasterSetup {
    RasterSetup { width: W, height: H, channels: 3, background: BACKGROUND.map(f64::from).to_vec(), depth: true }
}

#[test]
fn occluded_render_matches_the_cpu_reference_on_every_path() {
    let gpu = gpu();
    let s = random_splats(400);
    let surface = host_surface();
    let cpu = rasterize_occluded_cpu(&s.to_cpu(), &setup(), &surface);
    let unoccluded = rasterize_occluded_cpu(&s.to_cpu(), &setup(), &vec![f64::INFINITY; surface.len()]);
    // The surfaces hide a real part of the scene, in both of them.
    let hidden =
        |range: std::ops::Range<usize>| range.filter(|&p| (cpu.alpha[p] - unoccluded.alpha[p]).abs() > 0.05).count();
    let box_pixel = (20 * W + 30) as usize;
    assert!(hidden(0..surface.len()) > 300, "the surfaces hide too little to test");
    assert!(cpu.alpha[box_pixel] < unoccluded.alpha[box_pixel], "the box hides nothing at its centre");
    for k in paths(&gpu) {
        let label = k.describe();
        let got = render(&gpu, &k, &s, Some((&f32s(&surface), DepthConvention::LinearViewDepth)));
        assert_rel_l2(&format!("{label}: image"), &got.image, &f32s(&cpu.image), 1e-5);
        assert_rel_l2(&format!("{label}: alpha"), &got.alpha, &f32s(&cpu.alpha), 1e-5);
        assert_rel_l2(&format!("{label}: depth"), &got.depth, &f32s(&cpu.depth), 1e-5);
        // No pixel's accumulated depth passes its host surface: nothing behind contributes.
        for (p, (&d, &a)) in got.depth.iter().zip(&got.alpha).enumerate() {
            if a > 0.0 {
                assert!(
                    d / a <= surface[p] as f32 * (1.0 + 1e-5),
                    "{label}: pixel {p} shows depth {} behind {}",
                    d / a,
                    surface[p]
                );
            }
        }
    }
}

#[test]
fn surfaces_in_front_hide_everything_and_behind_change_nothing() {
    let gpu = gpu();
    let s = random_splats(300);
    let pixels = (W * H) as usize;
    for k in paths(&gpu) {
        let label = k.describe();
        let plain = render(&gpu, &k, &s, None);
        let front = render(&gpu, &k, &s, Some((&vec![0.1; pixels], DepthConvention::LinearViewDepth)));
        assert!(front.alpha.iter().all(|&a| a == 0.0), "{label}: a surface in front of everything hid nothing");
        let bg: Vec<f32> = BACKGROUND.iter().flat_map(|&c| std::iter::repeat_n(c, pixels)).collect();
        assert_eq!(front.image[..3 * pixels], bg[..], "{label}: behind a near surface the image is the background");
        for values in [vec![100.0; pixels], vec![f32::NAN; pixels], vec![f32::INFINITY; pixels]] {
            let behind = render(&gpu, &k, &s, Some((&values, DepthConvention::LinearViewDepth)));
            let bits = |v: &[f32]| v[..pixels].iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&behind.alpha), bits(&plain.alpha), "{label}: host at {}: alpha changed", values[0]);
            assert_eq!(
                behind.image[..3 * pixels].iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                plain.image[..3 * pixels].iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                "{label}: host at {}: image changed",
                values[0]
            );
            assert_eq!(bits(&behind.depth), bits(&plain.depth), "{label}: host at {}: depth changed", values[0]);
        }
    }
}

#[test]
fn every_depth_convention_gives_the_same_picture() {
    let gpu = gpu();
    let s = random_splats(300);
    let surface = host_surface();
    let k = paths(&gpu).pop().unwrap();
    let linear = render(&gpu, &k, &s, Some((&f32s(&surface), DepthConvention::LinearViewDepth)));
    let conventions = [
        DepthConvention::Perspective { near: 0.1, far: 50.0, reversed: false },
        DepthConvention::Perspective { near: 0.1, far: 50.0, reversed: true },
        DepthConvention::Perspective { near: 0.05, far: f32::INFINITY, reversed: true },
        DepthConvention::Perspective { near: 0.05, far: f32::INFINITY, reversed: false },
    ];
    for convention in conventions {
        // Where nothing is, a host stores its far plane (a finite one: past every Gaussian too).
        let far = match convention {
            DepthConvention::Perspective { far, .. } if far.is_finite() => f64::from(far),
            _ => 1e30,
        };
        let values: Vec<f32> = surface.iter().map(|&z| convention.encode(z.min(far)) as f32).collect();
        for (&z, &d) in surface.iter().zip(&values).step_by(97) {
            let back = convention.view_depth(f64::from(d));
            assert!(z.is_infinite() || (back - z).abs() < 1e-4 * z, "{convention:?}: {z} → {d} → {back}");
        }
        let got = render(&gpu, &k, &s, Some((&values, convention)));
        assert_eq!(got.image, linear.image, "{convention:?}: image differs from the linear depth's");
        assert_eq!(got.alpha, linear.alpha, "{convention:?}: alpha differs from the linear depth's");
    }
}

#[test]
fn bad_conventions_are_refused_with_the_reason() {
    for (c, needle) in [
        (DepthConvention::Perspective { near: 0.0, far: 10.0, reversed: false }, "near"),
        (DepthConvention::Perspective { near: f32::NAN, far: 10.0, reversed: true }, "near"),
        (DepthConvention::Perspective { near: 1.0, far: 0.5, reversed: false }, "far"),
        (DepthConvention::Perspective { near: 1.0, far: f32::NAN, reversed: false }, "far"),
    ] {
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains(needle), "{c:?}: {e}");
    }
    assert!(DepthConvention::LinearViewDepth.check().is_ok());
}
