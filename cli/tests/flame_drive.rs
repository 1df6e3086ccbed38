//! Expression transfer by FLAME parameters (validation layer on): a tiny trained run, a random
//! FLAME-structured model on its template (FLAME itself is licence-gated), the avatar's
//! identity (shape A) in a copy of its dataset and in the exported avatar file, and a driver
//! whose meshes are FLAME fits of another identity (shape B).
//!
//! The GPU skinning gives the float64 CPU LBS of the *avatar's* shape with the driver's
//! parameters (within the float32 tolerance of the reference README), far from the driver's
//! own meshes; a driven frame renders exactly as its skinned mesh does; `play` takes a FLAME
//! sequence file and `render --drive --flame` transfers, each saying which mode ran, and their
//! PNGs agree byte for byte; bad sequences, missing identities and foreign models are refused
//! naming the problem.

mod common;
#[path = "common/flame_skinning.rs"]
mod flame_skinning;
#[path = "../../trainer/tests/flame_support/mod.rs"]
mod flame_support;

use common::{s, stderr, texavatars};
use flame_skinning::skinning;
use flame_support::{npy_bytes, npz_bytes, safetensors_bytes, Arr, Rng};

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use avatar::{Avatar, DrivenInput, FlameDrive, FrameInput, Renderer};
use texavatars::dataset::{self, Dataset, LoadOptions};
use texavatars::flame::{FlameFile, FlameFrame, FlameIdentity};

const N_SHAPE: usize = 10;
const N_EXPR: usize = 100;

struct Fixture {
    dir: PathBuf,
    run: PathBuf,
    /// The run's dataset with identity A added (meshes and images unchanged).
    data: PathBuf,
    model: PathBuf,
    avatar: PathBuf,
    /// Shape B's FLAME fits of the tiny dataset's codes, with per-frame translations.
    driver: PathBuf,
    id_a: FlameIdentity,
    /// Template vertex `j` is model vertex `order[j]`.
    order: Vec<usize>,
}

/// A FLAME-structured model (5 joints, the shapes FLAME's arrays have) on `template`, its
/// vertices in another order than the template's, as FLAME's own order differs from the
/// first-use numbering the dataset loader gives. Returns that order: template vertex `j` is
/// model vertex `order[j]`.
fn write_model(template: &avatar::template::Template, path: &Path) -> Vec<usize> {
    let nv = template.positions.len();
    let mut rng = Rng::new(5);
    let mut order: Vec<usize> = (0..nv).collect();
    for i in (1..nv).rev() {
        order.swap(i, ((rng.next() + 1.0) * 0.5 * (i + 1) as f64) as usize % (i + 1));
    }
    let mut v_template = vec![0.0; 3 * nv];
    for (j, p) in template.positions.iter().enumerate() {
        for c in 0..3 {
            v_template[3 * order[j] + c] = f64::from(p[c]);
        }
    }
    let (j_regressor, weights) = skinning(nv, || rng.next());
    let faces: Vec<i32> = template.faces.iter().flatten().map(|&i| order[i as usize] as i32).collect();
    let arrays = vec![
        ("v_template", Arr::F64(vec![nv, 3], v_template)),
        ("shapedirs", Arr::F64(vec![nv, 3, N_SHAPE + N_EXPR], rng.vec(nv * 3 * (N_SHAPE + N_EXPR), 2e-3))),
        ("posedirs", Arr::F64(vec![36, nv * 3], rng.vec(36 * nv * 3, 1e-2))),
        ("J_regressor", Arr::F64(vec![5, nv], j_regressor)),
        ("weights", Arr::F64(vec![nv, 5], weights)),
        ("faces", Arr::I32(vec![faces.len() / 3, 3], faces)),
    ];
    std::fs::write(path, safetensors_bytes(&arrays, &[("n_shape", &N_SHAPE.to_string())])).unwrap();
    order
}

/// The arguments of a `play` of `avatar` by the FLAME parameters of `seq` through `model`, seen
/// by cam03, then `extra`.
fn flame_play<'a>(avatar: &'a str, seq: &'a str, model: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["play", "--avatar", avatar, "--drive", seq, "--flame", model, "--camera", "cam03"];
    args.extend_from_slice(extra);
    args
}

/// The model-ordered `vertices` in the template's order.
fn in_template_order(vertices: &[[f64; 3]], order: &[usize]) -> Vec<[f64; 3]> {
    order.iter().map(|&v| vertices[v]).collect()
}

fn identity(seed: u64, nv: usize) -> FlameIdentity {
    let mut rng = Rng::new(seed);
    let shape = rng.vec(N_SHAPE, 3.0);
    FlameIdentity { shape, static_offset: Some((0..nv).map(|_| [rng.next() * 1e-3, rng.next() * 1e-3, 0.0]).collect()) }
}

fn translation(t: u32) -> [f64; 3] {
    [0.002 * f64::from(t), -0.001 * f64::from(t), 0.0]
}

fn fixture() -> &'static Fixture {
    static FIX: OnceLock<Fixture> = OnceLock::new();
    FIX.get_or_init(|| {
        let dir = common::scratch("flame-drive");
        let run = dir.join("run");
        common::train_tiny(&run);
        let tiny = dataset::load(common::tiny_dataset()).unwrap();
        let nv = tiny.template.positions.len();
        let model = dir.join("flame.safetensors");
        let order = write_model(&tiny.template, &model);
        let flame = FlameFile::load(&model).unwrap();

        let id_a = identity(1, nv);
        let mut with_a = tiny.clone();
        with_a.flame = Some(id_a.clone());
        with_a.frames.iter_mut().for_each(|f| f.translation = Some(translation(f.timestep)));
        let data = dir.join("data-a");
        dataset::write(&with_a, &data).unwrap();

        let id_b = identity(2, nv);
        let mut driver = tiny;
        driver.flame = Some(id_b.clone());
        for f in &mut driver.frames {
            f.translation = Some(translation(f.timestep + 7));
            let p = f.flame_frame().unwrap().with_identity(&id_b);
            let posed = in_template_order(&flame.model.lbs(&p).unwrap().vertices, &order);
            f.vertices = posed.iter().map(|v| v.map(|x| x as f32)).collect();
        }
        let driver_dir = dir.join("driver-b");
        dataset::write(&driver, &driver_dir).unwrap();

        let avatar = dir.join("avatar.safetensors");
        let o = texavatars(&["export", "--run", s(&run), "--data", s(&data), "--avatar", s(&avatar)]);
        assert!(o.status.success(), "{}", stderr(&o));
        Fixture { dir, run, data, model, avatar, driver: driver_dir, id_a, order }
    })
}

fn driver() -> Dataset {
    dataset::load_with(&fixture().driver, &LoadOptions { keep_images: false, threads: 0 }).unwrap()
}

#[test]
fn gpu_skinning_poses_the_avatars_own_shape_within_float32_tolerance() {
    let f = fixture();
    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, &f.avatar).unwrap();
    assert!(avatar.file().flame.as_ref() == Some(&f.id_a), "the file keeps the identity exactly (float64)");
    let flame = FlameFile::load(&f.model).unwrap();
    let drive = FlameDrive::new(&gpu, &avatar, &flame).unwrap();
    for fr in &driver().frames {
        let frame = fr.flame_frame().unwrap();
        let got = drive.skin(&gpu, &frame).unwrap();
        let want = in_template_order(&flame.model.lbs(&frame.with_identity(&f.id_a)).unwrap().vertices, &f.order);
        let (mut worst, mut from_driver) = (0.0f64, 0.0f64);
        for ((g, w), d) in got.iter().zip(&want).zip(&fr.vertices) {
            for c in 0..3 {
                let err = (f64::from(g[c]) - w[c]).abs();
                assert!(err <= 1e-5 + 1e-4 * w[c].abs(), "t{}: GPU {g:?} vs float64 {w:?}", fr.timestep);
                worst = worst.max(err);
                from_driver = from_driver.max((f64::from(d[c]) - w[c]).abs());
            }
        }
        assert!(from_driver > 1e3 * worst.max(1e-7), "t{}: the driver's own shape leaked in", fr.timestep);
    }
}

#[test]
fn a_driven_frame_renders_exactly_as_its_skinned_mesh() {
    let f = fixture();
    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, &f.avatar).unwrap();
    let drive = FlameDrive::new(&gpu, &avatar, &FlameFile::load(&f.model).unwrap()).unwrap();
    let camera = avatar.file().training_camera("cam03").unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, camera.width, camera.height).unwrap();
    let mut images = Vec::new();
    for fr in driver().frames.iter().take(2) {
        let frame = fr.flame_frame().unwrap();
        let driven = renderer.render_driven(
            &gpu,
            &avatar,
            &drive,
            &DrivenInput { flame: &frame, emotion: &[], camera: &camera },
        );
        let driven = driven.unwrap();
        let mesh = drive.skin(&gpu, &frame).unwrap();
        let expression: Vec<f32> = frame.expr.iter().map(|&x| x as f32).collect();
        let input = FrameInput {
            vertices: &mesh,
            expression: &expression,
            pose: &frame.pose_code(),
            emotion: &[],
            camera: &camera,
        };
        let tracked = renderer.render(&gpu, &avatar, &input).unwrap();
        assert!(driven.iter().any(|&v| v != driven[0]), "a constant image");
        assert!(driven.iter().map(|x| x.to_bits()).eq(tracked.iter().map(|x| x.to_bits())), "t{}", fr.timestep);
        images.push(driven);
    }
    assert_ne!(images[0], images[1], "two frames rendered alike");
}

/// The driver's frames as a FLAME sequence file (GaussianAvatars' `flame_param.npz` layout).
fn write_sequence(path: &Path, frames: &[FlameFrame], rotation_width: usize) {
    let t = frames.len();
    let rows = |get: &dyn Fn(&FlameFrame) -> Vec<f64>, w: usize| {
        Arr::F64(
            vec![t, w],
            frames
                .iter()
                .flat_map(|f| {
                    let mut r = get(f);
                    r.resize(w, 0.0);
                    r
                })
                .collect(),
        )
    };
    let expr = Arr::F32(
        vec![t, N_EXPR],
        frames.iter().flat_map(|f| (0..N_EXPR).map(|k| f.expr.get(k).copied().unwrap_or(0.0) as f32)).collect(),
    );
    let entries = vec![
        ("expr", npy_bytes(&expr)),
        ("rotation", npy_bytes(&rows(&|f| f.rotation.to_vec(), rotation_width))),
        ("neck_pose", npy_bytes(&rows(&|f| f.neck.to_vec(), 3))),
        ("jaw_pose", npy_bytes(&rows(&|f| f.jaw.to_vec(), 3))),
        ("eyes_pose", npy_bytes(&rows(&|f| f.eyes.to_vec(), 6))),
        ("translation", npy_bytes(&rows(&|f| f.translation.to_vec(), 3))),
        ("shape", npy_bytes(&Arr::F64(vec![N_SHAPE], vec![9.0; N_SHAPE]))),
    ];
    std::fs::write(path, npz_bytes(&entries, true)).unwrap();
}

/// The driver's FLAME parameters as a sequence file `name` in the fixture's directory.
fn driver_sequence(name: &str) -> PathBuf {
    let frames: Vec<FlameFrame> = driver().frames.iter().map(|fr| fr.flame_frame().unwrap()).collect();
    let seq = fixture().dir.join(name);
    write_sequence(&seq, &frames, 3);
    seq
}

fn png(dir: &Path, name: &str) -> Vec<u8> {
    std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
}

#[test]
fn play_and_render_drive_by_flame_parameters_and_say_which_mode_ran() {
    let f = fixture();
    let seq = driver_sequence("sequence.npz");
    let out = |name: &str| f.dir.join(name);
    let (a, m) = (s(&f.avatar), s(&f.model));
    // Runs a driving command; it must succeed and print `mode`.
    let drives = |args: &[&str], mode: &str| {
        let o = texavatars(args);
        assert!(o.status.success() && stderr(&o).contains(mode), "{args:?}: {}", stderr(&o));
    };

    drives(&flame_play(a, s(&seq), m, &["--frames", "1-2", "--out", s(&out("seq"))]), "driving mode: FLAME transfer");

    drives(&flame_play(a, s(&f.driver), m, &["--out", s(&out("ds"))]), "driving mode: FLAME transfer");
    drives(
        &["play", "--avatar", a, "--drive", s(&f.driver), "--camera", "cam03", "--out", s(&out("meshes"))],
        "tracked meshes, not FLAME transfer: both sides carry FLAME parameters; pass --flame",
    );

    let (r, d, drv) = (s(&f.run), s(&f.data), s(&f.driver));
    // `render --drive` of timestep 1 seen by cam03 into `to`, then `extra` (the model or nothing).
    let render = |extra: &[&str], to: &str, mode: &str| {
        let mut args = vec!["render", "--run", r, "--data", d, "--drive", drv, "--camera", "cam03", "--frames", "1"];
        args.extend_from_slice(&["--out", to]);
        args.extend_from_slice(extra);
        drives(&args, mode);
    };
    render(&["--flame", m], s(&out("render")), "driving mode: FLAME transfer");
    render(&[], s(&out("render-meshes")), "driving mode: tracked meshes");

    // The driver's timesteps are 0..5, the sequence's rows too: one pose, four ways to it.
    let name = "t0001_cam03.png";
    let transfer = png(&out("seq"), name);
    assert_eq!(png(&out("ds"), name), transfer, "sequence file and dataset transfer differ");
    assert_eq!(png(&out("render"), name), transfer, "render --drive --flame and play differ");
    assert_ne!(png(&out("meshes"), name), transfer, "the driver's shape B rendered like the avatar's shape A");
    assert_eq!(png(&out("render-meshes"), name), png(&out("meshes"), name));
    assert!(!out("seq").join("t0000_cam03.png").exists(), "--frames 1-2 played timestep 0");
}

#[test]
fn the_viewer_plays_a_flame_sequence_and_its_sliders_move_the_mesh() {
    use common::view::{assert_presented, difference, screenshot, view, Xvfb};
    let f = fixture();
    let seq = driver_sequence("view-sequence.npz");
    let (a, m) = (s(&f.avatar), s(&f.model));
    let x = Xvfb::start();
    let shot = |name: &str, extra: &[&str]| {
        let path = f.dir.join(format!("{name}.png"));
        let mut args = vec!["--avatar", a, "--flame", m, "--camera", "cam03", "--hide-ui", "--frames", "2"];
        args.extend(["--screenshot", s(&path)]);
        args.extend(extra);
        let o = view(Some(&x.display), &args);
        assert!(o.status.success(), "view {extra:?}: {}", stderr(&o));
        screenshot(&path)
    };
    // Playback of a FLAME-parameter file: the presented frame is `play`'s.
    let played = f.dir.join("view-play");
    let o = texavatars(&flame_play(a, s(&seq), m, &["--out", s(&played)]));
    assert!(o.status.success(), "{}", stderr(&o));
    let viewed = shot("view-seq", &["--drive", s(&seq), "--frame", "1", "--paused"]);
    assert_presented(&viewed, &screenshot(&played.join("t0001_cam03.png")));
    // Without a sequence the FLAME head starts neutral; a held slider pose is the runtime's render
    // of the neutral frame with those parameters: the sliders set FLAME's, and the mesh moves.
    let posed = shot("view-posed", &["--pose", "psi0=2,jaw_open=0.5,neck_yaw=0.3"]);
    let neutral = shot("view-neutral", &["--pose", "neutral"]);
    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, &f.avatar).unwrap();
    let drive = FlameDrive::new(&gpu, &avatar, &FlameFile::load(&f.model).unwrap()).unwrap();
    let camera = avatar.file().training_camera("cam03").unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, camera.width, camera.height).unwrap();
    let mut expr = vec![0.0; 10];
    expr[0] = 2.0;
    let frame = FlameFrame { expr, jaw: [0.5, 0.0, 0.0], neck: [0.0, 0.3, 0.0], ..FlameFrame::default() };
    let input = DrivenInput { flame: &frame, emotion: &[], camera: &camera };
    let image = renderer.render_driven(&gpu, &avatar, &drive, &input).unwrap();
    let (w, h) = (camera.width, camera.height);
    let rgb = texavatars::model::views::rgb8_from_planar(&image, w as usize, h as usize);
    assert_presented(&posed, &image::RgbImage::from_raw(w, h, rgb).unwrap());
    let (moved, _) = difference(&posed, &neutral);
    assert!(moved * 20 > posed.as_raw().len(), "the pose changed only {moved} bytes");
}

#[test]
fn bad_sequences_missing_identities_and_foreign_models_are_refused() {
    let f = fixture();
    let frames: Vec<FlameFrame> = driver().frames.iter().map(|fr| fr.flame_frame().unwrap()).collect();
    let (a, m) = (s(&f.avatar), s(&f.model));
    let play = |drive: &Path, flame: Option<&str>, avatar: &str| {
        let out = f.dir.join("refused");
        let mut args = vec!["play", "--avatar", avatar, "--drive", s(drive), "--out", s(&out)];
        args.extend(flame.map(|m| ["--flame", m]).into_iter().flatten());
        let o = texavatars(&args);
        assert!(!o.status.success());
        assert!(!out.exists(), "a refused play wrote {}", out.display());
        stderr(&o)
    };
    let bad = f.dir.join("bad-sequence.npz");
    write_sequence(&bad, &frames, 4);
    let e = play(&bad, Some(m), a);
    assert!(e.contains("array `rotation` has shape [5, 4], expected [T, 3]"), "{e}");
    let good = f.dir.join("good-sequence.npz");
    write_sequence(&good, &frames, 3);
    let e = play(&good, None, a);
    assert!(e.contains("pass --flame MODEL"), "{e}");

    // The plain tiny avatar (its dataset has no identity) cannot be posed by FLAME.
    let plain = f.dir.join("plain.safetensors");
    let o = texavatars(&["export", "--run", s(&f.run), "--avatar", s(&plain)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = play(&good, Some(m), s(&plain));
    assert!(e.contains("this avatar has no FLAME identity"), "{e}");

    // A model of another topology.
    let other = f.dir.join("other-model.safetensors");
    flame_support::TestModel::new(3, 4, 5, N_SHAPE, N_EXPR).write(&other);
    let e = play(&good, Some(s(&other)), a);
    assert!(e.contains("has 20 vertices; the avatar's template has"), "{e}");

    // Dataset v1: a translation needs the identity, and every frame needs one with it.
    let manifest = f.data.join("dataset.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let broken = f.dir.join("broken-data");
    common::copy_dir(&f.data, &broken);
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["frames"][2].as_object_mut().unwrap().remove("translation");
    json["flame"]["shape"][3] = serde_json::json!(null);
    std::fs::write(broken.join("dataset.json"), json.to_string()).unwrap();
    let e = dataset::load(&broken).unwrap_err().to_string();
    assert!(e.contains("invalid manifest"), "{e}");
    json["flame"]["shape"][3] = serde_json::json!(0.5);
    std::fs::write(broken.join("dataset.json"), json.to_string()).unwrap();
    let e = dataset::load(&broken).unwrap_err().to_string();
    assert!(e.contains("frame 2: has no `translation`"), "{e}");
    json.as_object_mut().unwrap().remove("flame");
    std::fs::write(broken.join("dataset.json"), json.to_string()).unwrap();
    let e = dataset::load(&broken).unwrap_err().to_string();
    assert!(e.contains("has a `translation` but the manifest has no `flame` identity"), "{e}");
}
