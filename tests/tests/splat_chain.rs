//! The whole splatting pass through [`Splatter`] — 3D means and covariances to image, and the
//! adjoint back to them — against the float64 CPU chain (projection, binning, compositing and
//! both adjoints), with Gaussians behind the camera and across the near plane in the scene; in
//! the classic mode and the antialiased one (opacities times the projection's compensations).

use engine::kernels::splat::project::ProjectMode;
use engine::kernels::splat::project_cpu::{project_backward_cpu, project_cpu, ProjectedGrad};
use engine::kernels::splat::rasterize::{RasterFormat, RasterUpstream};
use engine::kernels::splat::rasterize_cpu::{rasterize_backward_cpu, rasterize_cpu, RasterSetup, Splats2d};
use engine::kernels::splat::render::{SplatFrame, SplatGrads, SplatScene, Splatter};
use engine::kernels::splat::ProjectCamera;
use engine::{Buffer, MemoryKind};
use texavatars_tests::{assert_rel_l2, gpu, Rng};

fn uniform(rng: &mut Rng) -> f64 {
    f64::from(rng.next_u32() >> 8) / f64::from(1u32 << 24)
}

struct Scene3d {
    means: Vec<[f64; 3]>,
    cov: Vec<[f64; 6]>,
    colors: Vec<[f64; 3]>,
    opacities: Vec<f64>,
}

fn random_scene(rng: &mut Rng, n: usize) -> Scene3d {
    let mut s = Scene3d { means: vec![], cov: vec![], colors: vec![], opacities: vec![] };
    for i in 0..n {
        // A few behind the camera (z < 0) and a few around the near plane.
        let z = match i % 17 {
            0 => -1.0,
            1 => 0.005,
            _ => 0.8 + 3.0 * uniform(rng),
        };
        s.means.push([(uniform(rng) - 0.5) * 1.4 * z.abs().max(0.5), (uniform(rng) - 0.5) * 1.0 * z.abs().max(0.5), z]);
        let a: Vec<f64> = (0..9).map(|_| (uniform(rng) - 0.5) * 0.12).collect();
        let m = |r: usize, c: usize| {
            (0..3).map(|k| a[3 * r + k] * a[3 * c + k]).sum::<f64>() + if r == c { 2e-4 } else { 0.0 }
        };
        s.cov.push([m(0, 0), m(0, 1), m(0, 2), m(1, 1), m(1, 2), m(2, 2)]);
        s.colors.push([uniform(rng), uniform(rng), uniform(rng)]);
        s.opacities.push(0.05 + 0.9 * uniform(rng));
    }
    // Round to float32 so both sides see the same inputs.
    let r = |v: f64| f64::from(v as f32);
    s.means
        .iter_mut()
        .flatten()
        .chain(s.cov.iter_mut().flatten())
        .chain(s.colors.iter_mut().flatten())
        .chain(s.opacities.iter_mut())
        .for_each(|v| *v = r(*v));
    s
}

fn planar<const K: usize>(rows: &[[f64; K]]) -> Vec<f32> {
    (0..K).flat_map(|k| rows.iter().map(move |r| r[k] as f32)).collect()
}

#[test]
fn splatter_matches_the_cpu_chain_forward_and_adjoint() {
    let gpu = gpu();
    let (width, height) = (83u32, 59u32);
    let mut view = [[0.0f32; 4]; 4];
    let (s, c) = (0.15f32.sin(), 0.15f32.cos());
    view[0] = [1.0, 0.0, 0.0, 0.05];
    view[1] = [0.0, c, -s, 0.0];
    view[2] = [0.0, s, c, 0.2];
    view[3][3] = 1.0;
    let camera = ProjectCamera::new(view, 70.0, 72.0, 41.0, 30.5, width, height);
    let n = 400;
    let mut rng = Rng::new(404);
    let scene = random_scene(&mut rng, n);
    let pixels = (width * height) as usize;
    let d_image: Vec<f32> = (0..3 * pixels).map(|_| (uniform(&mut rng) * 2.0 - 1.0) as f32).collect();
    let d_alpha: Vec<f32> = (0..pixels).map(|_| (uniform(&mut rng) * 2.0 - 1.0) as f32).collect();
    let d_depth: Vec<f32> = (0..pixels).map(|_| (uniform(&mut rng) * 2.0 - 1.0) as f32).collect();
    let background = [0.1f32, 0.2, 0.3];

    let cases = [RasterFormat::RGB, RasterFormat::RGB_DEPTH]
        .into_iter()
        .flat_map(|format| [ProjectMode::Classic, ProjectMode::Antialiased].map(|mode| (format, mode)));
    for (format, mode) in cases {
        // CPU chain.
        let projected: Vec<_> = (0..n).map(|i| project_cpu(scene.means[i], scene.cov[i], &camera)).collect();
        let antialiased = mode == ProjectMode::Antialiased;
        let compensation = |i: usize| if antialiased { projected[i].compensation } else { 1.0 };
        let culled = projected.iter().filter(|p| !p.visible()).count();
        assert!(culled >= 2 * n / 17 && culled < n / 2, "{culled} culled");
        let splats = Splats2d {
            means2d: projected.iter().map(|p| p.mean2d.map(|v| f64::from(v as f32))).collect(),
            conics: projected.iter().map(|p| p.conic.map(|v| f64::from(v as f32))).collect(),
            colors: scene.colors.iter().flatten().copied().collect(),
            opacities: (0..n).map(|i| scene.opacities[i] * compensation(i)).collect(),
            depths: projected.iter().map(|p| p.depth).collect(),
            radii: projected.iter().map(|p| p.radius).collect(),
        };
        let setup = RasterSetup {
            width,
            height,
            channels: 3,
            background: background.map(f64::from).to_vec(),
            depth: format.depth,
        };
        let want = rasterize_cpu(&splats, &setup);
        let up64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        let g2d = rasterize_backward_cpu(&splats, &setup, &up64(&d_image), &up64(&d_alpha), &up64(&d_depth));
        let mut want_d_means = vec![[0.0; 3]; n];
        let mut want_d_cov = vec![[0.0; 6]; n];
        for i in 0..n {
            let grad = ProjectedGrad {
                mean2d: g2d.means2d[i],
                conic: g2d.conics[i],
                depth: if format.depth { g2d.depths[i] } else { 0.0 },
                compensation: if antialiased { g2d.opacities[i] * scene.opacities[i] } else { 0.0 },
            };
            (want_d_means[i], want_d_cov[i]) = project_backward_cpu(scene.means[i], scene.cov[i], &camera, &grad);
        }

        // GPU.
        let splatter = Splatter::new(&gpu, format).unwrap();
        let splatter = if antialiased { splatter.antialiased(&gpu).unwrap() } else { splatter };
        let frame = SplatFrame::new(&gpu, &splatter, n, 1 << 16, width, height).unwrap();
        let up = |data: &[f32], name: &str| Buffer::from_slice(&gpu, data, MemoryKind::DeviceLocal, name).unwrap();
        let (means, cov, colors) =
            (up(&planar(&scene.means), "means"), up(&planar(&scene.cov), "cov"), up(&planar(&scene.colors), "colors"));
        let opacities = up(&scene.opacities.iter().map(|&o| o as f32).collect::<Vec<_>>(), "opacities");
        let bg = up(&background, "background");
        let (ui, ua, ud) = (up(&d_image, "d_image"), up(&d_alpha, "d_alpha"), up(&d_depth, "d_depth"));
        let grad = |k: usize, name: &str| Buffer::<f32>::new(&gpu, k * n, MemoryKind::DeviceLocal, name).unwrap();
        let (gm, gc, gcol, gop) = (grad(3, "g_means"), grad(6, "g_cov"), grad(3, "g_colors"), grad(1, "g_opacities"));
        let scene_gpu =
            SplatScene { means: &means, covariances: &cov, colors: &colors, opacities: &opacities, background: &bg, n };
        let mut rec = gpu.recorder().unwrap();
        splatter.record_forward(&mut rec, &scene_gpu, &camera, &frame);
        let upstream = RasterUpstream { image: &ui, alpha: &ua, depth: Some(&ud) };
        splatter.record_backward(
            &mut rec,
            &scene_gpu,
            &camera,
            &frame,
            &upstream,
            &SplatGrads { means: &gm, covariances: &gc, colors: &gcol, opacities: &gop },
        );
        let reads = [&frame.outputs.image, &frame.outputs.alpha, &frame.outputs.depth, &gm, &gc, &gcol, &gop]
            .map(|b| rec.download(b).unwrap());
        let scopes = gpu.submit(rec).unwrap().wait().unwrap();
        let [image, alpha, depth, dm, dc, dcol, dop] = reads.map(|r| r.read());
        let labels: Vec<&str> = scopes.iter().map(|s| &*s.label).collect();
        for stage in
            ["splat.project", "splat.bin", "splat.rasterize", "splat.rasterize_backward", "splat.project_backward"]
        {
            assert!(labels.contains(&stage), "timestamp scope {stage} missing from {labels:?}");
        }
        assert_eq!(labels.contains(&"splat.compensate_backward"), antialiased, "{labels:?}");
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let label = format!("{format:?} {mode:?}");
        assert_rel_l2(&format!("{label} image"), &image, &f32s(&want.image), 1e-4);
        assert_rel_l2(&format!("{label} alpha"), &alpha, &f32s(&want.alpha), 1e-4);
        if format.depth {
            assert_rel_l2(&format!("{label} depth"), &depth, &f32s(&want.depth), 1e-4);
        }
        assert_rel_l2(&format!("{label} d_means"), &dm, &planar(&want_d_means), 1e-3);
        assert_rel_l2(&format!("{label} d_cov"), &dc, &planar(&want_d_cov), 1e-3);
        let want_colors: Vec<[f64; 3]> = g2d.colors.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
        assert_rel_l2(&format!("{label} d_colors"), &dcol, &planar(&want_colors), 1e-3);
        let want_d_opacities: Vec<f64> = (0..n).map(|i| g2d.opacities[i] * compensation(i)).collect();
        assert_rel_l2(&format!("{label} d_opacities"), &dop, &f32s(&want_d_opacities), 1e-3);
        for (i, p) in projected.iter().enumerate() {
            if !p.visible() {
                let all: Vec<f32> = (0..3)
                    .map(|k| dm[k * n + i])
                    .chain((0..6).map(|k| dc[k * n + i]))
                    .chain((0..3).map(|k| dcol[k * n + i]))
                    .chain([dop[i]])
                    .collect();
                assert!(all.iter().all(|&g| g == 0.0), "{label}: culled Gaussian {i} has gradient {all:?}");
            }
        }
    }
}
