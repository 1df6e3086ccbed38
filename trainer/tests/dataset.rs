//! Dataset format v1: generator determinism, round trips, loader validation.

mod common;

use common::{copy_dir, files, scratch, tiny_config, tiny_dataset};
use std::path::Path;
use texavatars::dataset::{self, obj, DatasetError, Manifest, EXPRESSION_DIM, POSE_DIM};
use texavatars::synth::{self, HeadModel};

fn manifest(dir: &Path) -> Manifest {
    serde_json::from_str(&std::fs::read_to_string(dir.join("dataset.json")).unwrap()).unwrap()
}

fn save_manifest(dir: &Path, m: &Manifest) {
    std::fs::write(dir.join("dataset.json"), serde_json::to_string_pretty(m).unwrap()).unwrap();
}

fn broken_copy(name: &str) -> std::path::PathBuf {
    let dir = scratch(name);
    copy_dir(tiny_dataset(), &dir);
    dir
}

fn errors_of(dir: &Path) -> Vec<DatasetError> {
    match dataset::load(dir) {
        Ok(_) => panic!("{} loaded although broken", dir.display()),
        Err(e) => {
            // The report lists every problem on its own line.
            assert_eq!(e.to_string().lines().count(), e.errors.len() + 1);
            e.errors
        }
    }
}

#[test]
fn same_seed_same_bytes_regardless_of_threads() {
    let a = scratch("det-a");
    let b = scratch("det-b");
    synth::generate(&synth::SynthConfig { threads: 1, ..tiny_config() }, &a).unwrap();
    synth::generate(&synth::SynthConfig { threads: 2, ..tiny_config() }, &b).unwrap();
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa, fb);
    assert_eq!(fa.len(), 1 + 1 + 5 + 5 * 16, "manifest, template, 5 meshes, 80 images");
    for f in &fa {
        assert!(std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(), "{} differs", f.display());
    }
    let c = scratch("det-c");
    synth::generate(&synth::SynthConfig { seed: 8, ..tiny_config() }, &c).unwrap();
    let img = "images/00000_07.png";
    assert_ne!(std::fs::read(a.join(img)).unwrap(), std::fs::read(c.join(img)).unwrap(), "another seed, another head");
}

#[test]
fn loaded_dataset_matches_what_was_generated() {
    let config = tiny_config();
    let ds = dataset::load(tiny_dataset()).unwrap();
    let head = HeadModel::from_config(&config);
    let cams = synth::rig::cameras(config.width, config.height);
    let codes = synth::codes(&config);
    assert_eq!(ds.cameras, cams);
    assert_eq!(ds.frames.len(), codes.len());
    assert_eq!(ds.template, head.template());
    for (f, code) in ds.frames.iter().zip(&codes) {
        assert_eq!(f.expression.len(), EXPRESSION_DIM);
        assert_eq!(&f.expression[..code.expression.len()], &code.expression[..]);
        assert!(f.expression[code.expression.len()..].iter().all(|v| *v == 0.0));
        assert_eq!(f.pose, code.pose.to_vec());
        assert_eq!(f.pose.len(), POSE_DIM);
        assert!(f.emotion.iter().all(|v| *v == 0.0) && f.emotion.len() == 128);
        let v: Vec<[f32; 3]> = head.vertices(code).iter().map(|p| p.to_array()).collect();
        assert_eq!(f.vertices, v, "frame {} vertices survive the OBJ round trip exactly", f.timestep);
    }
    // An image re-rendered here equals the one read back from its PNG.
    let f = &ds.frames[1];
    let code = &codes[1];
    let settings = texavatars::render_ref::Settings { ssaa: config.ssaa, threads: 1, ..Default::default() };
    let img = head.render(&head.vertices(code), &head.albedo(&code.expression), &cams[3], &settings);
    assert_eq!(f.images["cam03"].rgb, img.to_rgb8());
    // Splits: 15 training cameras, the held-out one, free frames after the training ones.
    assert_eq!(ds.splits.train.cameras.len(), 15);
    assert!(!ds.splits.train.cameras.contains(&"cam08".to_string()));
    assert_eq!(ds.splits.novel_view.cameras, vec!["cam08".to_string()]);
    assert_eq!(ds.splits.train.timesteps, vec![0, 1, 2]);
    assert_eq!(ds.splits.novel_expression.timesteps, vec![3, 4]);
    assert_eq!(ds.views(&ds.splits.train).len(), 45);
}

#[test]
fn dataset_write_load_round_trip() {
    let ds = dataset::load(tiny_dataset()).unwrap();
    let out = scratch("roundtrip");
    dataset::write(&ds, &out).unwrap();
    let back = dataset::load(&out).unwrap();
    assert_eq!(back.dir, out);
    assert_eq!(dataset::Dataset { dir: ds.dir.clone(), ..back }, ds);
}

#[test]
fn obj_round_trip_keeps_values_and_file_order() {
    let t = HeadModel::new(5, 40, 30, 16, 1).template();
    let text = obj::to_obj_string(&t.positions, &t.faces, Some((&t.uvs, &t.face_uvs)));
    let m = obj::parse_obj(Path::new("t.obj"), text.as_bytes()).unwrap();
    assert_eq!(
        (m.positions.clone(), m.uvs.clone(), m.faces.clone(), m.face_uvs.clone()),
        (t.positions.clone(), t.uvs.clone(), t.faces.clone(), t.face_uvs.clone())
    );
    // Independent reading of the `v` lines: the order tobj returns is the file's order.
    let raw: Vec<[f32; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f32> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    assert_eq!(raw, m.positions);
}

#[test]
fn json_round_trip_and_design_example_parses() {
    let m = manifest(tiny_dataset());
    let text = serde_json::to_string(&m).unwrap();
    assert_eq!(serde_json::from_str::<Manifest>(&text).unwrap(), m);
    // The example of DESIGN §8, verbatim.
    let design = r#"{ "version": 1,
  "template": "template.obj",
  "background": [1, 1, 1],
  "cameras": [{ "id": "cam00", "width": 550, "height": 802,
                "fx": 0, "fy": 0, "cx": 0, "cy": 0,
                "world_to_camera": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]] }],
  "frames": [{ "timestep": 0, "mesh": "meshes/00000.obj",
               "expression": [], "pose": [], "emotion": [],
               "images": { "cam00": "images/00000_00.png" } }],
  "splits": { "train": { "timesteps": [0], "cameras": ["cam00"] },
              "novel_view": { "timesteps": [0], "cameras": ["cam08"] },
              "novel_expression": { "timesteps": [1], "cameras": ["cam00"] } } }"#;
    let d: Manifest = serde_json::from_str(design).unwrap();
    assert_eq!((d.cameras[0].width, d.cameras[0].height), (550, 802));
    assert_eq!(d.frames[0].images["cam00"], "images/00000_00.png");
    assert_eq!(d.splits.novel_view.cameras, vec!["cam08"]);
}

fn has(errors: &[DatasetError], pred: impl Fn(&DatasetError) -> bool, what: &str) {
    assert!(errors.iter().any(pred), "expected {what} in {errors:#?}");
}

#[test]
fn missing_and_unreadable_files() {
    let d = broken_copy("missing");
    std::fs::remove_file(d.join("images/00001_04.png")).unwrap();
    std::fs::write(d.join("images/00002_05.png"), b"not a png").unwrap();
    std::fs::write(d.join("meshes/00000.obj"), b"f 1 2 3\n").unwrap();
    std::fs::remove_file(d.join("meshes/00001.obj")).unwrap();
    std::fs::create_dir(d.join("meshes/00001.obj")).unwrap();
    let e = errors_of(&d);
    has(
        &e,
        |e| matches!(e, DatasetError::Missing { path, .. } if path.ends_with("images/00001_04.png")),
        "missing image",
    );
    has(
        &e,
        |e| matches!(e, DatasetError::BadImage { path, .. } if path.ends_with("images/00002_05.png")),
        "corrupt PNG",
    );
    has(&e, |e| matches!(e, DatasetError::BadMesh { path, .. } if path.ends_with("meshes/00000.obj")), "bad OBJ");
    has(
        &e,
        |e| matches!(e, DatasetError::Unreadable { path, .. } if path.ends_with("meshes/00001.obj")),
        "unreadable mesh",
    );
    assert_eq!(e.len(), 4, "{e:#?}");
    assert!(e.iter().all(|x| x.to_string().contains(".png") || x.to_string().contains(".obj")));
    // No manifest at all.
    let empty = scratch("empty");
    has(
        &errors_of(&empty),
        |e| matches!(e, DatasetError::Missing { path, .. } if path.ends_with("dataset.json")),
        "missing manifest",
    );
}

#[test]
fn meshes_with_wrong_vertex_count_missing_uvs_or_non_finite_values() {
    let d = broken_copy("mesh");
    // A frame mesh with a different topology (one triangle).
    std::fs::write(d.join("meshes/00002.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    // NaN in a frame mesh.
    let m1 = std::fs::read_to_string(d.join("meshes/00001.obj")).unwrap();
    let m1 = m1.replacen("\nv ", "\nv nan 0 0\n#", 1);
    std::fs::write(d.join("meshes/00001.obj"), m1).unwrap();
    // Template without texture coordinates.
    let t = std::fs::read_to_string(d.join("template.obj")).unwrap();
    let no_uv: String = t
        .lines()
        .filter(|l| !l.starts_with("vt "))
        .map(|l| {
            if let Some(f) = l.strip_prefix("f ") {
                format!(
                    "f {}\n",
                    f.split_whitespace().map(|c| c.split('/').next().unwrap()).collect::<Vec<_>>().join(" ")
                )
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    std::fs::write(d.join("template.obj"), no_uv).unwrap();
    let e = errors_of(&d);
    has(&e, |e| matches!(e, DatasetError::MissingUvs { path } if path.ends_with("template.obj")), "missing UVs");
    has(&e, |e| matches!(e, DatasetError::NonFinite { path, .. } if path.ends_with("meshes/00001.obj")), "NaN vertex");

    // Vertex count is checked against a template that loads.
    let d = broken_copy("count");
    std::fs::write(d.join("meshes/00002.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = errors_of(&d);
    has(
        &e,
        |e| matches!(e, DatasetError::VertexCount { path, found: 3, .. } if path.ends_with("meshes/00002.obj")),
        "vertex count",
    );
    assert!(e[0].to_string().contains("meshes/00002.obj"));
}

#[test]
fn cameras_with_singular_extrinsics_and_images_of_the_wrong_size() {
    let d = broken_copy("camera");
    let mut m = manifest(&d);
    m.cameras[2].world_to_camera[0] = [0.0, 0.0, 0.0, 0.1];
    m.cameras[5].width = 41;
    save_manifest(&d, &m);
    let e = errors_of(&d);
    has(
        &e,
        |e| matches!(e, DatasetError::Extrinsics { camera, path, .. } if camera == "cam02" && path.ends_with("dataset.json")),
        "singular extrinsics",
    );
    // Every frame's cam05 image is now the wrong size.
    let sizes = e
        .iter()
        .filter(
            |e| matches!(e, DatasetError::ImageSize { camera, found_w: 40, expected_w: 41, .. } if camera == "cam05"),
        )
        .count();
    assert_eq!(sizes, 5, "{e:#?}");
}

#[test]
fn unknown_split_members_and_unsupported_version() {
    let d = broken_copy("split");
    let mut m = manifest(&d);
    m.splits.train.timesteps.push(999);
    m.splits.novel_view.cameras.push("cam99".into());
    m.frames[4].images.remove("cam00");
    save_manifest(&d, &m);
    let e = errors_of(&d);
    has(
        &e,
        |e| matches!(e, DatasetError::UnknownSplitMember { split, kind, member, .. } if split == "train" && kind == "timestep" && member == "999"),
        "unknown timestep",
    );
    has(
        &e,
        |e| matches!(e, DatasetError::UnknownSplitMember { split, kind, member, .. } if split == "novel_view" && kind == "camera" && member == "cam99"),
        "unknown camera",
    );
    has(
        &e,
        |e| matches!(e, DatasetError::UnknownSplitMember { split, kind, .. } if split == "novel_expression" && kind == "image"),
        "split view without an image",
    );

    let mut m = manifest(&d);
    m.version = 2;
    save_manifest(&d, &m);
    let e = errors_of(&d);
    assert!(matches!(&e[..], [DatasetError::UnsupportedVersion { found, .. }] if found == "2"), "{e:#?}");
}

#[test]
fn all_problems_are_reported_together() {
    let d = broken_copy("all");
    std::fs::remove_file(d.join("images/00000_00.png")).unwrap();
    std::fs::write(d.join("meshes/00003.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let mut m = manifest(&d);
    m.cameras[1].world_to_camera = [[0.0; 4], [0.0; 4], [0.0; 4], [0.0, 0.0, 0.0, 1.0]];
    m.splits.novel_expression.cameras.push("nobody".into());
    m.frames[0].pose = vec![0.0; 7];
    save_manifest(&d, &m);
    let err = dataset::load(&d).unwrap_err();
    let text = err.to_string();
    for needle in ["00000_00.png", "00003.obj", "cam01", "nobody", "pose has 7 values"] {
        assert!(text.contains(needle), "report lacks {needle}:\n{text}");
    }
    assert_eq!(err.errors.len(), 5, "{text}");
}

#[test]
fn rgba_images_are_composited_over_the_background() {
    let d = broken_copy("rgba");
    let mut m = manifest(&d);
    m.background = [0.0, 0.4, 1.0];
    save_manifest(&d, &m);
    let (w, h) = (40u32, 48u32);
    let mut px = Vec::new();
    for i in 0..w * h {
        // Left half transparent, right half opaque red, one column half transparent white.
        let col = i % w;
        px.extend_from_slice(&match col {
            0..=19 => [9, 9, 9, 0],
            20 => [255, 255, 255, 128],
            _ => [200, 0, 0, 255],
        });
    }
    let img = image::RgbaImage::from_raw(w, h, px).unwrap();
    img.save(d.join("images/00001_02.png")).unwrap();
    let ds = dataset::load(&d).unwrap();
    let rgb = &ds.frame(1).unwrap().images["cam02"].rgb;
    assert_eq!(&rgb[0..3], &[0, 102, 255], "transparent: the background, 0.4·255 = 102");
    // a = 128/255 white over (0, 102, 255): 128.0, 128.0 + 102·127/255 = 178.8, 255.
    assert_eq!(&rgb[60..63], &[128, 179, 255]);
    assert_eq!(&rgb[63..66], &[200, 0, 0]);
}

#[test]
fn contact_sheet_tiles_are_the_images() {
    let ds = dataset::load(tiny_dataset()).unwrap();
    let opts = texavatars::contact_sheet::SheetOptions {
        tile_height: 48,
        frame: Some(1),
        camera: Some("cam05".into()),
        expressions: 5,
    };
    let sheet = texavatars::contact_sheet::contact_sheet(&ds, &opts).unwrap();
    // 8 tiles of 40 px plus 9 gaps of 4; 2 + 1 rows of 48 px plus 5 gaps.
    assert_eq!((sheet.width, sheet.height), (8 * 40 + 9 * 4, 3 * 48 + 5 * 4));
    // At full size a tile is the image itself: tile 3 of block one is frame 1, cam03.
    let src = &ds.frame(1).unwrap().images["cam03"].rgb;
    let (x0, y0) = (4 + 3 * 44, 4);
    for y in 0..48 {
        let row = &sheet.rgb[((y0 + y) * sheet.width as usize + x0) * 3..][..40 * 3];
        assert_eq!(row, &src[y * 120..(y + 1) * 120]);
    }
    let out = scratch("sheet").join("sheet.png");
    texavatars::contact_sheet::write_contact_sheet(&ds, &opts, &out).unwrap();
    assert_eq!(image::image_dimensions(&out).unwrap(), (sheet.width, sheet.height));
}
