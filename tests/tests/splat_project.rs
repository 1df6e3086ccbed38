//! EWA projection forward and adjoint: the shared reference vectors (gsplat's PyTorch
//! functions), the float64 CPU reference (itself checked by central finite differences),
//! culling of Gaussians behind the camera, straddling the near plane, off the image or with
//! non-finite inputs, and edge sizes up to more than 65,535 workgroups; in both modes, classic
//! and antialiased (gsplat's opacity compensation, with its own reference vectors), the latter
//! also at Mip-Splatting's dilation `EPS_2D_MIP`.

use engine::kernels::splat::bin::rectangle_tiles_f32;
use engine::kernels::splat::project::{Geometry, Project, ProjectMode, Projection, ProjectionGrad};
use engine::kernels::splat::project_cpu::{
    project_backward_cpu, project_backward_cpu_eps, project_cpu, project_cpu_eps, ProjectedGrad,
};
use engine::kernels::splat::{ProjectCamera, EPS_2D, EPS_2D_MIP};
use texavatars_tests::{
    alloc, assert_close, assert_derivative, central_difference, decode, gpu, upload, Gpu, Reference, Rng,
};

struct GpuProjection {
    means2d: Vec<f32>,
    conics: Vec<f32>,
    depths: Vec<f32>,
    radii: Vec<i32>,
    /// Empty in the classic mode.
    compensations: Vec<f32>,
    tiles_touched: Vec<u32>,
    d_means: Vec<f32>,
    d_cov: Vec<f32>,
}

/// Upstream gradients, interleaved: means2d `[N][2]`, conics `[N][3]`, depths and (antialiased
/// mode only) compensations `[N]`.
#[derive(Clone, Copy)]
struct Upstream<'a> {
    means2d: &'a [f32],
    conics: &'a [f32],
    depths: &'a [f32],
    compensations: Option<&'a [f32]>,
}

impl<'a> Upstream<'a> {
    /// The ones a kernel of `mode` takes: `compensations` only where it has them.
    fn of(mode: ProjectMode, (means2d, conics, depths, compensations): &'a Grads) -> Self {
        let compensations = (mode == ProjectMode::Antialiased).then_some(compensations.as_slice());
        Self { means2d, conics, depths, compensations }
    }

    /// Gaussian `i`'s, for the CPU reference.
    fn at(&self, i: usize) -> ProjectedGrad {
        ProjectedGrad {
            mean2d: [0, 1].map(|k| f64::from(self.means2d[2 * i + k])),
            conic: [0, 1, 2].map(|k| f64::from(self.conics[3 * i + k])),
            depth: f64::from(self.depths[i]),
            compensation: self.compensations.map_or(0.0, |d| f64::from(d[i])),
        }
    }
}

type Grads = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

/// Runs forward and adjoint; `means` planar [3][n], `cov` planar [6][n], grads interleaved.
fn run(
    gpu: &Gpu,
    kernel: &Project,
    camera: &ProjectCamera,
    means: &[f32],
    cov: &[f32],
    grads: Upstream<'_>,
) -> GpuProjection {
    let n = means.len() / 3;
    let up = |data: &[f32], name: &str| upload(gpu, if data.is_empty() { &[0.0] } else { data }, name);
    let (means_b, cov_b) = (up(means, "means"), up(cov, "cov"));
    let (g2, gc, gd) = (up(grads.means2d, "d_means2d"), up(grads.conics, "d_conics"), up(grads.depths, "d_depths"));
    let g_comp = grads.compensations.map(|d| up(d, "d_compensations"));
    let out = Projection::new(gpu, n).unwrap();
    let (d_means, d_cov) = (alloc(gpu, 3 * n.max(1), "d_means"), alloc(gpu, 6 * n.max(1), "d_cov"));
    let mut rec = gpu.recorder().unwrap();
    let (input, d_input) =
        (Geometry { means: &means_b, covariances: &cov_b }, Geometry { means: &d_means, covariances: &d_cov });
    kernel.record(&mut rec, input, camera, &out, n);
    let grad = ProjectionGrad { means2d: &g2, conics: &gc, depths: &gd, compensations: g_comp.as_ref() };
    kernel.record_backward(&mut rec, input, camera, &out, &grad, d_input, n);
    let reads = [
        rec.download(&out.means2d).unwrap(),
        rec.download(&out.conics).unwrap(),
        rec.download(&out.depths).unwrap(),
        rec.download(&d_means).unwrap(),
        rec.download(&d_cov).unwrap(),
    ];
    let radii = rec.download(&out.radii).unwrap();
    let compensations = (kernel.mode() == ProjectMode::Antialiased).then(|| rec.download(&out.compensations).unwrap());
    gpu.submit(rec).unwrap().wait().unwrap();
    let [m2, co, de, dm, dc] = reads.map(|r| r.read());
    let cut = |v: Vec<f32>, k: usize| v[..k * n].to_vec();
    let mut out = GpuProjection {
        means2d: cut(m2, 2),
        conics: cut(co, 3),
        depths: cut(de, 1),
        radii: radii.read()[..2 * n].to_vec(),
        compensations: compensations.map_or_else(Vec::new, |c| cut(c.read(), 1)),
        tiles_touched: Vec::new(),
        d_means: cut(dm, 3),
        d_cov: cut(dc, 6),
    };
    // What the binning will count for these outputs (its float32 rectangle rule).
    out.tiles_touched = rectangle_tiles_f32(&out.means2d, &out.radii, camera.width, camera.height);
    out
}

fn planar(rows: &[f32], n: usize, k: usize) -> Vec<f32> {
    (0..k).flat_map(|c| (0..n).map(move |i| rows[i * k + c])).collect()
}

fn interleaved(planes: &[f32], n: usize, k: usize) -> Vec<f32> {
    (0..n).flat_map(|i| (0..k).map(move |c| planes[c * n + i])).collect()
}

fn reference_camera(reference: &Reference) -> ProjectCamera {
    let (view, k) = (reference.f32("viewmat"), reference.f32("K"));
    let mut m = [[0.0f32; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        row.copy_from_slice(&view[4 * i..4 * i + 4]);
    }
    // The image size is the file's metadata (the two files differ in height).
    let (_, meta) = safetensors::SafeTensors::read_metadata(reference.bytes()).unwrap();
    let size = |key: &str| -> u32 { meta.metadata().as_ref().unwrap()[key].parse().unwrap() };
    ProjectCamera::new(m, k[0], k[4], k[2], k[5], size("width"), size("height"))
}

#[test]
fn projection_matches_the_reference_vectors() {
    matches_the_reference("projection", ProjectMode::Classic);
}

/// gsplat's antialiased mode: the same projection, and the compensations with their adjoint.
#[test]
fn antialiased_projection_matches_the_reference_vectors() {
    matches_the_reference("projection_antialiased", ProjectMode::Antialiased);
}

fn matches_the_reference(file: &str, mode: ProjectMode) {
    let reference = Reference::open(file);
    let camera = reference_camera(&reference);
    let (means, cov) = (reference.f32("means"), reference.f32("cov6"));
    let n = means.len() / 3;
    let radii_ref: Vec<i32> = decode(reference.tensors().tensor("radii").unwrap().data());
    let d_comp = if mode == ProjectMode::Antialiased { reference.f32("d_compensations") } else { vec![0.0; n] };
    let grads = (reference.f32("d_means2d"), reference.f32("d_conics"), reference.f32("d_depths"), d_comp);
    let upstream = Upstream::of(mode, &grads);
    let gpu = gpu();
    let kernel = Project::with_mode(&gpu, mode).unwrap();
    let out = run(&gpu, &kernel, &camera, &planar(&means, n, 3), &planar(&cov, n, 6), upstream);
    let culled = radii_ref.chunks(2).filter(|r| r[0] == 0).count();
    assert!(culled > 0 && culled < n, "the reference should mix visible and culled Gaussians ({culled} of {n} culled)");
    assert_eq!(out.radii, radii_ref, "radii");
    // Compare only visible Gaussians' values (culled ones are 0 here, unspecified there).
    let mask = |v: &[f32], k: usize, keep_culled: bool| -> Vec<f32> {
        v.iter().enumerate().map(|(i, &x)| if radii_ref[2 * (i / k)] > 0 || keep_culled { x } else { 0.0 }).collect()
    };
    for (name, got, k) in [("means2d", &out.means2d, 2), ("conics", &out.conics, 3), ("depths", &out.depths, 1)] {
        assert_close(name, &mask(got, k, false), &mask(&reference.f32(name), k, false), 1e-5, 1e-4);
    }
    if mode == ProjectMode::Antialiased {
        let want = mask(&reference.f32("compensations"), 1, false);
        assert!(want.iter().any(|&c| c > 0.0 && c < 0.99), "the reference should have Gaussians the mode dims");
        assert_close("compensations", &mask(&out.compensations, 1, false), &want, 1e-5, 1e-4);
    }
    assert_close("d_means", &interleaved(&out.d_means, n, 3), &reference.f32("d_means"), 1e-4, 1e-3);
    assert_close("d_cov6", &interleaved(&out.d_cov, n, 6), &reference.f32("d_cov6"), 1e-4, 1e-3);
    // The float64 CPU reference agrees too.
    let (mut want_dm, mut want_dc) = (Vec::new(), Vec::new());
    for i in 0..n {
        let (m, c) =
            ([0, 1, 2].map(|c| f64::from(means[3 * i + c])), [0, 1, 2, 3, 4, 5].map(|c| f64::from(cov[6 * i + c])));
        let p = project_cpu(m, c, &camera);
        assert_eq!(p.radius, [radii_ref[2 * i], radii_ref[2 * i + 1]], "CPU radii of Gaussian {i}");
        if mode == ProjectMode::Antialiased && p.visible() {
            let want = reference.f32("compensations")[i];
            assert_close(&format!("CPU compensation {i}"), &[p.compensation as f32], &[want], 1e-6, 1e-5);
        }
        let (dm, dc) = project_backward_cpu(m, c, &camera, &upstream.at(i));
        want_dm.extend(dm.map(|x| x as f32));
        want_dc.extend(dc.map(|x| x as f32));
    }
    assert_close("CPU d_means", &want_dm, &reference.f32("d_means"), 1e-4, 1e-3);
    assert_close("CPU d_cov6", &want_dc, &reference.f32("d_cov6"), 1e-4, 1e-3);
}

/// A camera looking down +z from the origin at a 61×37 image (not multiples of 16).
fn test_camera() -> ProjectCamera {
    let mut view = [[0.0f32; 4]; 4];
    // A small rotation about y and a translation, so R and t both matter.
    let (s, c) = (0.2f32.sin(), 0.2f32.cos());
    view[0] = [c, 0.0, s, 0.1];
    view[1] = [0.0, 1.0, 0.0, -0.05];
    view[2] = [-s, 0.0, c, 0.3];
    view[3] = [0.0, 0.0, 0.0, 1.0];
    ProjectCamera::new(view, 50.0, 55.0, 30.0, 19.0, 61, 37)
}

/// Random Gaussians in front of [`test_camera`]: means planar [3][n], covariances planar [6][n]
/// (A·Aᵀ + small diagonal, so positive definite).
fn random_gaussians(rng: &mut Rng, n: usize) -> (Vec<f32>, Vec<f32>) {
    let mut u = || (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
    let mut means = vec![0.0; 3 * n];
    let mut cov = vec![0.0; 6 * n];
    for i in 0..n {
        let z = 0.5 + 3.0 * u();
        means[i] = (u() - 0.5) * 1.6 * z;
        means[n + i] = (u() - 0.5) * 1.2 * z;
        means[2 * n + i] = z;
        let a: Vec<f32> = (0..9).map(|_| (u() - 0.5) * 0.15).collect();
        let m = |r: usize, c: usize| {
            (0..3).map(|k| a[3 * r + k] * a[3 * c + k]).sum::<f32>() + if r == c { 1e-4 } else { 0.0 }
        };
        for (k, (r, c)) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)].into_iter().enumerate() {
            cov[k * n + i] = m(r, c);
        }
    }
    (means, cov)
}

fn gaussian(means: &[f32], cov: &[f32], n: usize, i: usize) -> ([f64; 3], [f64; 6]) {
    ([0, 1, 2].map(|c| f64::from(means[c * n + i])), [0, 1, 2, 3, 4, 5].map(|c| f64::from(cov[c * n + i])))
}

fn random_grads(rng: &mut Rng, n: usize) -> Grads {
    let mut v =
        |k: usize| (0..k * n).map(|_| (rng.next_u32() >> 8) as f32 / (1u32 << 23) as f32 - 1.0).collect::<Vec<f32>>();
    (v(2), v(3), v(1), v(1))
}

/// GPU against the float64 CPU reference, Gaussian by Gaussian (every `stride`-th).
fn check_against_cpu(
    out: &GpuProjection,
    eps2d: f32,
    camera: &ProjectCamera,
    means: &[f32],
    cov: &[f32],
    grads: Upstream<'_>,
    stride: usize,
) {
    let n = means.len() / 3;
    let mut visible = 0;
    for i in (0..n).step_by(stride.max(1)).chain(n.checked_sub(1)) {
        let (m, c) = gaussian(means, cov, n, i);
        let p = project_cpu_eps(m, c, camera, f64::from(eps2d));
        assert_eq!([out.radii[2 * i], out.radii[2 * i + 1]], p.radius, "radii of Gaussian {i}");
        assert_eq!(out.tiles_touched[i], p.tiles_touched, "tiles touched by Gaussian {i}");
        let (dm, dc) = project_backward_cpu_eps(m, c, camera, &grads.at(i), f64::from(eps2d));
        let want = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let got_dm: Vec<f32> = (0..3).map(|k| out.d_means[k * n + i]).collect();
        let got_dc: Vec<f32> = (0..6).map(|k| out.d_cov[k * n + i]).collect();
        if p.visible() {
            visible += 1;
            assert_close(&format!("means2d {i}"), &out.means2d[2 * i..2 * i + 2], &want(&p.mean2d), 1e-4, 1e-5);
            assert_close(&format!("conics {i}"), &out.conics[3 * i..3 * i + 3], &want(&p.conic), 1e-5, 1e-4);
            assert_close(&format!("depth {i}"), &out.depths[i..=i], &[p.depth as f32], 1e-5, 1e-5);
            if grads.compensations.is_some() {
                let want = [p.compensation as f32];
                assert_close(&format!("compensation {i}"), &out.compensations[i..=i], &want, 1e-5, 1e-4);
            }
            // The adjoint of a float32 EWA chain: relative to the gradient's own scale.
            let scale_m = dm.iter().fold(0.0f64, |a, &x| a.max(x.abs())) as f32;
            let scale_c = dc.iter().fold(0.0f64, |a, &x| a.max(x.abs())) as f32;
            assert_close(&format!("d_mean {i}"), &got_dm, &want(&dm), 1e-4 + 1e-3 * scale_m, 1e-3);
            assert_close(&format!("d_cov {i}"), &got_dc, &want(&dc), 1e-4 + 1e-3 * scale_c, 1e-3);
        } else {
            assert!(got_dm.iter().chain(&got_dc).all(|&x| x == 0.0), "culled Gaussian {i} has a non-zero gradient");
            assert_eq!(out.tiles_touched[i], 0, "culled Gaussian {i} touches tiles");
            assert!(out.compensations.get(i).is_none_or(|&c| c == 0.0), "culled Gaussian {i} has a compensation");
        }
    }
    assert!(visible > 0, "no visible Gaussian was checked");
}

/// In both modes: the classic one (no compensation gradient), the antialiased one with it, at
/// both dilations.
#[test]
fn cpu_adjoint_matches_central_differences() {
    for (mode, eps2d) in MODES {
        cpu_adjoint_matches_central_differences_in(mode, f64::from(eps2d));
    }
}

/// Every projection the splatting uses: classic, gsplat's antialiased, Mip-Splatting's 2D filter.
const MODES: [(ProjectMode, f32); 3] =
    [(ProjectMode::Classic, EPS_2D), (ProjectMode::Antialiased, EPS_2D), (ProjectMode::Antialiased, EPS_2D_MIP)];

fn kernel(gpu: &Gpu, (mode, eps2d): (ProjectMode, f32)) -> Project {
    Project::with_mode(gpu, mode).unwrap().with_eps2d(eps2d).unwrap()
}

fn cpu_adjoint_matches_central_differences_in(mode: ProjectMode, eps2d: f64) {
    let camera = test_camera();
    let mut rng = Rng::new(11);
    let n = 40;
    let (means, cov) = random_gaussians(&mut rng, n);
    let grads = random_grads(&mut rng, n);
    let upstream = Upstream::of(mode, &grads);
    let mut checked = 0;
    let mut dimmed = 0;
    for i in 0..n {
        let (m, c) = gaussian(&means, &cov, n, i);
        let p = project_cpu_eps(m, c, &camera, eps2d);
        if !p.visible() {
            continue;
        }
        dimmed += usize::from(p.compensation < 0.99);
        let grad = upstream.at(i);
        let objective = |m: [f64; 3], c: [f64; 6]| {
            let p = project_cpu_eps(m, c, &camera, eps2d);
            (0..2).map(|k| p.mean2d[k] * grad.mean2d[k]).sum::<f64>()
                + (0..3).map(|k| p.conic[k] * grad.conic[k]).sum::<f64>()
                + p.depth * grad.depth
                + p.compensation * grad.compensation
        };
        let (dm, dc) = project_backward_cpu_eps(m, c, &camera, &grad, eps2d);
        let h = 1e-6;
        for (k, &analytic) in dm.iter().enumerate() {
            let fd = central_difference(&m, k, h, |m| objective(*m, c));
            assert_derivative(format_args!("Gaussian {i} d_mean[{k}]"), analytic, fd, 1e-5);
        }
        for (k, &analytic) in dc.iter().enumerate() {
            let fd = central_difference(&c, k, h, |c| objective(m, *c));
            assert_derivative(format_args!("Gaussian {i} d_cov[{k}]"), analytic, fd, 1e-5);
        }
        checked += 1;
    }
    assert!(checked > 20, "only {checked} visible Gaussians");
    assert!(dimmed > 5, "only {dimmed} Gaussians the compensation dims: its derivative would go unchecked");
}

#[test]
fn cpu_adjoint_through_the_jacobian_clamp() {
    // Far off-axis Gaussians (x/z beyond the clamp) still project inside the image when large.
    let camera = test_camera();
    let m = [4.0, -0.2, 2.0];
    let c = [9.0, 0.3, 0.2, 1.0, 0.1, 2.0];
    assert!(project_cpu(m, c, &camera).visible(), "the test Gaussian should be visible");
    let grad = ProjectedGrad { mean2d: [0.3, -0.7], conic: [1.1, -0.4, 0.8], depth: 0.25, compensation: -0.6 };
    let objective = |m: [f64; 3]| {
        let p = project_cpu(m, c, &camera);
        (0..2).map(|k| p.mean2d[k] * grad.mean2d[k]).sum::<f64>()
            + (0..3).map(|k| p.conic[k] * grad.conic[k]).sum::<f64>()
            + p.depth * grad.depth
            + p.compensation * grad.compensation
    };
    let (dm, _) = project_backward_cpu(m, c, &camera, &grad);
    for (k, &analytic) in dm.iter().enumerate() {
        let fd = central_difference(&m, k, 1e-6, |m| objective(*m));
        assert_derivative(format_args!("clamped d_mean[{k}]"), analytic, fd, 1e-5);
    }
}

/// `n` random Gaussians and upstream gradients from `seed`, projected and checked against the CPU
/// reference at every `stride`-th Gaussian.
fn check_random(gpu: &Gpu, kernel: &Project, camera: &ProjectCamera, seed: u64, n: usize, stride: usize) {
    let mut rng = Rng::new(seed);
    let (means, cov) = random_gaussians(&mut rng, n);
    let grads = random_grads(&mut rng, n);
    let upstream = Upstream::of(kernel.mode(), &grads);
    let out = run(gpu, kernel, camera, &means, &cov, upstream);
    assert_eq!(out.depths.len(), n);
    if n > 0 {
        check_against_cpu(&out, kernel.eps2d(), camera, &means, &cov, upstream, stride);
    }
}

#[test]
fn gpu_matches_cpu_at_edge_sizes() {
    let gpu = gpu();
    let camera = test_camera();
    for mode in MODES {
        let kernel = kernel(&gpu, mode);
        for (seed, n) in [(1u64, 0usize), (2, 1), (3, 255), (4, 257), (5, 3001)] {
            check_random(&gpu, &kernel, &camera, seed, n, 1);
        }
    }
    for bad in [0.0f32, -0.1, f32::NAN, f32::INFINITY] {
        let e = Project::new(&gpu).unwrap().with_eps2d(bad).unwrap_err().to_string();
        assert!(e.contains("2D dilation") && e.contains("must be finite and > 0"), "{bad}: {e}");
    }
}

#[test]
fn projection_past_65535_workgroups() {
    let gpu = gpu();
    let camera = test_camera();
    let n = 65_536 * engine::kernels::splat::project::PROJECT_WORKGROUP + 77;
    for mode in MODES {
        check_random(&gpu, &kernel(&gpu, mode), &camera, 99, n, 9973);
    }
}

/// The compensation's meaning: a Gaussian much larger than the dilation keeps its opacity, one
/// far below a pixel is dimmed by about the ratio of its footprint to the dilated one.
#[test]
fn compensation_dims_only_what_the_dilation_enlarges() {
    let camera = test_camera();
    let mean = [0.0, 0.0, 2.0];
    let large = project_cpu(mean, [0.5, 0.0, 0.0, 0.5, 0.0, 0.5], &camera);
    let tiny = project_cpu(mean, [1e-8, 0.0, 0.0, 1e-8, 0.0, 1e-8], &camera);
    assert!(large.visible() && tiny.visible());
    assert!(large.compensation > 0.998 && large.compensation < 1.0, "{}", large.compensation);
    assert!(tiny.compensation < 0.05, "{}", tiny.compensation);
}

#[test]
fn culling_behind_the_camera_near_plane_off_image_and_non_finite() {
    let gpu = gpu();
    for mode in [ProjectMode::Classic, ProjectMode::Antialiased] {
        culls_in(&gpu, &Project::with_mode(&gpu, mode).unwrap());
    }
}

fn culls_in(gpu: &Gpu, kernel: &Project) {
    let camera = test_camera();
    let iso = [0.01f32, 0.0, 0.0, 0.01, 0.0, 0.01];
    // Camera-space positions (the view is a rotation: map back through its transpose).
    let view = camera.world_to_camera;
    let world = |p: [f32; 3]| -> [f32; 3] {
        let q = [p[0] - view[0][3], p[1] - view[1][3], p[2] - view[2][3]];
        [0, 1, 2].map(|k| (0..3).map(|i| view[i][k] * q[i]).sum())
    };
    let cases: Vec<(&str, [f32; 3], [f32; 6], bool)> = vec![
        ("in front", world([0.0, 0.0, 2.0]), iso, true),
        ("behind the camera", world([0.0, 0.0, -2.0]), iso, false),
        ("at the camera centre", world([0.0, 0.0, 0.0]), iso, false),
        (
            "straddling the near plane (centre just behind it)",
            world([0.0, 0.0, 0.009]),
            [0.1, 0.0, 0.0, 0.1, 0.0, 0.1],
            false,
        ),
        ("just past the near plane", world([0.0, 0.0, 0.02]), iso, true),
        ("off the image", world([50.0, 0.0, 2.0]), iso, false),
        ("NaN mean", [f32::NAN, 0.0, 2.0], iso, false),
        ("Inf mean", [0.0, f32::INFINITY, 2.0], iso, false),
        ("NaN covariance", world([0.0, 0.0, 2.0]), [0.01, f32::NAN, 0.0, 0.01, 0.0, 0.01], false),
        ("Inf covariance", world([0.0, 0.0, 2.0]), [f32::INFINITY, 0.0, 0.0, 0.01, 0.0, 0.01], false),
        ("huge covariance", world([0.0, 0.0, 2.0]), [1e30, 0.0, 0.0, 1e30, 0.0, 1e30], false),
    ];
    let n = cases.len();
    let means: Vec<f32> = (0..3).flat_map(|k| cases.iter().map(move |c| c.1[k])).collect();
    let cov: Vec<f32> = (0..6).flat_map(|k| cases.iter().map(move |c| c.2[k])).collect();
    let ones = |k: usize| vec![1.0f32; k * n];
    let grads = (ones(2), ones(3), ones(1), ones(1));
    let out = run(gpu, kernel, &camera, &means, &cov, Upstream::of(kernel.mode(), &grads));
    for (i, (name, _, _, visible)) in cases.iter().enumerate() {
        let got_visible = out.radii[2 * i] > 0 && out.radii[2 * i + 1] > 0;
        assert_eq!(got_visible, *visible, "{name}: radii {:?}", &out.radii[2 * i..2 * i + 2]);
        if let Some(&c) = out.compensations.get(i) {
            assert!(if *visible { c > 0.0 && c <= 1.0 } else { c == 0.0 }, "{name}: compensation {c}");
        }
        let grads: Vec<f32> =
            (0..3).map(|k| out.d_means[k * n + i]).chain((0..6).map(|k| out.d_cov[k * n + i])).collect();
        assert!(grads.iter().all(|g| g.is_finite()), "{name}: non-finite gradient {grads:?}");
        if !visible {
            assert!(grads.iter().all(|&g| g == 0.0), "{name}: culled but gradient {grads:?}");
            assert_eq!(out.tiles_touched[i], 0, "{name}: culled but touches tiles");
        } else {
            assert!(grads.iter().any(|&g| g != 0.0), "{name}: visible but zero gradient");
        }
    }
}
