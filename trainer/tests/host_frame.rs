//! The avatar inside a host's frame, through the runtime: premultiplied RGBA and expected depth
//! (against the baked image and a float64 CPU reference of the estimator), occlusion by the
//! host's depth, a world placement (against the Gaussians placed on the CPU, and the same
//! relative view giving the same image far from the origin), and several avatars in one splatting (against a float64 CPU splatting
//! of the union of their Gaussians, and apart: each avatar's own image composited).

use std::sync::OnceLock;

use avatar::camera::Camera;
use avatar::{Avatar, AvatarFile, DepthConvention, FrameInput, Member, Placement, Pose, Renderer, Scene};
use engine::kernels::splat::project_cpu::project_cpu;
use engine::kernels::splat::rasterize_cpu::{rasterize_cpu, RasterSetup, Splats2d};
use engine::kernels::splat::ProjectCamera;
use texavatars::dataset::Dataset;
use texavatars::export::avatar::avatar_file;
use texavatars::model::TrainConfig;
use texavatars::synth::SynthConfig;
use texavatars::train::Trainer;
use texavatars_tests::{assert_rel_l2, gpu, Gpu};

/// A dataset and the avatar file of an untrained model on it (its Gaussians cover the head).
fn fixture() -> &'static (Dataset, AvatarFile) {
    static FIXTURE: OnceLock<(Dataset, AvatarFile)> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("texavatars-host-frame-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let synth = SynthConfig::thumbnail(48, 40);
        texavatars::synth::generate(&synth, &dir).unwrap();
        let ds = texavatars::dataset::load(&dir).unwrap();
        let gpu = gpu();
        let cfg = TrainConfig::small();
        let trainer = Trainer::new(&gpu, &ds, &cfg).unwrap();
        let params = gpu.download(&trainer.model.stack.params).unwrap();
        let file = avatar_file(&cfg, &ds, params[..trainer.model.len()].to_vec(), 0);
        drop(trainer);
        let _ = std::fs::remove_dir_all(&dir);
        (ds, file)
    })
}

fn loaded(gpu: &Gpu) -> (&'static Dataset, Avatar, Camera) {
    let (ds, file) = fixture();
    let avatar = Avatar::from_file(gpu, file.clone()).unwrap();
    let camera = file.training_camera(&ds.cameras[0].id).unwrap();
    (ds, avatar, camera)
}

/// [`loaded`], with a renderer of the camera's size.
fn loaded_with_renderer(gpu: &Gpu) -> (&'static Dataset, Avatar, Camera, Renderer) {
    let (ds, avatar, camera) = loaded(gpu);
    let r = Renderer::new(gpu, &avatar, camera.width, camera.height).unwrap();
    (ds, avatar, camera, r)
}

fn input<'a>(ds: &'a Dataset, camera: &'a Camera) -> FrameInput<'a> {
    texavatars::play::frame_input(&ds.frames[0], camera)
}

fn byte(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

/// One renderer's Gaussians of its last frame, read back: planar means `[3][n]`, covariances
/// `[6][n]`, colours `[3][n]`, opacities `[n]`, in float64.
struct Gaussians {
    means: Vec<f64>,
    covariances: Vec<f64>,
    colors: Vec<f64>,
    opacities: Vec<f64>,
}

fn gaussians_of(gpu: &Gpu, r: &Renderer) -> Gaussians {
    let (b, n) = (&r.forward().b, r.forward().n_gaussians);
    let read = |buffer, planes: usize| -> Vec<f64> {
        gpu.download(buffer).unwrap()[..planes * n].iter().map(|&x| f64::from(x)).collect()
    };
    Gaussians {
        means: read(&b.means, 3),
        covariances: read(&b.samples, 6),
        colors: read(&b.colors, 3),
        opacities: read(&b.opacities, 1),
    }
}

/// `g` placed by `p` in float64: `μ' = sRμ + t`, `Σ' = (sR)Σ(sR)ᵀ`.
fn placed(g: &Gaussians, p: &Placement) -> Gaussians {
    let n = g.opacities.len();
    let m: Vec<[f64; 3]> = p.rotation.iter().map(|row| row.map(|x| f64::from(x) * f64::from(p.scale))).collect();
    let mut out = Gaussians {
        means: vec![0.0; 3 * n],
        covariances: vec![0.0; 6 * n],
        colors: g.colors.clone(),
        opacities: g.opacities.clone(),
    };
    for i in 0..n {
        let mu = [0, 1, 2].map(|c| g.means[c * n + i]);
        let [xx, xy, xz, yy, yz, zz] = [0, 1, 2, 3, 4, 5].map(|c| g.covariances[c * n + i]);
        let sigma = [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]];
        for (r, (row, t)) in m.iter().zip(p.translation).enumerate() {
            out.means[r * n + i] = (0..3).map(|k| row[k] * mu[k]).sum::<f64>() + f64::from(t);
        }
        let entry = |r: usize, c: usize| -> f64 {
            (0..3).map(|k| (0..3).map(|l| m[r][k] * sigma[k][l] * m[c][l]).sum::<f64>()).sum()
        };
        for (slot, (r, c)) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)].into_iter().enumerate() {
            out.covariances[slot * n + i] = entry(r, c);
        }
    }
    out
}

/// `sets` splatted together in float64 on the CPU over background 0 with the depth plane:
/// `(premultiplied [3][P], alpha [P], Σwz [P])`.
fn cpu_splat(sets: &[Gaussians], camera: &Camera) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let c = camera;
    let project = ProjectCamera::new(c.world_to_camera, c.fx, c.fy, c.cx, c.cy, c.width, c.height);
    let mut splats = Splats2d::default();
    for g in sets {
        let n = g.opacities.len();
        for i in 0..n {
            let p = project_cpu(
                [0, 1, 2].map(|k| g.means[k * n + i]),
                [0, 1, 2, 3, 4, 5].map(|k| g.covariances[k * n + i]),
                &project,
            );
            splats.means2d.push(p.mean2d);
            splats.conics.push(p.conic);
            splats.depths.push(p.depth);
            splats.radii.push(p.radius);
            splats.opacities.push(g.opacities[i]);
            splats.colors.extend((0..3).map(|k| g.colors[k * n + i]));
        }
    }
    let setup = RasterSetup { width: c.width, height: c.height, channels: 3, background: vec![0.0; 3], depth: true };
    let out = rasterize_cpu(&splats, &setup);
    (out.image, out.alpha, out.depth)
}

/// The expected depth of the pixels with alpha above 0.05: `(got, want)`.
fn expected_depths(got: &[f32], alpha: &[f64], depth_sum: &[f64]) -> (Vec<f32>, Vec<f32>) {
    (0..alpha.len()).filter(|&p| alpha[p] > 0.05).map(|p| (got[p], (depth_sum[p] / alpha[p]) as f32)).unzip()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

#[test]
fn premultiplied_rgba_over_the_background_is_the_baked_image_and_depth_is_expected_depth() {
    let gpu = gpu();
    let (ds, avatar, camera, mut r) = loaded_with_renderer(&gpu);
    let planes = r.render_planes(&gpu, &avatar, &input(ds, &camera)).unwrap();
    let n = (camera.width * camera.height) as usize;
    let bg = avatar.file().background;
    // Over a constant background the premultiplied image is the baked one, byte for byte.
    let (mut empty, mut covered) = (0, 0);
    for p in 0..n {
        let alpha = planes.rgba[3 * n + p];
        for (c, background) in bg.iter().enumerate() {
            let over = planes.rgba[c * n + p] + (1.0 - alpha) * background;
            assert_eq!(byte(over), byte(planes.image[c * n + p]), "pixel {p} channel {c}");
        }
        if alpha == 0.0 {
            empty += 1;
            assert_eq!(planes.depth[p], f32::INFINITY, "pixel {p}: no Gaussian, yet a depth");
            assert_eq!(
                (0..3).map(|c| planes.image[c * n + p]).collect::<Vec<_>>(),
                bg,
                "pixel {p}: not the background"
            );
        } else if alpha > 0.5 {
            covered += 1;
        }
    }
    assert!(empty > 0 && covered > 0, "{empty} empty and {covered} covered pixels: the test sees too little");
    // Alpha and the expected depth against the float64 CPU splatting of the same Gaussians.
    let (premultiplied, alpha, depth_sum) = cpu_splat(&[gaussians_of(&gpu, &r)], &camera);
    assert_rel_l2("premultiplied rgb", &planes.rgba[..3 * n], &f32s(&premultiplied), 1e-4);
    assert_rel_l2("alpha", &planes.rgba[3 * n..4 * n], &f32s(&alpha), 1e-4);
    let (got, want) = expected_depths(&planes.depth, &alpha, &depth_sum);
    assert!(got.len() > n / 10, "too few covered pixels for the depth check");
    assert_rel_l2("expected depth", &got, &want, 1e-4);
}

#[test]
fn the_host_depth_hides_what_is_behind_it() {
    let gpu = gpu();
    let (ds, avatar, camera, mut r) = loaded_with_renderer(&gpu);
    let (w, h) = (camera.width as usize, camera.height as usize);
    let plain = r.render_planes(&gpu, &avatar, &input(ds, &camera)).unwrap();
    let near = plain.depth.iter().copied().fold(f32::INFINITY, f32::min);
    assert!(near.is_finite() && near > 0.0, "the head is not in front of the camera");
    // A wall just in front of the head over the left half, nothing over the right half, in
    // standard and in reversed Z: the left half is hidden, the right half unchanged.
    for reversed in [false, true] {
        let convention = DepthConvention::Perspective { near: 0.05, far: 100.0, reversed };
        let wall = f64::from(near) * 0.9;
        let values: Vec<f32> =
            (0..w * h).map(|p| convention.encode(if p % w < w / 2 { wall } else { 100.0 }) as f32).collect();
        let mut rec = gpu.recorder().unwrap();
        r.record_host_depth(&mut rec, &values).unwrap();
        gpu.submit(rec).unwrap().wait().unwrap();
        r.set_occlusion(Some(convention)).unwrap();
        let hidden = r.render_planes(&gpu, &avatar, &input(ds, &camera)).unwrap();
        for p in 0..w * h {
            let (a, b) = (hidden.rgba[3 * w * h + p], plain.rgba[3 * w * h + p]);
            if p % w < w / 2 {
                assert_eq!(a, 0.0, "reversed = {reversed}: pixel {p} shows the head through the wall");
            } else {
                assert_eq!(a.to_bits(), b.to_bits(), "reversed = {reversed}: pixel {p} changed with nothing in front");
            }
        }
        r.set_occlusion(None).unwrap();
    }
    let e = r.set_occlusion(Some(DepthConvention::Perspective { near: 1.0, far: 0.5, reversed: false })).unwrap_err();
    assert!(e.to_string().contains("far"), "{e}");
    let mut rec = gpu.recorder().unwrap();
    let e = r.record_host_depth(&mut rec, &[1.0; 7]).unwrap_err();
    assert!(e.to_string().contains("7 values"), "{e}");
}

fn turn(angle: f32) -> [[f32; 3]; 3] {
    let (s, c) = angle.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

#[test]
fn a_placed_avatar_is_its_gaussians_placed_and_keeps_its_view_dependent_colour() {
    let gpu = gpu();
    let (ds, avatar, camera, mut r) = loaded_with_renderer(&gpu);
    let plain = r.render_planes(&gpu, &avatar, &input(ds, &camera)).unwrap();
    let unplaced = gaussians_of(&gpu, &r);
    let n = (camera.width * camera.height) as usize;
    // Turned, shrunk and moved within view: the image against the float64 CPU splatting of the
    // unplaced Gaussians placed on the CPU. The colour is compared too: the view the appearance
    // decoder sees changed, but the renderer's own colours are read back with the Gaussians.
    let near = Placement { rotation: turn(0.3), translation: [0.02, -0.01, 0.03], scale: 0.9 };
    r.set_placement(near).unwrap();
    let got = r.render_planes(&gpu, &avatar, &input(ds, &camera)).unwrap();
    assert_ne!(got.rgba[3 * n..], plain.rgba[3 * n..], "the placement moved nothing");
    let mut want = placed(&unplaced, &near);
    want.colors = gaussians_of(&gpu, &r).colors;
    let (premultiplied, alpha, depth_sum) = cpu_splat(&[want], &camera);
    assert_rel_l2("placed premultiplied", &got.rgba[..3 * n], &f32s(&premultiplied), 1e-4);
    assert_rel_l2("placed alpha", &got.rgba[3 * n..], &f32s(&alpha), 1e-4);
    let (g, w) = expected_depths(&got.depth, &alpha, &depth_sum);
    assert_rel_l2("placed depth", &g, &w, 1e-4);
    // Far from the origin, the camera following the placement (the same relative view) gives the
    // same image, colour included: the appearance decoder saw the same rays in the avatar's
    // frame, and no Gaussian was left behind at the origin.
    let far = Placement { rotation: turn(-1.1), translation: [3.0, -1.0, 2.0], scale: 1.6 };
    r.set_placement(far).unwrap();
    let follow = far.follow(&camera);
    let same = r.render_planes(&gpu, &avatar, &input(ds, &follow)).unwrap();
    assert_rel_l2("followed image", &same.image, &plain.image, 1e-5);
    assert_rel_l2("followed rgba", &same.rgba, &plain.rgba, 1e-5);
    // Depth is in the host's units: scaled with the placement.
    let scaled: Vec<f32> = plain.depth.iter().map(|d| if d.is_finite() { d * far.scale } else { 0.0 }).collect();
    let finite: Vec<f32> = same.depth.iter().map(|&d| if d.is_finite() { d } else { 0.0 }).collect();
    assert_rel_l2("followed depth", &finite, &scaled, 1e-5);
    // Refused placements name the problem and change nothing.
    for (bad, needle) in [
        (Placement { scale: 0.0, ..near }, "scale"),
        (Placement { scale: f32::NAN, ..near }, "scale"),
        (Placement { translation: [f32::NAN, 0.0, 0.0], ..near }, "finite"),
        (Placement { rotation: [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..near }, "not a rotation"),
        (Placement { rotation: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..near }, "not a rotation"),
    ] {
        let e = r.set_placement(bad).unwrap_err().to_string();
        assert!(e.contains(needle), "{bad:?}: {e}");
    }
    assert_eq!(r.placement(), &far);
}

#[test]
fn avatars_in_one_scene_are_one_splatting_of_their_gaussians() {
    let gpu = gpu();
    let (ds, avatar, camera) = loaded(&gpu);
    let (w, h) = (camera.width, camera.height);
    let n = (w * h) as usize;
    let fr = &ds.frames[0];
    let pose =
        Pose::Tracked { vertices: &fr.vertices, expression: &fr.expression, pose: &fr.pose, emotion: &fr.emotion };
    let mut a = Renderer::new(&gpu, &avatar, w, h).unwrap();
    let mut b = Renderer::new(&gpu, &avatar, w, h).unwrap();
    let mut scene = Scene::new(&gpu, w, h, 2 * avatar.gaussians(), 8.0, avatar.file().background).unwrap();
    // Interpenetrating: the second head turned and pushed a little into the first.
    b.set_placement(Placement { rotation: turn(0.5), translation: [0.01, 0.0, 0.01], scale: 1.0 }).unwrap();
    let mut members =
        [Member { avatar: &avatar, renderer: &mut a, pose }, Member { avatar: &avatar, renderer: &mut b, pose }];
    let together = scene.render(&gpu, &camera, &mut members).unwrap();
    let (premultiplied, alpha, depth_sum) = cpu_splat(&[gaussians_of(&gpu, &a), gaussians_of(&gpu, &b)], &camera);
    assert_rel_l2("scene premultiplied", &together.rgba[..3 * n], &f32s(&premultiplied), 1e-4);
    assert_rel_l2("scene alpha", &together.rgba[3 * n..], &f32s(&alpha), 1e-4);
    let (got, want) = expected_depths(&together.depth, &alpha, &depth_sum);
    assert_rel_l2("scene depth", &got, &want, 1e-4);

    // Apart (each shrunk to a third, one left, one right): the scene is the two images composited.
    let (left, right) = (
        Placement { scale: 0.25, translation: [-0.11, 0.0, 0.0], ..Placement::IDENTITY },
        Placement { scale: 0.25, translation: [0.11, 0.0, 0.0], ..Placement::IDENTITY },
    );
    a.set_placement(left).unwrap();
    b.set_placement(right).unwrap();
    let own_a = a.render_planes(&gpu, &avatar, &input(ds, &camera)).unwrap();
    let own_b = b.render_planes(&gpu, &avatar, &input(ds, &camera)).unwrap();
    let overlap = (0..n).filter(|&p| own_a.rgba[3 * n + p] > 0.0 && own_b.rgba[3 * n + p] > 0.0).count();
    let covered = |r: &avatar::RenderedPlanes| (0..n).filter(|&p| r.rgba[3 * n + p] > 0.5).count();
    assert!(covered(&own_a) > 20 && covered(&own_b) > 20, "a placed head left the view");
    assert_eq!(overlap, 0, "the two placed heads overlap; move them apart");
    let mut members =
        [Member { avatar: &avatar, renderer: &mut a, pose }, Member { avatar: &avatar, renderer: &mut b, pose }];
    let apart = scene.render(&gpu, &camera, &mut members).unwrap();
    let sum: Vec<f32> = (0..4 * n).map(|i| own_a.rgba[i] + own_b.rgba[i]).collect();
    assert_rel_l2("apart rgba", &apart.rgba, &sum, 1e-5);

    // Bad members are refused before anything is recorded.
    let mut small = Renderer::new(&gpu, &avatar, w - 1, h).unwrap();
    let mut rec = gpu.recorder().unwrap();
    let mut members = [Member { avatar: &avatar, renderer: &mut small, pose }];
    let e = scene.record(&mut rec, &camera, &mut members).unwrap_err().to_string();
    assert!(e.contains("scene member 0") && e.contains("renderer is"), "{e}");
    let e = Scene::new(&gpu, w, h, 0, 8.0, [0.0; 3]).unwrap_err().to_string();
    assert!(e.contains("0 Gaussians"), "{e}");
    // Past the device's buffer limits: refused before anything is allocated.
    let side = (((gpu.caps().max_storage_buffer_range / 12) as f64).sqrt() as u32 + 1).min(avatar::MAX_IMAGE_SIDE);
    if 12 * u64::from(side) * u64::from(side) > gpu.caps().max_storage_buffer_range {
        let e = Scene::new(&gpu, side, side, 10, 8.0, [0.0; 3]).unwrap_err().to_string();
        assert!(e.contains("maxStorageBufferRange"), "{e}");
        let e = Renderer::new(&gpu, &avatar, side, side).unwrap_err().to_string();
        assert!(e.contains("maxStorageBufferRange"), "{e}");
    }
}

#[test]
fn a_renderer_larger_than_the_training_images_starts_with_bins_for_its_size() {
    let gpu = gpu();
    let (ds, file) = fixture();
    // Bins just large enough at the training size (this avatar needs 1.55 intersections per
    // Gaussian there, and 4.2 at eight times the resolution).
    let mut file = file.clone();
    file.config.intersections_per_gaussian = 1.6;
    let avatar = Avatar::from_file(&gpu, file.clone()).unwrap();
    let c = file.training_camera(&ds.cameras[0].id).unwrap();
    let k = 8;
    let big = Camera {
        width: c.width * k,
        height: c.height * k,
        fx: c.fx * k as f32,
        fy: c.fy * k as f32,
        cx: c.cx * k as f32,
        cy: c.cy * k as f32,
        ..c.clone()
    };
    let mut r = Renderer::new(&gpu, &avatar, big.width, big.height).unwrap();
    let mut rec = gpu.recorder().unwrap();
    r.record(&mut rec, &avatar, &input(ds, &big)).unwrap();
    gpu.submit(rec).unwrap().wait().unwrap();
    let total = gpu.download(&r.forward().b.frame.bins.intersections).unwrap()[0];
    assert!(
        total as f32 > 1.6 * avatar.gaussians() as f32,
        "{total} intersections: the big frame would fit the training-size bins, so this shows nothing"
    );
    assert!(r.finish(&gpu).unwrap(), "the first frame at {}×{} overflowed its bins", big.width, big.height);
}
