//! Tile binning and rasterization, forward and adjoint, from 2D inputs: the shared reference
//! vectors (gsplat conventions), the float64 CPU reference (checked by central finite
//! differences), the depth plane, sizes that are not multiples of 16, zero and all-culled
//! scenes, one Gaussian over every tile, non-finite inputs, capacity overflow and growth, more
//! than 2^24 intersections, the opacity-aware tile rule (it drops only tiles where no pixel can
//! see the Gaussian) and the adjoint's run-to-run determinism.

use engine::kernels::splat::bin::{rectangle_tiles_f32, tiles_touched_f32, touched_tiles_f32, Bins, TileBinning};
use engine::kernels::splat::rasterize::{
    RasterFormat, RasterGrads, RasterInputs, RasterOutputs, RasterPartials, RasterUpstream, Rasterize, FETCH_ROWS,
};
use engine::kernels::splat::rasterize_cpu::{rasterize_backward_cpu, rasterize_cpu, RasterSetup, Splats2d};
use engine::kernels::splat::TILE_SIZE;
use engine::{Buffer, LoadPath};
use texavatars_tests::splat::{draw_colors, radii, raster_paths};
use texavatars_tests::{
    alloc, assert_close, assert_derivative, assert_rel_l2, decode, f32s as to_f32, f64s as up64, gpu, upload, Gpu,
    Reference, Rng,
};

texavatars_tests::splat_scene!();

fn tiles_touched(scene: &Scene, width: u32, height: u32) -> Vec<u32> {
    tiles_touched_f32(&scene.footprints(), width, height)
}

struct Upstream {
    image: Vec<f32>,
    alpha: Vec<f32>,
    depth: Vec<f32>,
}

struct Rendered {
    image: Vec<f32>,
    alpha: Vec<f32>,
    depth: Vec<f32>,
    total: u32,
    d_means2d: Vec<f32>,
    d_conics: Vec<f32>,
    d_colors: Vec<f32>,
    d_opacities: Vec<f32>,
    d_depths: Vec<f32>,
}

/// The names of [`Rendered::planes`].
const PLANES: [&str; 8] = ["image", "alpha", "depth", "d_means2d", "d_conics", "d_colors", "d_opacities", "d_depths"];

impl Rendered {
    /// Every output: the forward's planes, then the gradients.
    fn planes(&self) -> [&[f32]; 8] {
        let Self { image, alpha, depth, total: _, d_means2d, d_conics, d_colors, d_opacities, d_depths } = self;
        [image, alpha, depth, d_means2d, d_conics, d_colors, d_opacities, d_depths]
    }

    /// The gradients, one after the other.
    fn gradients(&self) -> impl Iterator<Item = &f32> {
        self.planes().into_iter().skip(3).flatten()
    }
}

struct Kernels {
    binning: TileBinning,
    rasterize: Rasterize,
}

fn buffer<T: bytemuck::Pod + Default>(gpu: &Gpu, data: &[T], name: &str) -> Buffer<T> {
    let padded = if data.is_empty() { vec![T::default()] } else { data.to_vec() };
    upload(gpu, &padded, name)
}

#[allow(clippy::too_many_arguments)]
fn render(
    gpu: &Gpu,
    k: &Kernels,
    scene: &Scene,
    width: u32,
    height: u32,
    background: &[f32],
    capacity: usize,
    up: &Upstream,
) -> Rendered {
    let n = scene.n();
    let ch = k.rasterize.format().channels;
    let depth = k.rasterize.format().depth;
    let projection = scene.projection(gpu);
    let bins = Bins::new(gpu, &k.binning, n, capacity, width, height).unwrap();
    let partials = RasterPartials::new(gpu, k.rasterize.format(), capacity).unwrap();
    let out = RasterOutputs::new(gpu, k.rasterize.format(), width, height).unwrap();
    let (colors, opacities, bg) = (
        buffer(gpu, &scene.colors, "colors"),
        buffer(gpu, &scene.opacities, "opacities"),
        buffer(gpu, background, "background"),
    );
    let (d_image, d_alpha, d_depth) =
        (buffer(gpu, &up.image, "d_image"), buffer(gpu, &up.alpha, "d_alpha"), buffer(gpu, &up.depth, "d_depth"));
    let grad = |k: usize, name: &str| alloc::<f32>(gpu, (k * n).max(1), name);
    let (g_means2d, g_conics, g_colors, g_opacities, g_depths) =
        (grad(2, "g_means2d"), grad(3, "g_conics"), grad(ch, "g_colors"), grad(1, "g_opacities"), grad(1, "g_depths"));
    let inputs = RasterInputs { projection: &projection, colors: &colors, opacities: &opacities, background: &bg, n };
    let mut rec = gpu.recorder().unwrap();
    k.binning.record(&mut rec, &projection, &opacities, n, &bins);
    k.rasterize.record(&mut rec, &bins, &inputs, &out);
    let upstream = RasterUpstream { image: &d_image, alpha: &d_alpha, depth: depth.then_some(&d_depth) };
    let grads = RasterGrads {
        means2d: &g_means2d,
        conics: &g_conics,
        colors: &g_colors,
        opacities: &g_opacities,
        depths: depth.then_some(&g_depths),
    };
    k.rasterize.record_backward(&mut rec, &bins, &inputs, &out, &upstream, &grads, &partials);
    let reads = [&out.image, &out.alpha, &out.depth, &g_means2d, &g_conics, &g_colors, &g_opacities, &g_depths]
        .map(|b| rec.download(b).unwrap());
    let total = rec.download(&bins.intersections).unwrap();
    gpu.submit(rec).unwrap().wait().unwrap();
    let [image, alpha, depth_image, dm, dc, dcol, dop, dd] = reads.map(|r| r.read());
    let pixels = (width * height) as usize;
    Rendered {
        image: image[..ch * pixels].to_vec(),
        alpha: alpha[..pixels].to_vec(),
        depth: if depth { depth_image[..pixels].to_vec() } else { Vec::new() },
        total: total.read()[0],
        d_means2d: dm[..2 * n].to_vec(),
        d_conics: dc[..3 * n].to_vec(),
        d_colors: dcol[..ch * n].to_vec(),
        d_opacities: dop[..n].to_vec(),
        d_depths: if depth { dd[..n].to_vec() } else { Vec::new() },
    }
}

/// The kernels of [`raster_paths`]. The staged 16-row kernels are the fetch kernels' bitwise
/// twin, checked by `fetch_and_staged_rasterizers_agree_bit_for_bit` (GPU-assisted validation's
/// compile of them takes over 15 minutes, and these cases run under it).
fn kernels(gpu: &Gpu, format: RasterFormat) -> Vec<Kernels> {
    raster_paths(gpu)
        .into_iter()
        .map(|(rows, loads)| Kernels {
            binning: TileBinning::new(gpu).unwrap(),
            rasterize: Rasterize::with_loads(gpu, format, rows, loads).unwrap(),
        })
        .collect()
}

fn planar_from_rows(rows: &[f32], n: usize, k: usize) -> Vec<f32> {
    (0..k).flat_map(|c| (0..n).map(move |i| rows[i * k + c])).collect()
}

#[test]
fn rasterize_matches_the_reference_vectors() {
    let reference = Reference::open("rasterize");
    let f = |name: &str| reference.f32(name);
    let (width, height) = (72, 48);
    let n = f("opacities").len();
    let scene = Scene {
        means2d: f("means2d"),
        conics: f("conics"),
        colors: planar_from_rows(&f("colors"), n, 3),
        opacities: f("opacities"),
        depths: f("depths"),
        radii: decode(reference.tensors().tensor("radii").unwrap().data()),
    };
    let bg = f("background");
    let pixels = (width * height) as usize;
    let up = Upstream { image: planar_from_rows(&f("d_image"), pixels, 3), alpha: f("d_alpha"), depth: Vec::new() };
    let want_image = planar_from_rows(&f("image"), pixels, 3);
    // The CPU reference first: it is what the edge-size tests compare against.
    let setup = RasterSetup { width, height, channels: 3, background: up64(&bg), depth: false };
    let cpu = rasterize_cpu(&scene.to_cpu(), &setup);
    assert_close("CPU image", &to_f32(&cpu.image), &want_image, 1e-5, 1e-4);
    assert_close("CPU alpha", &to_f32(&cpu.alpha), &f("alpha"), 1e-5, 1e-4);
    let cpu_grad = rasterize_backward_cpu(&scene.to_cpu(), &setup, &up64(&up.image), &up64(&up.alpha), &[]);
    let flat2 = |v: &[[f64; 2]]| v.iter().flatten().map(|&x| x as f32).collect::<Vec<f32>>();
    let flat3 = |v: &[[f64; 3]]| v.iter().flatten().map(|&x| x as f32).collect::<Vec<f32>>();
    assert_close("CPU d_means2d", &flat2(&cpu_grad.means2d), &f("d_means2d"), 1e-4, 1e-3);
    assert_close("CPU d_conics", &flat3(&cpu_grad.conics), &f("d_conics"), 1e-4, 1e-3);
    assert_close("CPU d_colors", &to_f32(&cpu_grad.colors), &f("d_colors"), 1e-4, 1e-3);
    assert_close("CPU d_opacities", &to_f32(&cpu_grad.opacities), &f("d_opacities"), 1e-4, 1e-3);

    let gpu = gpu();
    for k in kernels(&gpu, RasterFormat::RGB) {
        let got = render(&gpu, &k, &scene, width, height, &bg, 1 << 14, &up);
        let what = |name: &str| format!("{name} ({})", k.rasterize.describe());
        assert_eq!(got.total, tiles_touched(&scene, width, height).iter().sum::<u32>(), "intersections");
        assert_close(&what("image"), &got.image, &want_image, 1e-5, 1e-4);
        assert_close(&what("alpha"), &got.alpha, &f("alpha"), 1e-5, 1e-4);
        assert_close(&what("d_means2d"), &got.d_means2d, &f("d_means2d"), 1e-4, 1e-3);
        assert_close(&what("d_conics"), &got.d_conics, &f("d_conics"), 1e-4, 1e-3);
        assert_close(&what("d_colors"), &planar_from_rows(&got.d_colors, 3, n), &f("d_colors"), 1e-4, 1e-3);
        assert_close(&what("d_opacities"), &got.d_opacities, &f("d_opacities"), 1e-4, 1e-3);
    }
}

/// `n` random 2D Gaussians over a `width × height` image (some partly off it), radii from
/// their covariances as the projection computes them.
fn random_scene(rng: &mut Rng, n: usize, width: u32, height: u32, max_sigma: f32) -> Scene {
    let mut s = Scene::with_colors_for(n);
    for i in 0..n {
        s.means2d.extend([(rng.unit() * 1.2 - 0.1) * width as f32, (rng.unit() * 1.2 - 0.1) * height as f32]);
        let (sx, sy) = (0.5 + rng.unit() * max_sigma, 0.5 + rng.unit() * max_sigma);
        let rho = (rng.unit() - 0.5) * 1.6;
        let (a, b, c) = (sx * sx + 0.3, rho * sx * sy, sy * sy + 0.3);
        let det = a * c - b * b;
        s.conics.extend([c / det, -b / det, a / det]);
        s.radii.extend(radii(a, c));
        draw_colors(&mut s.colors, i, rng);
        s.opacities.push(0.05 + 0.9 * rng.unit());
        s.depths.push(0.5 + 5.0 * rng.unit());
    }
    s
}

/// `random_scene` from `seed` and a `random_upstream` gradient for it; the generator goes on
/// with what a test draws next.
fn random_case(seed: u64, n: usize, width: u32, height: u32, max_sigma: f32) -> (Scene, Upstream, Rng) {
    let mut rng = Rng::new(seed);
    let scene = random_scene(&mut rng, n, width, height, max_sigma);
    let up = random_upstream(&mut rng, width, height);
    (scene, up, rng)
}

/// The binning and the device's default rasterizer for `format`.
fn default_kernels(gpu: &Gpu, format: RasterFormat) -> Kernels {
    Kernels { binning: TileBinning::new(gpu).unwrap(), rasterize: Rasterize::new(gpu, format).unwrap() }
}

fn random_upstream(rng: &mut Rng, width: u32, height: u32) -> Upstream {
    let pixels = (width * height) as usize;
    let mut v = |k: usize| (0..k * pixels).map(|_| rng.unit() * 2.0 - 1.0).collect::<Vec<f32>>();
    Upstream { image: v(3), alpha: v(1), depth: v(1) }
}

fn setup(width: u32, height: u32, depth: bool, background: &[f32]) -> RasterSetup {
    RasterSetup { width, height, channels: background.len(), background: up64(background), depth }
}

/// GPU against the CPU reference. The compositing cut-offs (α < 1/255, T ≤ 1e-4) may flip for
/// a pixel between float32 and float64, so the whole-tensor criterion of the reference README
/// applies, and the element-wise one to the forward.
fn check_against_cpu(got: &Rendered, scene: &Scene, setup: &RasterSetup, up: &Upstream, label: &str) {
    let cpu = rasterize_cpu(&scene.to_cpu(), setup);
    assert_rel_l2(&format!("{label}: image"), &got.image, &to_f32(&cpu.image), 1e-4);
    assert_rel_l2(&format!("{label}: alpha"), &got.alpha, &to_f32(&cpu.alpha), 1e-4);
    if setup.depth {
        assert_rel_l2(&format!("{label}: depth"), &got.depth, &to_f32(&cpu.depth), 1e-4);
    }
    let grad = rasterize_backward_cpu(&scene.to_cpu(), setup, &up64(&up.image), &up64(&up.alpha), &up64(&up.depth));
    let n = scene.n();
    let flat = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
    assert_rel_l2(
        &format!("{label}: d_means2d"),
        &got.d_means2d,
        &flat(grad.means2d.iter().flatten().copied().collect()),
        1e-3,
    );
    assert_rel_l2(
        &format!("{label}: d_conics"),
        &got.d_conics,
        &flat(grad.conics.iter().flatten().copied().collect()),
        1e-3,
    );
    assert_rel_l2(
        &format!("{label}: d_colors"),
        &planar_from_rows(&got.d_colors, setup.channels, n),
        &to_f32(&grad.colors),
        1e-3,
    );
    assert_rel_l2(&format!("{label}: d_opacities"), &got.d_opacities, &to_f32(&grad.opacities), 1e-3);
    if setup.depth {
        assert_rel_l2(&format!("{label}: d_depths"), &got.d_depths, &to_f32(&grad.depths), 1e-3);
    }
}

#[test]
fn cpu_adjoint_matches_central_differences() {
    let (width, height) = (37u32, 21u32);
    let (scene, up, _) = random_case(5, 12, width, height, 4.0);
    let setup = setup(width, height, true, &[0.2, 0.5, 0.9]);
    let base = scene.to_cpu();
    let objective = |s: &Splats2d| {
        let r = rasterize_cpu(s, &setup);
        let dot = |a: &[f64], b: &[f32]| a.iter().zip(b).map(|(x, &y)| x * f64::from(y)).sum::<f64>();
        dot(&r.image, &up.image) + dot(&r.alpha, &up.alpha) + dot(&r.depth, &up.depth)
    };
    let grad = rasterize_backward_cpu(&base, &setup, &up64(&up.image), &up64(&up.alpha), &up64(&up.depth));
    let h = 1e-6;
    let check = |what: &str, analytic: f64, perturb: &dyn Fn(&mut Splats2d, f64)| {
        let (mut plus, mut minus) = (base.clone(), base.clone());
        perturb(&mut plus, h);
        perturb(&mut minus, -h);
        let fd = (objective(&plus) - objective(&minus)) / (2.0 * h);
        assert_derivative(what, analytic, fd, 1e-5);
    };
    for g in 0..scene.n() {
        for k in 0..2 {
            check(&format!("d_means2d[{g}][{k}]"), grad.means2d[g][k], &|s, d| s.means2d[g][k] += d);
        }
        for k in 0..3 {
            check(&format!("d_conics[{g}][{k}]"), grad.conics[g][k], &|s, d| s.conics[g][k] += d);
            check(&format!("d_colors[{g}][{k}]"), grad.colors[3 * g + k], &|s, d| s.colors[3 * g + k] += d);
        }
        check(&format!("d_opacities[{g}]"), grad.opacities[g], &|s, d| s.opacities[g] += d);
        check(&format!("d_depths[{g}]"), grad.depths[g], &|s, d| s.depths[g] += d);
    }
}

#[test]
fn gpu_matches_cpu_at_edge_sizes_with_and_without_depth() {
    let gpu = gpu();
    for format in [RasterFormat::RGB, RasterFormat::RGB_DEPTH] {
        for k in kernels(&gpu, format) {
            for (seed, n, width, height) in [
                (1u64, 1usize, 1u32, 1u32),
                (2, 0, 20, 20),
                (3, 1, 16, 16),
                (4, 40, 17, 33),
                (5, 300, 61, 37),
                (6, 700, 100, 64),
            ] {
                let (scene, up, _) = random_case(seed, n, width, height, 6.0);
                let bg = [0.3, 0.6, 0.1];
                let got = render(&gpu, &k, &scene, width, height, &bg, 1 << 16, &up);
                let label = format!("{width}×{height}, N = {n}, {format:?}, {}", k.rasterize.describe());
                assert_eq!(
                    got.total,
                    tiles_touched(&scene, width, height).iter().sum::<u32>(),
                    "{label}: intersections"
                );
                if n == 0 {
                    let want: Vec<f32> =
                        (0..3).flat_map(|c| std::iter::repeat_n(bg[c], (width * height) as usize)).collect();
                    assert_eq!(got.image, want, "{label}: an empty scene is the background");
                    assert!(got.alpha.iter().all(|&a| a == 0.0), "{label}: empty alpha");
                    continue;
                }
                check_against_cpu(&got, &scene, &setup(width, height, format.depth, &bg), &up, &label);
            }
        }
    }
}

#[test]
fn all_culled_is_the_background_with_zero_gradients() {
    let gpu = gpu();
    let (width, height) = (40u32, 24u32);
    let (mut scene, up, _) = random_case(8, 50, width, height, 3.0);
    scene.radii.iter_mut().for_each(|r| *r = 0);
    for k in kernels(&gpu, RasterFormat::RGB_DEPTH) {
        let got = render(&gpu, &k, &scene, width, height, &[1.0, 0.5, 0.25], 1024, &up);
        assert_eq!(got.total, 0);
        assert!(
            got.image
                .chunks((width * height) as usize)
                .zip([1.0, 0.5, 0.25])
                .all(|(plane, bg)| plane.iter().all(|&v| v == bg)),
            "background"
        );
        assert!(got.alpha.iter().chain(&got.depth).all(|&v| v == 0.0), "alpha and depth are zero");
        assert!(got.gradients().all(|&g| g == 0.0), "gradients are zero");
    }
}

#[test]
fn one_gaussian_covering_every_tile() {
    let gpu = gpu();
    let (width, height) = (100u32, 70u32);
    let (a, c) = (60.0f32 * 60.0 + 0.3, 45.0f32 * 45.0 + 0.3);
    let scene = Scene {
        means2d: vec![50.0, 35.0],
        conics: vec![1.0 / a, 0.0, 1.0 / c],
        colors: vec![0.9, 0.2, 0.4],
        opacities: vec![0.8],
        depths: vec![2.0],
        radii: vec![(3.33 * a.sqrt()).ceil() as i32, (3.33 * c.sqrt()).ceil() as i32],
    };
    let mut rng = Rng::new(3);
    let up = random_upstream(&mut rng, width, height);
    for k in kernels(&gpu, RasterFormat::RGB_DEPTH) {
        let got = render(&gpu, &k, &scene, width, height, &[0.0, 0.0, 1.0], 64, &up);
        assert_eq!(got.total, 7 * 5, "every tile of a 7×5 grid");
        assert!(got.alpha.iter().all(|&a| a > 0.0), "every pixel is covered");
        check_against_cpu(&got, &scene, &setup(width, height, true, &[0.0, 0.0, 1.0]), &up, "one Gaussian");
    }
}

#[test]
fn non_finite_inputs_never_reach_the_image_or_the_gradients() {
    let gpu = gpu();
    let (width, height) = (48u32, 32u32);
    let (mut dirty, up, _) = random_case(21, 30, width, height, 4.0);
    let n = dirty.n();
    // Put the poisoned Gaussians in the middle of the image, in front of everything else.
    let poisoned = [0usize, 1, 2, 3, 4, 5];
    for &g in &poisoned {
        dirty.means2d[2 * g] = 24.0;
        dirty.means2d[2 * g + 1] = 16.0;
        dirty.depths[g] = 0.1;
    }
    dirty.colors[0] = f32::NAN; // red of Gaussian 0 (planar [3][N])
    dirty.colors[2 * n + 1] = f32::INFINITY;
    dirty.opacities[2] = f32::NAN;
    dirty.means2d[2 * 3] = f32::NAN;
    dirty.conics[3 * 4 + 1] = f32::NEG_INFINITY;
    dirty.depths[5] = f32::NAN;
    // The reference: the same scene without the poisoned Gaussians (culled).
    let mut culled = dirty.clone();
    for &g in &poisoned {
        culled.radii[2 * g] = 0;
        culled.radii[2 * g + 1] = 0;
    }
    for format in [RasterFormat::RGB, RasterFormat::RGB_DEPTH] {
        for k in kernels(&gpu, format) {
            let scene = dirty.clone();
            let got = render(&gpu, &k, &scene, width, height, &[0.5, 0.5, 0.5], 1 << 12, &up);
            let label = format!("{format:?}, {}", k.rasterize.describe());
            let all = got.planes().into_iter().flatten();
            assert!(all.into_iter().all(|v| v.is_finite()), "{label}: a non-finite value escaped");
            for &g in &poisoned {
                let grads = [
                    got.d_means2d[2 * g],
                    got.d_means2d[2 * g + 1],
                    got.d_opacities[g],
                    got.d_conics[3 * g],
                    got.d_colors[g],
                ];
                assert!(grads.iter().all(|&v| v == 0.0), "{label}: poisoned Gaussian {g} received gradient {grads:?}");
            }
            let want = render(&gpu, &k, &culled, width, height, &[0.5, 0.5, 0.5], 1 << 12, &up);
            assert_eq!(got.image, want.image, "{label}: image equals the render without the poisoned Gaussians");
            assert_eq!(got.alpha, want.alpha, "{label}: alpha");
        }
    }
}

#[test]
fn overflow_is_reported_and_growing_the_capacity_recovers() {
    let gpu = gpu();
    let (width, height) = (64u32, 48u32);
    let (scene, up, _) = random_case(77, 200, width, height, 8.0);
    let k = default_kernels(&gpu, RasterFormat::RGB);
    let total = tiles_touched(&scene, width, height).iter().sum::<u32>();
    assert!(total > 300, "the scene should have many intersections, has {total}");
    let small = render(&gpu, &k, &scene, width, height, &[1.0; 3], 100, &up);
    assert_eq!(small.total, total, "the total is reported even when it does not fit");
    let bins = Bins::new(&gpu, &k.binning, scene.n(), 100, width, height).unwrap();
    assert!(bins.overflowed(small.total));
    assert!(small.image.iter().chain(&small.d_means2d).all(|v| v.is_finite()));
    let full = render(&gpu, &k, &scene, width, height, &[1.0; 3], total as usize, &up);
    assert_eq!(full.total, total);
    assert_ne!(small.image, full.image, "dropping intersections changes the image");
    check_against_cpu(&full, &scene, &setup(width, height, false, &[1.0; 3]), &up, "grown capacity");
}

#[test]
fn more_than_two_to_the_24_intersections() {
    let gpu = gpu();
    let (width, height) = (512u32, 512u32);
    let tiles = (width / TILE_SIZE) * (height / TILE_SIZE);
    let n = (1usize << 24) / tiles as usize + 16;
    let mut rng = Rng::new(2024);
    let mut scene = random_scene(&mut rng, n, width, height, 1.0);
    // Wide Gaussians over the whole image: every one touches every tile. Opaque enough that a
    // pixel saturates after a few dozen, so the test spends its time binning and sorting.
    for g in 0..n {
        let (sx, sy) = (300.0 + 100.0 * rng.unit(), 300.0 + 100.0 * rng.unit());
        let (a, c) = (sx * sx + 0.3, sy * sy + 0.3);
        scene.means2d[2 * g] = 256.0 + (rng.unit() - 0.5) * 50.0;
        scene.means2d[2 * g + 1] = 256.0 + (rng.unit() - 0.5) * 50.0;
        scene.conics[3 * g..3 * g + 3].copy_from_slice(&[1.0 / a, 0.0, 1.0 / c]);
        scene.radii[2 * g] = (3.33 * a.sqrt()).ceil() as i32;
        scene.radii[2 * g + 1] = (3.33 * c.sqrt()).ceil() as i32;
        scene.opacities[g] = 0.2 + 0.4 * rng.unit();
    }
    let up = random_upstream(&mut rng, width, height);
    let expected = (n * tiles as usize) as u32;
    assert!(expected > 1 << 24);
    let k = default_kernels(&gpu, RasterFormat::RGB);
    let got = render(&gpu, &k, &scene, width, height, &[0.0; 3], expected as usize, &up);
    assert_eq!(got.total, expected);
    check_against_cpu(&got, &scene, &setup(width, height, false, &[0.0; 3]), &up, "2^24+ intersections");
}

#[test]
fn four_channels_with_and_without_depth_match_the_cpu() {
    let gpu = gpu();
    let (width, height) = (45u32, 29u32);
    let mut rng = Rng::new(444);
    let mut scene = random_scene(&mut rng, 120, width, height, 5.0);
    scene.colors = (0..4 * scene.n()).map(|_| rng.unit()).collect();
    let mut up = random_upstream(&mut rng, width, height);
    up.image.extend((0..(width * height) as usize).map(|_| rng.unit() * 2.0 - 1.0));
    let bg = [0.1, 0.2, 0.3, 0.4];
    for depth in [false, true] {
        let format = RasterFormat { channels: 4, depth };
        assert!(format.is_built());
        for k in kernels(&gpu, format) {
            let got = render(&gpu, &k, &scene, width, height, &bg, 1 << 14, &up);
            check_against_cpu(&got, &scene, &setup(width, height, depth, &bg), &up, &format!("{format:?}"));
        }
    }
    assert!(!RasterFormat { channels: 5, depth: false }.is_built());
}

/// The 3.33σ rectangle's tiles `[lo, hi)` per axis, as the binning computes them.
fn rectangle_tiles(scene: &Scene, g: usize, width: u32, height: u32) -> ([u32; 2], [u32; 2]) {
    let (tiles_x, tiles_y) = (width.div_ceil(TILE_SIZE), height.div_ceil(TILE_SIZE));
    let t = TILE_SIZE as f32;
    let span = |m: f32, r: i32, n: u32| {
        let clamp = |v: f32| v.clamp(0.0, n as f32) as u32;
        (clamp(((m - r as f32) / t).floor()), clamp(((m + r as f32) / t).ceil()))
    };
    let x = span(scene.means2d[2 * g], scene.radii[2 * g], tiles_x);
    let y = span(scene.means2d[2 * g + 1], scene.radii[2 * g + 1], tiles_y);
    ([x.0, y.0], [x.1, y.1])
}

#[test]
fn opacity_aware_binning_drops_only_tiles_no_pixel_can_see() {
    let mut rng = Rng::new(606);
    for (n, width, height, max_sigma) in [(400usize, 97u32, 61u32, 12.0f32), (300, 256, 256, 30.0), (50, 40, 40, 80.0)]
    {
        let mut scene = random_scene(&mut rng, n, width, height, max_sigma);
        // Faint, near-threshold and strongly elongated Gaussians too.
        scene.opacities[0] = 0.003;
        scene.opacities[1] = 1.0 / 255.0;
        scene.opacities[2] = 0.0045;
        for g in 3..n / 4 {
            let (sx, sy, rho) = (0.5 + rng.unit() * max_sigma, 0.5 + rng.unit() * 2.0, 0.97f32);
            let (a, b, c) = (sx * sx + 0.3, rho * sx * sy, sy * sy + 0.3);
            let det = a * c - b * b;
            scene.conics[3 * g..3 * g + 3].copy_from_slice(&[c / det, -b / det, a / det]);
            scene.radii[2 * g] = (3.33 * a.sqrt()).ceil() as i32;
            scene.radii[2 * g + 1] = (3.33 * c.sqrt()).ceil() as i32;
        }
        let footprints = scene.footprints();
        let rectangles: u32 = rectangle_tiles_f32(&scene.means2d, &scene.radii, width, height).iter().sum();
        let (mut kept, mut dropped) = (0usize, 0usize);
        let tiles_x = width.div_ceil(TILE_SIZE);
        for g in 0..n {
            let touched = touched_tiles_f32(&footprints, g, width, height);
            kept += touched.len();
            let (lo, hi) = rectangle_tiles(&scene, g, width, height);
            let (m, q, o) = (
                [f64::from(scene.means2d[2 * g]), f64::from(scene.means2d[2 * g + 1])],
                [0, 1, 2].map(|k| f64::from(scene.conics[3 * g + k])),
                f64::from(scene.opacities[g]),
            );
            for ty in lo[1]..hi[1] {
                for tx in lo[0]..hi[0] {
                    if touched.contains(&(ty * tiles_x + tx)) {
                        continue;
                    }
                    dropped += 1;
                    for y in ty * TILE_SIZE..((ty + 1) * TILE_SIZE).min(height) {
                        for x in tx * TILE_SIZE..((tx + 1) * TILE_SIZE).min(width) {
                            let (dx, dy) = (m[0] - (f64::from(x) + 0.5), m[1] - (f64::from(y) + 0.5));
                            let sigma = 0.5 * (q[0] * dx * dx + q[2] * dy * dy) + q[1] * dx * dy;
                            let alpha = (o * (-sigma).exp()).min(0.99);
                            // Dropped means invisible with margin to spare for float32 rounding.
                            assert!(
                                sigma < 0.0 || alpha < (1.0 / 255.0) * (1.0 - 1e-4),
                                "Gaussian {g} dropped from tile ({tx}, {ty}) but pixel ({x}, {y}) sees α = {alpha}"
                            );
                        }
                    }
                }
            }
        }
        assert_eq!(kept + dropped, rectangles as usize, "every kept tile lies in its rectangle");
        assert!(touched_tiles_f32(&footprints, 0, width, height).is_empty(), "opacity 0.003 < 1/255 touches nothing");
        assert!(dropped > rectangles as usize / 10, "the rule drops {dropped} of {rectangles} rectangle tiles");
        eprintln!("{n} Gaussians at {width}×{height}: {kept} of {rectangles} rectangle tiles kept");
        // The GPU counts the same tiles and renders what the CPU reference renders.
        let gpu = gpu();
        let up = random_upstream(&mut rng, width, height);
        for k in kernels(&gpu, RasterFormat::RGB) {
            let got = render(&gpu, &k, &scene, width, height, &[0.2; 3], 1 << 16, &up);
            assert_eq!(got.total as usize, kept, "GPU and host mirror of the tile rule agree");
            let label = format!("opacity-aware binning, {}", k.rasterize.describe());
            check_against_cpu(&got, &scene, &setup(width, height, false, &[0.2; 3]), &up, &label);
        }
    }
}

#[test]
fn the_adjoint_gives_the_same_bytes_run_to_run() {
    let gpu = gpu();
    let (width, height) = (96u32, 80u32);
    // Many overlapping Gaussians: every tile sums hundreds of contributions per Gaussian.
    let (scene, up, _) = random_case(4242, 2000, width, height, 20.0);
    for (format, k) in [RasterFormat::RGB, RasterFormat::RGB_DEPTH]
        .into_iter()
        .flat_map(|f| kernels(&gpu, f).into_iter().map(move |k| (f, k)))
    {
        let runs: Vec<Rendered> =
            (0..3).map(|_| render(&gpu, &k, &scene, width, height, &[0.5; 3], 1 << 17, &up)).collect();
        let bits = |r: &Rendered| -> Vec<u32> {
            [&r.d_means2d, &r.d_conics, &r.d_colors, &r.d_opacities, &r.d_depths, &r.image]
                .iter()
                .flat_map(|v| v.iter().map(|x| x.to_bits()))
                .collect()
        };
        assert!(
            runs[0].d_means2d.iter().any(|&v| v != 0.0),
            "{format:?}, {}: no gradient at all",
            k.rasterize.describe()
        );
        assert!(runs.iter().all(|r| bits(r) == bits(&runs[0])), "{format:?}, {}: runs differ", k.rasterize.describe());
    }
}

#[test]
fn fetch_and_staged_rasterizers_agree_bit_for_bit() {
    let gpu = gpu();
    if gpu.caps().load_path() != LoadPath::Fetch {
        eprintln!("this device stages its loads; the fetch rasterizer is not used here");
        return;
    }
    let (width, height) = (97u32, 83u32);
    // Deep tile lists (more than one staging batch and adjoint chunk), odd image edges, and a
    // few non-finite Gaussians the pack must turn transparent like the staging does.
    let (mut scene, mut up, mut rng) = random_case(977, 3000, width, height, 14.0);
    scene.conics[3 * 17] = f32::NAN;
    scene.opacities[91] = f32::INFINITY;
    scene.means2d[2 * 400 + 1] = f32::NEG_INFINITY;
    up.image.extend((0..(width * height) as usize).map(|_| rng.unit() * 2.0 - 1.0));
    for format in [
        RasterFormat::RGB,
        RasterFormat::RGB_DEPTH,
        RasterFormat { channels: 4, depth: false },
        RasterFormat { channels: 4, depth: true },
    ] {
        let mut scene = scene.clone();
        if format.channels == 4 {
            scene.colors = (0..4 * scene.n()).map(|_| rng.unit()).collect();
        }
        scene.colors[1234] = f32::NAN;
        let render_with = |loads| {
            let k = Kernels {
                binning: TileBinning::new(&gpu).unwrap(),
                rasterize: Rasterize::with_loads(&gpu, format, FETCH_ROWS, loads).unwrap(),
            };
            assert_eq!(k.rasterize.loads(), loads);
            render(&gpu, &k, &scene, width, height, &[0.25, 0.5, 0.75, 1.0][..format.channels], 1 << 18, &up)
        };
        let (staged, fetch) = (render_with(LoadPath::Staged), render_with(LoadPath::Fetch));
        assert!(staged.d_conics.iter().any(|&v| v != 0.0), "{format:?}: no gradient at all");
        for (name, (a, b)) in PLANES.into_iter().zip(staged.planes().into_iter().zip(fetch.planes())) {
            let differ = a.iter().zip(b).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
            assert_eq!(a.len(), b.len(), "{format:?} {name}: lengths differ");
            assert_eq!(
                differ,
                0,
                "{format:?} {name}: {differ} of {} values differ between staged and fetch loads",
                a.len()
            );
        }
    }
}
