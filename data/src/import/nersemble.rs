//! `texavatars import nersemble`: a GaussianAvatars/VHAP NeRSemble export → dataset v1.
//!
//! Input ([`NersembleOptions`]): the export directory (`transforms_train.json`, optional
//! `transforms_val.json` and `transforms_test.json`, `flame_param/*.npz`, PNG images), the
//! user's FLAME model file (`scripts/convert_flame.py`), the output directory, and
//! optionally a template OBJ with UVs (else the model file's `uvs`/`face_uvs`).
//!
//! Output: dataset v1 — cameras in OpenCV world-to-camera (see [`super::transforms`]),
//! one OBJ per timestep (FLAME LBS of that timestep's parameters, in FLAME's vertex order),
//! ψ = `expr`, θ = `[rotation, neck, jaw, eyes]` (15), the images copied byte for byte,
//! `background` white (the export composites over white), and the splits: `train` from
//! `transforms_train.json`, `novel_view` (the held-out camera) from `transforms_val.json`,
//! `novel_expression` (the test sequence) from `transforms_test.json`. The template's
//! positions are the subject's neutral head (shape and static offset of the first
//! timestep; zero expression, pose and translation). The manifest's `flame` block keeps that
//! identity and each frame its `translation`, so the dataset can drive other avatars by FLAME
//! parameters (`render --drive`, `play`) and its avatars can be driven by them.
//!
//! Everything is written into a hidden sibling directory, checked with the project's own
//! loader, and only then renamed to `out`; an `out` that exists and is not empty is
//! refused up front, so a failed import never touches existing files.

use super::flame_params::read_flame_params;
use super::template_obj::parse_template_obj;
use super::transforms::{read_transforms, ExportFrame};
use super::ImportError;
use crate::camera::Camera;
use crate::dataset::{
    self, DatasetWriter, FlameJson, FrameJson, Manifest, SplitJson, SplitsJson, Template, FORMAT_VERSION,
};
use crate::flame::{FlameFile, FlameParams};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct NersembleOptions {
    pub src: PathBuf,
    pub flame: PathBuf,
    pub out: PathBuf,
    pub template: Option<PathBuf>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ImportSummary {
    pub cameras: usize,
    pub timesteps: usize,
    pub images: usize,
    /// (timesteps, cameras) per split: train, novel_view, novel_expression.
    pub splits: [(usize, usize); 3],
    pub seconds: f64,
}

fn bad(path: &Path, message: impl Into<String>) -> ImportError {
    ImportError { path: path.to_path_buf(), message: message.into() }
}

const SPLIT_FILES: [(&str, &str, bool); 3] = [
    ("train", "transforms_train.json", true),
    ("novel_view", "transforms_val.json", false),
    ("novel_expression", "transforms_test.json", false),
];

/// What the transforms files say, cross-checked.
struct Plan {
    /// By export camera index.
    cameras: BTreeMap<u32, Camera>,
    /// Timestep → parameter file (relative to the export).
    params: BTreeMap<u32, String>,
    /// (timestep, camera index) → image (relative to the export).
    images: BTreeMap<(u32, u32), String>,
    splits: Vec<(BTreeSet<u32>, BTreeSet<u32>)>,
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn same_camera(a: &Camera, b: &Camera) -> bool {
    a.id == b.id
        && (a.width, a.height) == (b.width, b.height)
        && [(a.fx, b.fx), (a.fy, b.fy), (a.cx, b.cx), (a.cy, b.cy)].iter().all(|&(x, y)| close(x, y, 1e-5))
        && a.world_to_camera.iter().flatten().zip(b.world_to_camera.iter().flatten()).all(|(&x, &y)| close(x, y, 1e-5))
}

fn plan(src: &Path) -> Result<Plan, ImportError> {
    let mut p = Plan { cameras: BTreeMap::new(), params: BTreeMap::new(), images: BTreeMap::new(), splits: Vec::new() };
    for (split, file, required) in SPLIT_FILES {
        let path = src.join(file);
        if !required && !path.exists() {
            p.splits.push(Default::default());
            continue;
        }
        if !path.exists() {
            return Err(bad(&path, format!("missing; a GaussianAvatars/VHAP export has transforms_{{train,val,test}}.json (is {} the export folder?)", src.display())));
        }
        let frames = read_transforms(&path)?;
        if required && frames.is_empty() {
            return Err(bad(&path, "has no frames; the train split cannot be empty"));
        }
        let (mut ts, mut cs) = (BTreeSet::new(), BTreeSet::new());
        for (i, f) in frames.iter().enumerate() {
            add_frame(&mut p, &path, i, f)?;
            ts.insert(f.timestep);
            cs.insert(f.camera_index);
        }
        // Dataset v1 splits are timesteps × cameras, so every pair needs a frame here.
        let have: BTreeSet<(u32, u32)> = frames.iter().map(|f| (f.timestep, f.camera_index)).collect();
        if let Some((t, c)) = ts.iter().flat_map(|&t| cs.iter().map(move |&c| (t, c))).find(|k| !have.contains(k)) {
            return Err(bad(&path, format!("split {split}: no frame for timestep {t}, camera index {c} (dataset v1 splits are all timesteps × all cameras of the file)")));
        }
        p.splits.push((ts, cs));
    }
    let mut ids = BTreeMap::new();
    for (index, cam) in &p.cameras {
        if let Some(other) = ids.insert(cam.id.clone(), *index) {
            return Err(bad(src, format!("camera indices {other} and {index} share the camera_id {:?}", cam.id)));
        }
    }
    Ok(p)
}

fn add_frame(p: &mut Plan, path: &Path, i: usize, f: &ExportFrame) -> Result<(), ImportError> {
    let cam = f.camera().map_err(|m| bad(path, format!("frames[{i}] (camera index {}): {m}", f.camera_index)))?;
    match p.cameras.get(&f.camera_index) {
        None => {
            p.cameras.insert(f.camera_index, cam);
        }
        Some(known) if !same_camera(known, &cam) => {
            return Err(bad(
                path,
                format!(
                    "frames[{i}]: camera index {} differs from its earlier frames (dataset v1 cameras are static)",
                    f.camera_index
                ),
            ));
        }
        Some(_) => {}
    }
    let known = p.params.entry(f.timestep).or_insert_with(|| f.flame_param_path.clone());
    if *known != f.flame_param_path {
        return Err(bad(
            path,
            format!(
                "frames[{i}]: timestep {} has flame_param_path {:?}, elsewhere {known:?}",
                f.timestep, f.flame_param_path
            ),
        ));
    }
    let known = p.images.entry((f.timestep, f.camera_index)).or_insert_with(|| f.file_path.clone());
    if *known != f.file_path {
        return Err(bad(
            path,
            format!(
                "frames[{i}]: timestep {}, camera index {} has image {:?}, elsewhere {known:?}",
                f.timestep, f.camera_index, f.file_path
            ),
        ));
    }
    Ok(())
}

/// Faces and UVs: from `--template` (vertex count must match the model) or the model file.
fn topology(template: Option<&Path>, flame: &FlameFile) -> Result<Template, ImportError> {
    let nv = flame.model.vertex_count();
    if let Some(path) = template {
        let text =
            std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read the template OBJ: {e}")))?;
        let t = parse_template_obj(&text).map_err(|m| bad(path, m))?;
        if t.positions.len() != nv {
            return Err(bad(
                path,
                format!(
                    "template has {} vertices, the FLAME model {} has {nv}",
                    t.positions.len(),
                    flame.path.display()
                ),
            ));
        }
        return Ok(t);
    }
    let uvs = flame.topology.uvs.as_ref().ok_or_else(|| {
        bad(&flame.path, "no texture coordinates (`uvs`, `face_uvs`): convert with --uv-obj head_template_mesh.obj, or pass --template OBJ")
    })?;
    Ok(Template {
        positions: Vec::new(),
        uvs: uvs.uvs.clone(),
        faces: flame.topology.faces.clone(),
        face_uvs: uvs.face_uvs.clone(),
    })
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.len() < 24 || &bytes[..8] != b"\x89PNG\r\n\x1a\n" || &bytes[12..16] != b"IHDR" {
        return None;
    }
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    Some((be(16), be(20)))
}

fn to_f32(v: &[[f64; 3]]) -> Vec<[f32; 3]> {
    v.iter().map(|p| p.map(|x| x as f32)).collect()
}

fn write_dataset(
    o: &NersembleOptions,
    p: &Plan,
    flame: &FlameFile,
    mut template: Template,
    dir: &Path,
) -> Result<usize, ImportError> {
    let wr = |e: dataset::DatasetError| match e {
        dataset::DatasetError::Write { path, message } => bad(&path, format!("cannot write: {message}")),
        other => bad(dir, other.to_string()),
    };
    let writer = DatasetWriter::create(dir).map_err(wr)?;
    let cam_pos: BTreeMap<u32, usize> = p.cameras.keys().enumerate().map(|(i, k)| (*k, i)).collect();
    let mut frames = Vec::new();
    let mut neutral: Option<FlameParams> = None;
    for (&t, rel) in &p.params {
        let path = o.src.join(rel);
        if !path.exists() {
            return Err(bad(&path, format!("missing (flame_param_path of timestep {t})")));
        }
        let params = read_flame_params(&path, &flame.model)?;
        let out = flame.model.lbs(&params).map_err(|e| bad(&path, e.0))?;
        writer.write_mesh(&dataset::mesh_path(t), &to_f32(&out.vertices), &template.faces).map_err(wr)?;
        neutral.get_or_insert_with(|| FlameParams {
            shape: params.shape.clone(),
            static_offset: params.static_offset.clone(),
            ..Default::default()
        });
        let pose: Vec<f32> = params.poses().iter().flatten().map(|&x| x as f32).collect();
        frames.push(FrameJson {
            timestep: t,
            mesh: dataset::mesh_path(t),
            expression: params.expr.iter().map(|&x| x as f32).collect(),
            pose,
            emotion: Vec::new(),
            images: BTreeMap::new(),
            translation: Some(params.translation),
        });
    }
    let frame_of: BTreeMap<u32, usize> = frames.iter().enumerate().map(|(i, f)| (f.timestep, i)).collect();
    let mut count = 0;
    for (&(t, ci), rel) in &p.images {
        let path = o.src.join(rel);
        let bytes = std::fs::read(&path)
            .map_err(|e| bad(&path, format!("cannot read image (timestep {t}, camera index {ci}): {e}")))?;
        let cam = &p.cameras[&ci];
        match png_size(&bytes) {
            None => {
                return Err(bad(&path, "not a PNG image (dataset v1 stores PNG; convert the export's images first)"))
            }
            Some(size) if size != (cam.width, cam.height) => {
                return Err(bad(
                    &path,
                    format!("image is {}x{} but the transforms say w×h = {}x{}", size.0, size.1, cam.width, cam.height),
                ))
            }
            Some(_) => {}
        }
        let out_rel = dataset::image_path(t, cam_pos[&ci]);
        crate::write_atomic(&dir.join(&out_rel), &bytes)
            .map_err(|e| bad(&dir.join(&out_rel), format!("cannot write: {e}")))?;
        frames[frame_of[&t]].images.insert(cam.id.clone(), out_rel);
        count += 1;
    }
    let neutral = neutral.unwrap_or_default();
    let rest = flame.model.lbs(&neutral).map_err(|e| bad(&o.flame, e.0))?;
    template.positions = to_f32(&rest.vertices);
    writer.write_template("template.obj", &template).map_err(wr)?;
    let split = |i: usize| {
        let (ts, cs): &(BTreeSet<u32>, BTreeSet<u32>) = &p.splits[i];
        SplitJson {
            timesteps: ts.iter().copied().collect(),
            cameras: cs.iter().map(|c| p.cameras[c].id.clone()).collect(),
        }
    };
    let manifest = Manifest {
        version: FORMAT_VERSION,
        template: "template.obj".into(),
        background: [1.0, 1.0, 1.0],
        cameras: p.cameras.values().cloned().collect(),
        frames,
        splits: SplitsJson { train: split(0), novel_view: split(1), novel_expression: split(2) },
        flame: Some(FlameJson { shape: neutral.shape, static_offset: neutral.static_offset }),
    };
    writer.finish(&manifest).map_err(wr)?;
    Ok(count)
}

/// Runs the import; see the module documentation.
pub fn import_nersemble(o: &NersembleOptions) -> Result<ImportSummary, ImportError> {
    let start = std::time::Instant::now();
    let out = &o.out;
    if out.exists() && std::fs::read_dir(out).map_or(true, |mut d| d.next().is_some()) {
        return Err(bad(out, "already exists and is not empty; nothing was written (choose a new --out or remove it)"));
    }
    let plan = plan(&o.src)?;
    let flame = FlameFile::load(&o.flame)?;
    let template = topology(o.template.as_deref(), &flame)?;
    let name = out.file_name().ok_or_else(|| bad(out, "has no directory name"))?.to_string_lossy().into_owned();
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let tmp = parent.join(format!(".{name}.importing-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let result = write_dataset(o, &plan, &flame, template, &tmp).and_then(|images| {
        let ds = dataset::load_with(&tmp, &dataset::LoadOptions { keep_images: false, threads: 0 }).map_err(|e| {
            bad(out, format!("the imported dataset does not validate (an importer bug, please report): {e}"))
        })?;
        std::fs::create_dir_all(parent).map_err(|e| bad(parent, format!("cannot create: {e}")))?;
        if out.exists() {
            std::fs::remove_dir(out).map_err(|e| bad(out, format!("cannot replace the empty directory: {e}")))?;
        }
        std::fs::rename(&tmp, out)
            .map_err(|e| bad(out, format!("cannot move the finished dataset into place: {e}")))?;
        let s = &ds.splits;
        Ok(ImportSummary {
            cameras: ds.cameras.len(),
            timesteps: ds.frames.len(),
            images,
            splits: [s.train.clone(), s.novel_view.clone(), s.novel_expression.clone()]
                .map(|s| (s.timesteps.len(), s.cameras.len())),
            seconds: start.elapsed().as_secs_f64(),
        })
    });
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}
