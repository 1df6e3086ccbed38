//! The avatar file and the forward-only runtime on a tiny trained run (validation layer on):
//! `texavatars export --avatar` writes a file holding the checkpoint's parameters and the
//! dataset's template bit for bit; `avatar::Renderer` renders every (frame, camera) tried to
//! exactly `Trainer::render`'s floats, in less GPU memory than the trainer; truncated,
//! corrupt, wrong-version, misshapen, non-finite and foreign-tensor files are refused naming
//! the problem; bad frame inputs and sizes are refused before anything is recorded.

mod common;

use common::{s, stderr, texavatars};

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use avatar::camera::Camera;
use avatar::file::AvatarFile;
use avatar::{Avatar, AvatarError, FrameInput, Renderer};
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

#[path = "../../avatar/examples/embed_avatar.rs"]
mod embed_avatar;

/// The tiny dataset trained for 3 iterations of the small preset and exported (into a
/// directory the export makes), once per test binary: `(run, avatar file)`.
fn exported() -> (&'static Path, &'static Path) {
    common::exported("avatar-run", "out/avatar.safetensors")
}

fn frame_input<'a>(ds: &'a texavatars::dataset::Dataset, f: usize, camera: &'a Camera) -> FrameInput<'a> {
    texavatars::play::frame_input(&ds.frames[f], camera)
}

/// The runtime's image of frame `timestep` from training camera `id`, which must not be constant
/// and must be `Trainer::render`'s floats bit for bit (`what` names the case in a failure).
fn renders_as_trainer(
    gpu: &engine::Context,
    (avatar, renderer): (&Avatar, &mut Renderer),
    (ds, t): (&texavatars::dataset::Dataset, &mut texavatars::train::Trainer),
    (timestep, id): (u32, &str),
    what: &str,
) -> Vec<f32> {
    let (f, c) = (ds.frame_index(timestep).unwrap(), ds.camera_index(id).unwrap());
    let camera = avatar.file().training_camera(id).unwrap();
    let image = renderer.render(gpu, avatar, &frame_input(ds, f, &camera)).unwrap();
    let expected = t.render(gpu, f, c).unwrap();
    assert!(image.iter().any(|&v| v != image[0]), "{what}: a constant image");
    assert!(
        image.iter().map(|x| x.to_bits()).eq(expected.iter().map(|x| x.to_bits())),
        "{what}: the runtime's image differs from Trainer::render"
    );
    image
}

#[test]
fn the_runtime_renders_what_the_trainer_renders() {
    let (run, path) = exported();
    let gpu = texavatars_tests::gpu();
    let before_trainer = gpu.allocated_bytes();
    let (ds, mut t, checkpoint) =
        texavatars::train::snapshot::trainer_from_run(&gpu, run, None, &mut texavatars::progress::Silent).unwrap();
    let trainer_bytes = gpu.allocated_bytes() - before_trainer;

    // The file holds the checkpoint's parameters and the dataset's template exactly.
    let file = AvatarFile::read(path).unwrap();
    let c = texavatars::checkpoint::Checkpoint::read(&checkpoint).unwrap();
    let params = c.f32s("params", t.model.len(), &checkpoint).unwrap();
    assert!(file.params.iter().map(|x| x.to_bits()).eq(params.iter().map(|x| x.to_bits())), "parameters");
    assert_eq!((&file.template, file.background, &file.cameras), (&ds.template, ds.background, &ds.cameras));
    assert_eq!((file.iteration, file.downscale, &file.config), (3, t.cfg.downscale, &t.cfg.forward_config()));

    let before_runtime = gpu.allocated_bytes();
    let avatar = Avatar::load(&gpu, path).unwrap();
    let (w, h) = avatar.file().training_size().unwrap();
    assert_eq!((w, h), t.data.size);
    let mut renderer = Renderer::new(&gpu, &avatar, w, h).unwrap();
    let runtime_bytes = gpu.allocated_bytes() - before_runtime;
    assert!(
        runtime_bytes < trainer_bytes / 2,
        "the runtime holds {runtime_bytes} bytes, the trainer {trainer_bytes}: no optimizer, targets or adjoints"
    );

    let mut images = Vec::new();
    for (timestep, id) in [(1, "cam03"), (0, "cam03"), (2, ds.cameras[0].id.as_str())] {
        let what = format!("t{timestep} {id}");
        images.push(renders_as_trainer(&gpu, (&avatar, &mut renderer), (&ds, &mut t), (timestep, id), &what));
    }
    assert_ne!(images[0], images[1], "frames of other expressions rendered alike");
}

/// The ablation switches travel in the file and the runtime follows them: an avatar trained with
/// local-UV sampling, scaled-rotation frames and no emotion code renders what its trainer renders.
#[test]
fn an_ablation_avatar_renders_what_its_trainer_renders() {
    let config = r#"{"sampling": "local_uv", "deformation": "scaled_rotation", "emotion_code": false}"#;
    let (_, run, file) = trained_with("ablation-avatar", config);
    let gpu = texavatars_tests::gpu();
    let (ds, mut t, _) =
        texavatars::train::snapshot::trainer_from_run(&gpu, &run, None, &mut texavatars::progress::Silent).unwrap();
    let avatar = Avatar::load(&gpu, &file).unwrap();
    assert_eq!(
        avatar.file().config.switches(),
        "sampling = local_uv, deformation = scaled_rotation, emotion_code = false"
    );
    let (w, h) = avatar.file().training_size().unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, w, h).unwrap();
    renders_as_trainer(&gpu, (&avatar, &mut renderer), (&ds, &mut t), (1, "cam03"), "the ablation avatar");
}

/// The antialiasing travels in the file too: an avatar trained with `antialias = "mip2d"` or
/// `"mip"` renders what its trainer renders, its parameters rendered without the filter look
/// otherwise (the filter is applied, not only recorded), and a scene splats it only once set to
/// the same filter; a `mip` file without the 3D filter's cameras is refused naming the field.
#[test]
fn an_antialiased_avatar_renders_what_its_trainer_renders() {
    for (mode, antialias) in [("mip2d", avatar::model::Antialias::Mip2d), ("mip", avatar::model::Antialias::Mip)] {
        renders_as_trainer_with(mode, antialias);
    }
}

/// The tiny dataset trained for 2 iterations of the small preset with `config` laid over it, and
/// exported: `(scratch directory, run, avatar file)`.
fn trained_with(name: &str, config: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = common::scratch(name);
    let (run, file, config_file) = (dir.join("run"), dir.join("avatar.safetensors"), dir.join("config.json"));
    std::fs::write(&config_file, config).unwrap();
    let data = s(common::tiny_dataset());
    let args = ["train", "--data", data, "--out", s(&run), "--preset", "small", "--config", s(&config_file)];
    let o = texavatars(&[&args[..], &["--iterations", "2", "--eval-views", "1"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let o = texavatars(&["export", "--run", s(&run), "--avatar", s(&file)]);
    assert!(o.status.success(), "{}", stderr(&o));
    (dir, run, file)
}

fn renders_as_trainer_with(mode: &str, antialias: avatar::model::Antialias) {
    let (dir, run, file) =
        trained_with(&format!("antialiased-avatar-{mode}"), &format!(r#"{{"antialias": "{mode}"}}"#));
    let gpu = texavatars_tests::gpu();
    let (ds, mut t, _) =
        texavatars::train::snapshot::trainer_from_run(&gpu, &run, None, &mut texavatars::progress::Silent).unwrap();
    let avatar = Avatar::load(&gpu, &file).unwrap();
    let switches = avatar.file().config.switches();
    assert!(switches.ends_with(&format!("emotion_code = true, antialias = {mode}")), "{switches}");
    let train: Vec<String> = ds.splits.train.cameras.clone();
    let held_out = ds.splits.novel_view.cameras.clone();
    match antialias {
        avatar::model::Antialias::Mip => {
            let ids = avatar.file().filter_cameras.clone().unwrap();
            assert!(ids.iter().all(|id| train.contains(id)) && !ids.iter().any(|id| held_out.contains(id)), "{ids:?}");
        }
        _ => assert_eq!(avatar.file().filter_cameras, None),
    }
    let (w, h) = avatar.file().training_size().unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, w, h).unwrap();
    let (t1, id) = (ds.frame_index(1).unwrap(), "cam03");
    let what = format!("the {mode} avatar");
    let filtered = renders_as_trainer(&gpu, (&avatar, &mut renderer), (&ds, &mut t), (1, id), &what);

    let mut classic_file = avatar.file().clone();
    (classic_file.config.antialias, classic_file.filter_cameras) = (avatar::model::Antialias::None, None);
    let classic = Avatar::from_file(&gpu, classic_file.clone()).unwrap();
    let camera = avatar.file().training_camera(id).unwrap();
    let mut classic_renderer = Renderer::new(&gpu, &classic, w, h).unwrap();
    let unfiltered = classic_renderer.render(&gpu, &classic, &frame_input(&ds, t1, &camera)).unwrap();
    let changed = filtered.iter().zip(&unfiltered).filter(|(a, b)| a != b).count();
    assert!(
        changed > filtered.len() / 10,
        "{mode}: only {changed} of {} values changed without the filter",
        filtered.len()
    );

    let mut scene = avatar::Scene::new(&gpu, w, h, avatar.gaussians(), 8.0, avatar.file().background).unwrap();
    let fr = &ds.frames[t1];
    let pose = avatar::Pose::Tracked {
        vertices: &fr.vertices,
        expression: &fr.expression,
        pose: &fr.pose,
        emotion: &fr.emotion,
    };
    let mut members = [avatar::Member { avatar: &avatar, renderer: &mut renderer, pose }];
    let e = scene.render(&gpu, &camera, &mut members).unwrap_err();
    assert!(e.to_string().contains(&format!("trained with antialias = {mode}, this scene splats with none")), "{e}");
    scene.set_antialias(&gpu, antialias).unwrap();
    let planes = scene.render(&gpu, &camera, &mut members).unwrap();
    assert!(
        planes.image.iter().map(|x| x.to_bits()).eq(filtered.iter().map(|x| x.to_bits())),
        "{mode}: the antialiased scene's image differs from the avatar's own"
    );
    if antialias.filter3d() {
        // A `mip` file that lost the 3D filter's cameras, and a classic one that names some.
        let mut lost = avatar.file().clone();
        lost.filter_cameras = None;
        let path = dir.join("lost.safetensors");
        lost.write(&path).unwrap();
        let e = AvatarFile::read(&path).unwrap_err().to_string();
        assert!(e.contains("filter_cameras") && e.contains("missing"), "{e}");
        classic_file.filter_cameras = Some(vec![id.to_string()]);
        classic_file.write(&path).unwrap();
        let e = AvatarFile::read(&path).unwrap_err().to_string();
        assert!(e.contains("filter_cameras") && e.contains("antialias is not"), "{e}");
    }
}

#[test]
fn bad_frame_inputs_and_sizes_are_refused_before_recording() {
    let (_, path) = exported();
    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, path).unwrap();
    let (w, h) = avatar.file().training_size().unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, w, h).unwrap();
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let camera = avatar.file().training_camera(&ds.cameras[0].id).unwrap();
    let good = frame_input(&ds, 0, &camera);
    let mut refused = |input: &FrameInput<'_>, needle: &str| {
        let mut rec = gpu.recorder().unwrap();
        let e = renderer.record(&mut rec, &avatar, input).unwrap_err();
        assert!(matches!(e, AvatarError::Input(_)) && e.to_string().contains(needle), "{needle}: {e}");
        assert_eq!(rec.dispatch_count(), 0, "{needle}: something was recorded");
    };
    let short = &good.vertices[1..];
    refused(&FrameInput { vertices: short, ..good }, "vertices; the avatar's template has");
    let mut nan = good.vertices.to_vec();
    nan[5][1] = f32::NAN;
    refused(&FrameInput { vertices: &nan, ..good }, "vertex 5 is not finite");
    let inf = [0.0, f32::INFINITY];
    refused(&FrameInput { pose: &inf, ..good }, "pose[1] is not finite");
    let long = vec![0.0; 101];
    refused(&FrameInput { expression: &long, ..good }, "the expression code has 101 values");
    for (edit, needle) in [
        (Box::new(|c: &mut Camera| c.fx = 0.0) as Box<dyn Fn(&mut Camera)>, "must be finite and positive"),
        (Box::new(|c: &mut Camera| c.fy = -3.0), "must be finite and positive"),
        (Box::new(|c: &mut Camera| c.world_to_camera[1][3] = f32::NAN), "must be finite"),
        (Box::new(|c: &mut Camera| c.width += 1), "this renderer renders"),
    ] {
        let mut bad = camera.clone();
        edit(&mut bad);
        refused(&FrameInput { camera: &bad, ..good }, needle);
    }
    let mut rec = gpu.recorder().unwrap();
    renderer.record(&mut rec, &avatar, &good).unwrap();
    assert!(rec.dispatch_count() > 0);
    // One frame in flight: the next record waits for finish, after the submission.
    let mut second = gpu.recorder().unwrap();
    let e = renderer.record(&mut second, &avatar, &good).unwrap_err();
    assert!(e.to_string().contains("not finished: call Renderer::finish"), "{e}");
    assert_eq!(second.dispatch_count(), 0);
    gpu.submit(rec).unwrap().wait().unwrap();
    assert!(renderer.finish(&gpu).unwrap());
    renderer.record(&mut second, &avatar, &good).unwrap();
    gpu.submit(second).unwrap().wait().unwrap();
    renderer.finish(&gpu).unwrap();
    for (w, h) in [(0, 16), (16, 0), (9000, 16)] {
        let e = Renderer::new(&gpu, &avatar, w, h).unwrap_err();
        assert!(e.to_string().contains("each side must lie in"), "{w}×{h}: {e}");
    }
}

/// Tensors by name: dtype, shape, bytes.
type Tensors = BTreeMap<String, (Dtype, Vec<usize>, Vec<u8>)>;

/// The file's tensors and metadata, to be edited and written back.
fn parts(bytes: &[u8]) -> (Tensors, HashMap<String, String>) {
    let st = SafeTensors::deserialize(bytes).unwrap();
    let tensors =
        st.tensors().into_iter().map(|(n, t)| (n, (t.dtype(), t.shape().to_vec(), t.data().to_vec()))).collect();
    let meta = SafeTensors::read_metadata(bytes).unwrap().1.metadata().clone().unwrap();
    (tensors, meta)
}

/// Serializes edited parts; `fix_crc` recomputes the documented checksum (CRC-32 over each
/// tensor's name and bytes in name order) so the edit itself is what the reader sees.
fn assemble(tensors: &Tensors, mut meta: HashMap<String, String>, fix_crc: bool) -> Vec<u8> {
    if fix_crc {
        let mut crc = crc32fast::Hasher::new();
        for (name, (_, _, bytes)) in tensors {
            crc.update(name.as_bytes());
            crc.update(bytes);
        }
        meta.insert("data_crc32".into(), format!("{:08x}", crc.finalize()));
    }
    let views = tensors.iter().map(|(n, (d, s, b))| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()));
    safetensors::serialize(views, &Some(meta)).unwrap()
}

#[test]
fn damaged_and_foreign_files_are_refused_naming_the_problem() {
    let (_, path) = exported();
    let bytes = std::fs::read(path).unwrap();
    let read = |b: &[u8]| AvatarFile::from_bytes(b, Path::new("edited.safetensors")).unwrap_err().to_string();
    // A round trip through the parts changes nothing the reader checks.
    let (tensors, meta) = parts(&bytes);
    let same = AvatarFile::from_bytes(&assemble(&tensors, meta.clone(), false), Path::new("same")).unwrap();
    assert_eq!(same, AvatarFile::read(path).unwrap());

    let e = read(&bytes[..bytes.len() - 100]);
    assert!(e.contains("edited.safetensors: not a readable avatar file"), "truncated: {e}");
    let e = read(b"not a safetensors file at all");
    assert!(e.contains("not a readable avatar file"), "garbage: {e}");
    let mut flipped = bytes.clone();
    let last = flipped.len() - 7;
    flipped[last] ^= 0x40;
    let e = read(&flipped);
    assert!(e.contains("corrupt tensor data: CRC-32"), "flipped bit: {e}");

    let mut m = meta.clone();
    m.insert("version".into(), "7".into());
    let e = read(&assemble(&tensors, m, false));
    assert!(e.contains("avatar format version 7; this build reads version 1"), "{e}");
    let mut m = meta.clone();
    m.insert("format".into(), "something-else".into());
    assert!(read(&assemble(&tensors, m, false)).contains("metadata field `format`"));
    let mut m = meta.clone();
    m.remove("cameras");
    assert!(read(&assemble(&tensors, m, false)).contains("metadata field `cameras`: missing"));
    let mut m = meta.clone();
    m.insert("forward_config".into(), m["forward_config"].replace("\"g\":", "\"g\":1,\"gg\":"));
    let e = read(&assemble(&tensors, m, false));
    assert!(e.contains("metadata field `forward_config`"), "{e}");

    // Shape, values and names, with the checksum made to match the edit.
    let weight = tensors.keys().find(|k| k.starts_with("decoder.") && k.ends_with(".weight")).unwrap().clone();
    let mut t = tensors.clone();
    let entry = t.get_mut(&weight).unwrap();
    entry.1 = vec![entry.1.iter().product()];
    let e = read(&assemble(&t, meta.clone(), true));
    assert!(e.contains(&format!("tensor `{weight}`: shape")), "{e}");
    let mut t = tensors.clone();
    t.get_mut("template.vertices").unwrap().2[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
    let e = read(&assemble(&t, meta.clone(), true));
    assert!(e.contains("tensor `template.vertices`: element 2 is NaN"), "{e}");
    let mut t = tensors.clone();
    t.get_mut("template.faces").unwrap().2[0..4].copy_from_slice(&1_000_000i32.to_le_bytes());
    let e = read(&assemble(&t, meta.clone(), true));
    assert!(e.contains("tensor `template.faces`: element 0 is 1000000, outside 0.."), "{e}");
    let mut t = tensors.clone();
    t.remove("background");
    assert!(read(&assemble(&t, meta.clone(), true)).contains("tensor `background`: missing"));
    let mut t = tensors.clone();
    t.insert("decoder.extra.weight".into(), (Dtype::F32, vec![1], vec![0; 4]));
    assert!(read(&assemble(&t, meta.clone(), true)).contains("tensor `decoder.extra.weight`: is not part of"));
    let mut t = tensors.clone();
    t.get_mut("uv.sample_points").unwrap().2[0] ^= 1;
    let e = read(&assemble(&t, meta, true));
    assert!(e.contains("tensor `uv.sample_points`"), "{e}");

    // Writing replaces a file only with a complete one, and never leaves a temporary beside it.
    let dir = common::scratch("avatar-write");
    let out = dir.join("a.safetensors");
    std::fs::write(&out, b"old").unwrap();
    same.write(&out).unwrap();
    assert!(std::fs::read(&out).unwrap() == same.to_bytes(), "the written bytes");
    assert!(same.to_bytes() == bytes, "the same avatar gives the same bytes");
    assert_eq!(common::files(&dir), [PathBuf::from("a.safetensors")]);
    assert_eq!(AvatarFile::read(&out).unwrap(), same);
}

#[test]
fn export_refuses_a_run_without_a_checkpoint_and_writes_nothing() {
    let dir = common::scratch("avatar-empty-run");
    let out = dir.join("a.safetensors");
    let o = texavatars(&["export", "--run", s(&dir), "--avatar", s(&out)]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no checkpoint in run directory"), "{}", stderr(&o));
    assert!(!out.exists());
    let o = texavatars(&["export", "--run", s(&dir)]);
    assert!(!o.status.success(), "export without --avatar or --out");
}

#[test]
fn play_renders_the_pngs_render_writes_and_checks_before_writing() {
    let (run, path) = exported();
    let dir = common::scratch("avatar-play");
    let data = common::tiny_dataset();
    let (played, rendered) = (dir.join("played"), dir.join("rendered"));
    let o = texavatars(&[
        "play",
        "--avatar",
        s(path),
        "--drive",
        s(data),
        "--frames",
        "0-1",
        "--camera",
        "cam03,cam00",
        "--out",
        s(&played),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("wrote 4 images (2 frames x 2 cameras: cam03, cam00)"), "{}", stderr(&o));
    let o =
        texavatars(&["render", "--run", s(run), "--frames", "0-1", "--camera", "cam03,cam00", "--out", s(&rendered)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let names = common::files(&played);
    assert_eq!(names.len(), 4);
    assert_eq!(names, common::files(&rendered));
    for name in &names {
        let (a, b) = (std::fs::read(played.join(name)).unwrap(), std::fs::read(rendered.join(name)).unwrap());
        assert!(a == b, "{}: play and render wrote different PNGs", name.display());
    }

    // Refused before anything is written.
    let none = dir.join("none");
    for (drive, args, needle) in [
        (data, vec!["--camera", "nope"], "the avatar has no camera \"nope\" (its cameras: cam00"),
        (data, vec!["--frames", "0,99"], "99"),
        (path, vec![], "a FLAME-parameter sequence drives through a FLAME model file: pass --flame MODEL"),
    ] {
        let mut all = vec!["play", "--avatar", s(path), "--drive", s(drive), "--out", s(&none)];
        all.extend(args);
        let o = texavatars(&all);
        assert!(!o.status.success(), "{all:?}");
        assert!(stderr(&o).contains(needle), "{all:?}: {}", stderr(&o));
        assert!(!none.exists(), "{all:?} wrote something");
    }
}

#[test]
fn a_host_that_owns_its_device_renders_the_avatar_into_its_image() {
    let (_, path) = exported();
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let file = AvatarFile::read(path).unwrap();
    let camera = file.training_camera("cam03").unwrap();
    let input = frame_input(&ds, ds.frame_index(1).unwrap(), &camera);
    let pixels = embed_avatar::run(path, &input).expect("embedding example");
    // The same frame in the engine's own submission, on the test context (validation on).
    let gpu = texavatars_tests::gpu();
    let avatar = Avatar::load(&gpu, path).unwrap();
    let mut renderer = Renderer::new(&gpu, &avatar, camera.width, camera.height).unwrap();
    let expected = renderer.render(&gpu, &avatar, &input).unwrap();
    assert_eq!(pixels.len(), expected.len());
    assert!(pixels.iter().any(|&v| v != pixels[0]), "a constant image");
    assert!(
        pixels.iter().map(|x| x.to_bits()).eq(expected.iter().map(|x| x.to_bits())),
        "the host's image differs from the runtime's own render"
    );
}
