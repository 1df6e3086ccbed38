//! `import nersemble` on a small synthetic GaussianAvatars/VHAP export written here (two
//! cameras, three timesteps, a random FLAME-structured model): camera conversion, meshes,
//! codes, images and splits of the result as the project's own loader reads it, and a
//! clear error (naming the file) for each kind of malformed export, with nothing written.

#[path = "../../trainer/tests/flame_support/mod.rs"]
mod flame_support;

use flame_support::{npy_bytes, npz_bytes, safetensors_bytes, scratch, Arr, Rng, TestModel};
use glam::Vec3;
use std::path::{Path, PathBuf};
use texavatars::camera::Camera;
use texavatars::dataset;
use texavatars::flame::{FlameFile, FlameParams};
use texavatars::import::{import_nersemble, NersembleOptions};

const W: u32 = 64;
const H: u32 = 48;

/// Ground truth in the project's convention (OpenCV, world-to-camera). The principal
/// points are far from the image centre so that a missing `cy` flip cannot go unnoticed.
fn true_cameras() -> Vec<Camera> {
    vec![
        Camera::look_at("222200037", W, H, 80.0, 82.0, 30.5, 15.25, Vec3::new(0.1, 0.05, 1.0), Vec3::ZERO, Vec3::Y),
        Camera::look_at(
            "cam01",
            W,
            H,
            75.0,
            75.0,
            35.0,
            31.0,
            Vec3::new(-0.4, -0.1, 0.9),
            Vec3::new(0.0, 0.02, 0.0),
            Vec3::Y,
        ),
    ]
}

/// Camera-to-world in OpenGL axes, as the export stores it.
fn c2w_opengl(c: &Camera) -> [[f64; 4]; 4] {
    let m = c.world_to_camera.map(|r| r.map(f64::from));
    let mut out = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            // Rᵀ, with the y and z camera axes flipped (OpenCV → OpenGL).
            out[i][j] = m[j][i] * if j == 0 { 1.0 } else { -1.0 };
        }
        out[i][3] = -(0..3).map(|k| m[k][i] * m[k][3]).sum::<f64>();
    }
    out[3] = [0.0, 0.0, 0.0, 1.0];
    out
}

struct Export {
    dir: PathBuf,
    model_path: PathBuf,
    model: TestModel,
    params: Vec<FlameParams>,
    /// [timestep][camera] RGB.
    pixels: Vec<Vec<Vec<u8>>>,
}

fn params_npz(p: &FlameParams, nv: usize, teeth: bool, deflate: bool) -> Vec<u8> {
    let v = |key: &'static str, x: &[f64]| (key, npy_bytes(&Arr::F64(vec![1, x.len()], x.to_vec())));
    let mut entries = vec![
        v("translation", &p.translation),
        v("rotation", &p.rotation),
        v("neck_pose", &p.neck),
        v("jaw_pose", &p.jaw),
        v("eyes_pose", &p.eyes),
        ("shape", npy_bytes(&Arr::F64(vec![p.shape.len()], p.shape.clone()))),
        ("expr", npy_bytes(&Arr::F32(vec![1, p.expr.len()], p.expr.iter().map(|&x| x as f32).collect()))),
    ];
    if let Some(so) = &p.static_offset {
        let mut rows: Vec<f64> = so.iter().flatten().copied().collect();
        if teeth {
            rows.extend(vec![0.5; 120 * 3]);
        }
        entries.push(("static_offset", npy_bytes(&Arr::F64(vec![1, rows.len() / 3, 3], rows))));
    }
    if let Some(d) = &p.dynamic_offset {
        entries.push(("dynamic_offset", npy_bytes(&Arr::F64(vec![1, nv, 3], d.iter().flatten().copied().collect()))));
    }
    npz_bytes(&entries, deflate)
}

fn frame_json(t: u32, c: usize, cam: &Camera) -> serde_json::Value {
    let mut f = serde_json::json!({
        "timestep_index": t, "timestep_index_original": t + 10, "timestep_id": format!("frame_{t:05}"),
        "camera_index": c,
        "cx": cam.cx, "cy": H as f32 - cam.cy, "fl_x": cam.fx, "fl_y": cam.fy, "h": H, "w": W,
        "camera_angle_x": 0.7, "camera_angle_y": 0.5,
        "transform_matrix": c2w_opengl(cam),
        "file_path": format!("images/{t:05}_{c:02}.png"),
        "fg_mask_path": format!("fg_masks/{t:05}_{c:02}.png"),
        "flame_param_path": format!("flame_param/{t:05}.npz"),
    });
    if c == 0 {
        f["camera_id"] = serde_json::json!(cam.id);
    }
    f
}

fn write_transforms(dir: &Path, name: &str, pairs: &[(u32, usize)]) {
    let cams = true_cameras();
    let frames: Vec<_> = pairs.iter().map(|&(t, c)| frame_json(t, c, &cams[c])).collect();
    let doc =
        serde_json::json!({ "frames": frames, "fl_x": 1.0, "timestep_indices": [0, 1, 2], "camera_indices": [0, 1] });
    std::fs::write(dir.join(name), serde_json::to_string_pretty(&doc).unwrap()).unwrap();
}

/// train: timesteps 0, 1 × camera 0; val: 0, 1 × camera 1; test: timestep 2 × both.
fn write_export(name: &str) -> Export {
    let root = scratch(name);
    let dir = root.join("export");
    std::fs::create_dir_all(dir.join("flame_param")).unwrap();
    std::fs::create_dir_all(dir.join("images")).unwrap();
    let model = TestModel::new(11, 4, 5, 300, 100);
    let model_path = root.join("flame.safetensors");
    model.write(&model_path);
    let nv = model.nv();
    let mut rng = Rng::new(7);
    let shape = rng.vec(300, 1.0);
    let static_offset: Vec<[f64; 3]> =
        (0..nv).map(|_| [rng.next() * 1e-3, rng.next() * 1e-3, rng.next() * 1e-3]).collect();
    let mut params = Vec::new();
    for t in 0..3u32 {
        let p = FlameParams {
            shape: shape.clone(),
            // float32 in the file, like VHAP's exports
            expr: rng.vec(100, 1.5).iter().map(|&x| x as f32 as f64).collect(),
            rotation: [rng.next() * 0.2, rng.next() * 0.2, rng.next() * 0.1],
            neck: [rng.next() * 0.1, rng.next() * 0.1, 0.0],
            jaw: [0.1 + rng.next() * 0.05, 0.0, 0.0],
            eyes: std::array::from_fn(|_| rng.next() * 0.1),
            translation: [rng.next() * 0.01, rng.next() * 0.01, rng.next() * 0.01],
            static_offset: Some(static_offset.clone()),
            dynamic_offset: (t == 1).then(|| (0..nv).map(|_| [rng.next() * 1e-3, 0.0, rng.next() * 1e-3]).collect()),
        };
        // np.savez (stored) for timestep 0, np.savez_compressed (deflate) for the others.
        std::fs::write(dir.join(format!("flame_param/{t:05}.npz")), params_npz(&p, nv, t != 2, t != 0)).unwrap();
        params.push(p);
    }
    let mut pixels = Vec::new();
    for t in 0..3u32 {
        let mut per_cam = Vec::new();
        for c in 0..2 {
            let rgb: Vec<u8> = (0..W * H * 3).map(|i| ((i * 7 + t * 31 + c * 101) % 251) as u8).collect();
            std::fs::write(dir.join(format!("images/{t:05}_{c:02}.png")), dataset::encode_png(&rgb, W, H).unwrap())
                .unwrap();
            per_cam.push(rgb);
        }
        pixels.push(per_cam);
    }
    write_transforms(&dir, "transforms_train.json", &[(0, 0), (1, 0)]);
    write_transforms(&dir, "transforms_val.json", &[(0, 1), (1, 1)]);
    write_transforms(&dir, "transforms_test.json", &[(2, 0), (2, 1)]);
    Export { dir, model_path, model, params, pixels }
}

fn options(e: &Export, out: &Path) -> NersembleOptions {
    NersembleOptions { src: e.dir.clone(), flame: e.model_path.clone(), out: out.to_path_buf(), template: None }
}

/// The loader numbers vertices by first use in the faces (tobj); loaded vertex j is
/// file vertex order[j].
fn first_use_order(faces: &[i32]) -> Vec<usize> {
    let mut seen = vec![false; faces.iter().map(|&i| i as usize + 1).max().unwrap()];
    let mut order = Vec::new();
    for &i in faces {
        if !std::mem::replace(&mut seen[i as usize], true) {
            order.push(i as usize);
        }
    }
    order
}

#[test]
fn round_trip_cameras_meshes_codes_images_splits() {
    let e = write_export("roundtrip");
    let out = e.dir.parent().unwrap().join("dataset");
    let s = import_nersemble(&options(&e, &out)).unwrap();
    assert_eq!((s.cameras, s.timesteps, s.images), (2, 3, 6));
    assert_eq!(s.splits, [(2, 1), (2, 1), (1, 2)]);
    let ds = dataset::load(&out).unwrap();

    // A known 3D point projects to the known pixel in each converted camera.
    for truth in true_cameras() {
        let cam = ds.camera(&truth.id).unwrap_or_else(|| panic!("camera {} missing", truth.id));
        assert_eq!((cam.width, cam.height), (W, H));
        for (u, v, depth) in [(13.7f32, 31.2f32, 0.8f32), (50.0, 5.0, 1.3), (30.5, 40.0, 0.6)] {
            let pc = Vec3::new((u - truth.cx) / truth.fx * depth, (v - truth.cy) / truth.fy * depth, depth);
            let world = truth.rotation().transpose() * (pc - truth.translation());
            let q = cam.to_camera(world);
            let (pu, pv) = cam.project_camera_space(q);
            assert!(
                (pu - u).abs() < 1e-3 && (pv - v).abs() < 1e-3,
                "camera {}: ({u}, {v}) came back as ({pu}, {pv})",
                truth.id
            );
            assert!((q.z - depth).abs() < 1e-5, "depth {depth} came back as {}", q.z);
        }
    }

    // Meshes: FLAME LBS of each timestep's parameters, in FLAME order in the files.
    let flame = FlameFile::load(&e.model_path).unwrap();
    let order = first_use_order(&e.model.faces);
    assert_eq!(ds.frames.len(), 3);
    for (t, p) in e.params.iter().enumerate() {
        let f = ds.frame(t as u32).unwrap();
        let expected = flame.model.lbs(p).unwrap().vertices;
        assert_eq!(f.vertices.len(), e.model.nv());
        for (j, v) in f.vertices.iter().enumerate() {
            for k in 0..3 {
                assert!((v[k] as f64 - expected[order[j]][k]).abs() < 1e-6, "timestep {t}, vertex {}", order[j]);
            }
        }
        let text = std::fs::read_to_string(out.join(&f.mesh)).unwrap();
        let first: Vec<f64> =
            text.lines().find(|l| l.starts_with("v ")).unwrap()[2..].split(' ').map(|x| x.parse().unwrap()).collect();
        assert!((0..3).all(|k| (first[k] - expected[0][k]).abs() < 1e-6), "mesh files keep FLAME's vertex order");
        let expr: Vec<f32> = p.expr.iter().map(|&x| x as f32).collect();
        assert_eq!(&f.expression[..100], &expr[..]);
        let pose: Vec<f32> = p.poses().iter().flatten().map(|&x| x as f32).collect();
        assert_eq!(f.pose, pose);
        for (c, cam) in true_cameras().iter().enumerate() {
            assert_eq!(f.images[&cam.id].rgb, e.pixels[t][c], "timestep {t}, camera {}", cam.id);
        }
    }
    // The dynamic offset of timestep 1 and the static offset (teeth rows dropped) count.
    let without = flame.model.lbs(&FlameParams { dynamic_offset: None, ..e.params[1].clone() }).unwrap().vertices;
    let got = &ds.frame(1).unwrap().vertices;
    assert!(
        (0..got.len()).any(|j| (got[j][0] as f64 - without[order[j]][0]).abs() > 1e-5),
        "dynamic_offset was ignored"
    );
    // Template: the neutral head (shape + static offset only) with the model's UVs.
    let neutral = flame
        .model
        .lbs(&FlameParams {
            shape: e.params[0].shape.clone(),
            static_offset: e.params[0].static_offset.clone(),
            ..Default::default()
        })
        .unwrap();
    for (j, v) in ds.template.positions.iter().enumerate() {
        assert!((0..3).all(|k| (v[k] as f64 - neutral.vertices[order[j]][k]).abs() < 1e-6));
    }
    assert_eq!(ds.template.faces.len(), 24);

    let sp = &ds.splits;
    assert_eq!((sp.train.timesteps.clone(), sp.train.cameras.clone()), (vec![0, 1], vec!["222200037".to_string()]));
    assert_eq!(
        (sp.novel_view.timesteps.clone(), sp.novel_view.cameras.clone()),
        (vec![0, 1], vec!["cam01".to_string()])
    );
    assert_eq!(
        (sp.novel_expression.timesteps.clone(), sp.novel_expression.cameras.clone()),
        (vec![2], vec!["222200037".to_string(), "cam01".to_string()])
    );
    assert_eq!(ds.background, [1.0, 1.0, 1.0]);
}

#[test]
fn template_obj_supplies_uvs_when_the_model_file_has_none() {
    let e = write_export("template");
    let arrays: Vec<_> = e.model.arrays().into_iter().filter(|(n, _)| *n != "uvs" && *n != "face_uvs").collect();
    std::fs::write(&e.model_path, safetensors_bytes(&arrays, &[])).unwrap();
    let out = e.dir.parent().unwrap().join("dataset");
    let err = import_nersemble(&options(&e, &out)).unwrap_err().to_string();
    assert!(
        err.contains("flame.safetensors") && err.contains("no texture coordinates") && err.contains("--template"),
        "{err}"
    );
    assert!(!out.exists());

    // An OBJ with its own UV layout (one vt per face corner).
    let mut obj = String::new();
    for v in e.model.v_template.chunks_exact(3) {
        obj += &format!("v {} {} {}\n", v[0], v[1], v[2]);
    }
    for (i, f) in e.model.faces.chunks_exact(3).enumerate() {
        for k in 0..3 {
            obj += &format!("vt {} {}\n", (i * 3 + k) as f32 / 100.0, 0.25);
        }
        obj += &format!("f {}/{} {}/{} {}/{}\n", f[0] + 1, i * 3 + 1, f[1] + 1, i * 3 + 2, f[2] + 1, i * 3 + 3);
    }
    let tpath = e.dir.parent().unwrap().join("head_template_mesh.obj");
    std::fs::write(&tpath, &obj).unwrap();
    import_nersemble(&NersembleOptions { template: Some(tpath.clone()), ..options(&e, &out) }).unwrap();
    let ds = dataset::load(&out).unwrap();
    assert_eq!(ds.template.uvs.len(), 72);
    assert!((ds.template.uvs[ds.template.face_uvs[5][2] as usize][0] - 0.17).abs() < 1e-6);

    // A template whose vertex count differs from the model's is refused.
    std::fs::write(&tpath, format!("{obj}v 0 0 0\n")).unwrap();
    let err = import_nersemble(&NersembleOptions {
        template: Some(tpath),
        ..options(&e, &e.dir.parent().unwrap().join("d2"))
    })
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("head_template_mesh.obj") && err.contains("template has 21 vertices, the FLAME model"),
        "{err}"
    );
}

/// Runs the import on a broken export and checks that the error names `file` and says
/// `what`, and that neither the output nor a temporary directory was left behind.
fn expect_failure(e: &Export, file: &str, what: &str) {
    let parent = e.dir.parent().unwrap();
    let out = parent.join("dataset");
    let err = import_nersemble(&options(e, &out)).unwrap_err().to_string();
    assert!(err.contains(file), "error does not name {file}: {err}");
    assert!(err.contains(what), "error does not say {what:?}: {err}");
    assert!(!out.exists(), "a failed import left {}", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(parent)
        .unwrap()
        .filter_map(|d| d.ok())
        .filter(|d| d.file_name().to_string_lossy().contains("importing"))
        .collect();
    assert!(leftovers.is_empty(), "temporary directory left behind: {:?}", leftovers[0].path());
}

#[test]
fn malformed_exports_give_errors_naming_the_file() {
    let e = write_export("bad-missing-npz");
    std::fs::remove_file(e.dir.join("flame_param/00001.npz")).unwrap();
    expect_failure(&e, "flame_param/00001.npz", "missing (flame_param_path of timestep 1)");

    let e = write_export("bad-jaw-shape");
    let p = FlameParams { jaw: [0.0; 3], ..e.params[2].clone() };
    let bytes = replace_entry(&p, e.model.nv(), "jaw_pose", npy_bytes(&Arr::F64(vec![1, 2], vec![0.1, 0.2])));
    std::fs::write(e.dir.join("flame_param/00002.npz"), bytes).unwrap();
    expect_failure(&e, "flame_param/00002.npz", "array `jaw_pose` has shape [1, 2], expected [1, 3]");

    let e = write_export("bad-missing-expr");
    let bytes = replace_entry(&e.params[0], e.model.nv(), "expr", Vec::new());
    std::fs::write(e.dir.join("flame_param/00000.npz"), bytes).unwrap();
    expect_failure(&e, "flame_param/00000.npz", "missing array `expr` (expected shape [1, ≤100])");

    let e = write_export("bad-offset-rows");
    let bytes =
        replace_entry(&e.params[0], e.model.nv(), "static_offset", npy_bytes(&Arr::F64(vec![1, 21, 3], vec![0.0; 63])));
    std::fs::write(e.dir.join("flame_param/00000.npz"), bytes).unwrap();
    expect_failure(&e, "flame_param/00000.npz", "array `static_offset` has shape [1, 21, 3], expected [1, 20, 3]");

    let e = write_export("bad-fortran");
    let mut npy = npy_bytes(&Arr::F64(vec![1, 3], vec![0.0; 3]));
    let at = npy.windows(5).position(|w| w == b"False").unwrap();
    npy.splice(at..at + 5, b"True ".iter().copied());
    let bytes = replace_entry(&e.params[0], e.model.nv(), "rotation", npy);
    std::fs::write(e.dir.join("flame_param/00000.npz"), bytes).unwrap();
    expect_failure(&e, "flame_param/00000.npz", "array `rotation`: Fortran-order");

    let e = write_export("bad-corrupt-npz");
    let path = e.dir.join("flame_param/00001.npz");
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n / 3] ^= 0x55;
    std::fs::write(&path, bytes).unwrap();
    let err = import_nersemble(&options(&e, &e.dir.parent().unwrap().join("dataset"))).unwrap_err().to_string();
    assert!(err.contains("flame_param/00001.npz"), "{err}");

    let e = write_export("bad-missing-image");
    std::fs::remove_file(e.dir.join("images/00002_01.png")).unwrap();
    expect_failure(&e, "images/00002_01.png", "cannot read image (timestep 2, camera index 1)");

    let e = write_export("bad-image-size");
    std::fs::write(e.dir.join("images/00001_00.png"), dataset::encode_png(&vec![0; 10 * 8 * 3], 10, 8).unwrap())
        .unwrap();
    expect_failure(&e, "images/00001_00.png", "image is 10x8 but the transforms say w×h = 64x48");

    let e = write_export("bad-jpeg");
    std::fs::write(e.dir.join("images/00000_00.png"), b"\xff\xd8\xff\xe0 jpeg").unwrap();
    expect_failure(&e, "images/00000_00.png", "not a PNG image");

    let e = write_export("bad-no-train");
    std::fs::remove_file(e.dir.join("transforms_train.json")).unwrap();
    expect_failure(&e, "transforms_train.json", "missing");

    let e = write_export("bad-empty-train");
    write_transforms(&e.dir, "transforms_train.json", &[]);
    expect_failure(&e, "transforms_train.json", "has no frames");

    let e = write_export("bad-moving-camera");
    let mut cams = true_cameras();
    cams[1].world_to_camera[0][3] += 0.1;
    let frames = vec![frame_json(0, 1, &true_cameras()[1]), frame_json(1, 1, &cams[1])];
    std::fs::write(e.dir.join("transforms_val.json"), serde_json::json!({ "frames": frames }).to_string()).unwrap();
    expect_failure(&e, "transforms_val.json", "frames[1]: camera index 1 differs from its earlier frames");

    let e = write_export("bad-field");
    let mut frames = vec![frame_json(2, 0, &true_cameras()[0]), frame_json(2, 1, &true_cameras()[1])];
    frames[1].as_object_mut().unwrap().remove("file_path");
    std::fs::write(e.dir.join("transforms_test.json"), serde_json::json!({ "frames": frames }).to_string()).unwrap();
    expect_failure(&e, "transforms_test.json", "frames[1]: `file_path` missing");

    let e = write_export("bad-not-product");
    write_transforms(&e.dir, "transforms_test.json", &[(2, 0), (1, 1), (2, 1)][..2]);
    expect_failure(&e, "transforms_test.json", "no frame for timestep 1, camera index 0");

    let e = write_export("bad-model");
    std::fs::write(&e.model_path, safetensors_bytes(&[("v_template", Arr::F64(vec![20, 3], vec![0.0; 60]))], &[]))
        .unwrap();
    expect_failure(&e, "flame.safetensors", "missing array `shapedirs`");
}

/// The parameter archive of `p` with entry `key` replaced by `npy` (dropped when empty).
fn replace_entry(p: &FlameParams, nv: usize, key: &str, npy: Vec<u8>) -> Vec<u8> {
    let full = texavatars::npz::parse_npz(Path::new("x.npz"), &params_npz(p, nv, false, false)).unwrap();
    let mut entries: Vec<(&str, Vec<u8>)> = Vec::new();
    for (k, a) in &full {
        if k == key {
            continue;
        }
        entries.push((k.as_str(), npy_bytes(&Arr::F64(a.shape.clone(), a.values.clone()))));
    }
    if !npy.is_empty() {
        entries.push((key, npy));
    }
    npz_bytes(&entries, true)
}

#[test]
fn existing_output_is_never_touched() {
    let e = write_export("keep-existing");
    let out = e.dir.parent().unwrap().join("dataset");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("dataset.json"), "{\"precious\": true}").unwrap();
    let err = import_nersemble(&options(&e, &out)).unwrap_err().to_string();
    assert!(err.contains("already exists and is not empty"), "{err}");
    assert_eq!(std::fs::read_to_string(out.join("dataset.json")).unwrap(), "{\"precious\": true}");
    // An empty directory is fine and gets filled.
    let empty = e.dir.parent().unwrap().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    import_nersemble(&options(&e, &empty)).unwrap();
    assert!(dataset::load(&empty).is_ok());
}

#[test]
fn command_line_import_and_its_errors() {
    let e = write_export("cli");
    let out = e.dir.parent().unwrap().join("dataset");
    let run = |out: &Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_texavatars"))
            .args(["import", "nersemble", "--src"])
            .arg(&e.dir)
            .arg("--flame")
            .arg(&e.model_path)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let r = run(&out);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{stderr}");
    assert!(stderr.contains("2 cameras, 3 timesteps, 6 images"), "{stderr}");
    assert_eq!(dataset::load(&out).unwrap().frames.len(), 3);
    std::fs::remove_file(e.dir.join("flame_param/00002.npz")).unwrap();
    let r = run(&e.dir.parent().unwrap().join("second"));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(stderr.starts_with("error: ") && stderr.contains("flame_param/00002.npz: missing"), "{stderr}");
}
