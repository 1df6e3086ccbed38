//! Loading and validating a dataset directory.
//!
//! Every check runs before anything is returned, and every problem found is reported
//! (with the file it concerns) in one [`DatasetErrors`]. Only problems that make the rest
//! meaningless stop early: an unreadable or unparsable `dataset.json`, or an unsupported
//! version. Frames (mesh and images) are read in parallel.

use super::error::{DatasetError, DatasetErrors};
use super::format::{FrameJson, Manifest, SplitJson};
use super::obj::{parse_obj, ObjMesh};
use super::{
    decode_png, Camera, Dataset, Frame, FrameImage, Split, Splits, Template, EMOTION_DIM, EXPRESSION_DIM,
    FORMAT_VERSION, MANIFEST, POSE_DIM,
};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;

#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Keep decoded images in memory (otherwise they are decoded, checked and dropped).
    pub keep_images: bool,
    /// Worker threads; 0 means one per available core.
    pub threads: usize,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { keep_images: true, threads: 0 }
    }
}

/// The most bytes a dataset file (manifest, mesh, image) may have: far above a 4096² PNG or a
/// FLAME-sized OBJ, and a bound on what a manifest naming `/dev/zero` or a huge file costs.
pub const MAX_FILE_BYTES: u64 = 128 << 20;

/// The file's bytes, refused (an `InvalidData` error naming the cap) past [`MAX_FILE_BYTES`].
fn read_capped(path: &Path) -> std::io::Result<Vec<u8>> {
    use std::io::Read as _;
    let file = std::fs::File::open(path)?;
    let meta = file.metadata()?;
    // A device or a FIFO (`/dev/zero`) is refused before a byte is read, and a file whose size
    // is past the cap before it is read; the `take` still bounds a file that grows meanwhile.
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "not a regular file (a device, FIFO or directory)",
        ));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than {MAX_FILE_BYTES} bytes, the most a dataset file may have"),
        ));
    }
    let mut bytes = Vec::new();
    file.take(MAX_FILE_BYTES + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than {MAX_FILE_BYTES} bytes, the most a dataset file may have"),
        ));
    }
    Ok(bytes)
}

pub(crate) fn io_error(path: &Path, referenced_by: &str, e: std::io::Error) -> DatasetError {
    if e.kind() == std::io::ErrorKind::NotFound {
        DatasetError::Missing { path: path.to_path_buf(), referenced_by: referenced_by.to_string() }
    } else {
        DatasetError::Unreadable { path: path.to_path_buf(), message: e.to_string() }
    }
}

/// Loads `dir` with default options (images kept).
pub fn load(dir: impl AsRef<Path>) -> Result<Dataset, DatasetErrors> {
    load_with(dir, &LoadOptions::default())
}

fn fail(dir: &Path, errors: Vec<DatasetError>) -> DatasetErrors {
    DatasetErrors { dir: dir.to_path_buf(), errors }
}

pub fn load_with(dir: impl AsRef<Path>, options: &LoadOptions) -> Result<Dataset, DatasetErrors> {
    let dir = dir.as_ref();
    let mpath = dir.join(MANIFEST);
    let bytes = read_capped(&mpath).map_err(|e| fail(dir, vec![io_error(&mpath, "the dataset directory", e)]))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        fail(dir, vec![DatasetError::Manifest { path: mpath.clone(), message: format!("not UTF-8 text: {e}") }])
    })?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| fail(dir, vec![DatasetError::Manifest { path: mpath.clone(), message: e.to_string() }]))?;
    match value.get("version") {
        Some(v) if v.as_u64() == Some(FORMAT_VERSION as u64) => {}
        other => {
            let found = other.map_or("(none)".to_string(), |v| v.to_string());
            return Err(fail(
                dir,
                vec![DatasetError::UnsupportedVersion { path: mpath, found, supported: FORMAT_VERSION }],
            ));
        }
    }
    let manifest: Manifest = serde_json::from_value(value)
        .map_err(|e| fail(dir, vec![DatasetError::Manifest { path: mpath.clone(), message: e.to_string() }]))?;

    let mut errors = Vec::new();
    if manifest.background.iter().any(|c| !c.is_finite()) {
        errors.push(DatasetError::NonFinite { path: mpath.clone(), what: "background".into() });
    }
    let cameras = check_cameras(&mpath, &manifest, &mut errors);
    let tpath = dir.join(&manifest.template);
    let template = match read_mesh(&tpath, MANIFEST) {
        Ok(mesh) => check_template(&tpath, mesh, &mut errors),
        Err(e) => {
            errors.push(e);
            None
        }
    };
    let frames = load_frames(dir, &mpath, &manifest, &cameras, template.as_ref(), options, &mut errors);
    let splits = check_splits(&mpath, &manifest, &cameras, &mut errors);
    let flame = check_flame(&mpath, &manifest, template.as_ref(), &mut errors);
    if !errors.is_empty() {
        return Err(fail(dir, errors));
    }
    Ok(Dataset {
        dir: dir.to_path_buf(),
        background: manifest.background,
        template_path: manifest.template.clone(),
        template: template.expect("no errors means the template loaded"),
        cameras,
        frames,
        splits,
        flame,
    })
}

/// The manifest's FLAME identity, and each frame's translation present exactly with it.
fn check_flame(
    mpath: &Path,
    m: &Manifest,
    template: Option<&Template>,
    errors: &mut Vec<DatasetError>,
) -> Option<crate::flame::FlameIdentity> {
    let bad = |message: String| DatasetError::Manifest { path: mpath.to_path_buf(), message };
    for f in &m.frames {
        let frame_bad =
            |problem: String| DatasetError::BadFrame { path: mpath.to_path_buf(), timestep: f.timestep, problem };
        match (&m.flame, f.translation) {
            (Some(_), None) => errors.push(frame_bad(
                "has no `translation`; with a `flame` identity every frame carries its FLAME translation".into(),
            )),
            (None, Some(_)) => {
                errors.push(frame_bad("has a `translation` but the manifest has no `flame` identity".into()))
            }
            (_, Some(t)) if t.iter().any(|x| !x.is_finite()) => {
                errors.push(frame_bad(format!("translation {t:?} is not finite")))
            }
            _ => {}
        }
    }
    let flame = m.flame.as_ref()?;
    let mut ok = true;
    if let Some(k) = flame.shape.iter().position(|x| !x.is_finite()) {
        errors.push(bad(format!("flame.shape[{k}] is not finite ({})", flame.shape[k])));
        ok = false;
    }
    if let Some(offset) = &flame.static_offset {
        if let Some(k) = offset.iter().position(|r| r.iter().any(|x| !x.is_finite())) {
            errors.push(bad(format!("flame.static_offset row {k} is not finite ({:?})", offset[k])));
            ok = false;
        }
        if let Some(t) = template.filter(|t| t.positions.len() != offset.len()) {
            errors.push(bad(format!(
                "flame.static_offset has {} rows; the template has {} vertices",
                offset.len(),
                t.positions.len()
            )));
            ok = false;
        }
    }
    ok.then(|| crate::flame::FlameIdentity { shape: flame.shape.clone(), static_offset: flame.static_offset.clone() })
}

fn read_mesh(path: &Path, referenced_by: &str) -> Result<ObjMesh, DatasetError> {
    let bytes = read_capped(path).map_err(|e| io_error(path, referenced_by, e))?;
    parse_obj(path, &bytes)
}

fn check_cameras(mpath: &Path, m: &Manifest, errors: &mut Vec<DatasetError>) -> Vec<Camera> {
    let mut seen = HashSet::new();
    let mut out = Vec::new();
    for c in &m.cameras {
        let bad = |problem: &str| DatasetError::BadCamera {
            path: mpath.to_path_buf(),
            camera: c.id.clone(),
            problem: problem.into(),
        };
        if !seen.insert(c.id.clone()) {
            errors.push(bad("duplicate camera id"));
        }
        if c.width == 0 || c.height == 0 {
            errors.push(bad("image size is zero"));
        }
        let intr = [c.fx, c.fy, c.cx, c.cy];
        let w = &c.world_to_camera;
        if intr.iter().chain(w.iter().flatten()).any(|v| !v.is_finite()) {
            errors.push(DatasetError::NonFinite { path: mpath.to_path_buf(), what: format!("camera {}", c.id) });
        } else {
            if c.fx <= 0.0 || c.fy <= 0.0 {
                errors.push(bad("focal lengths must be positive"));
            }
            let r = [[w[0][0], w[0][1], w[0][2]], [w[1][0], w[1][1], w[1][2]], [w[2][0], w[2][1], w[2][2]]];
            let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
                - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
                + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
            let scale = r.iter().flatten().map(|v| v.abs()).fold(0.0f32, f32::max).max(f32::MIN_POSITIVE);
            if det.abs() <= 1e-6 * scale * scale * scale {
                errors.push(DatasetError::Extrinsics {
                    path: mpath.to_path_buf(),
                    camera: c.id.clone(),
                    reason: format!("rotation block has determinant {det}"),
                });
            }
            if w[3] != [0.0, 0.0, 0.0, 1.0] {
                errors.push(DatasetError::Extrinsics {
                    path: mpath.to_path_buf(),
                    camera: c.id.clone(),
                    reason: format!("last row is {:?}, not [0, 0, 0, 1]", w[3]),
                });
            }
        }
        out.push(c.clone());
    }
    if out.is_empty() {
        errors.push(DatasetError::Manifest { path: mpath.to_path_buf(), message: "no cameras".into() });
    }
    out
}

fn check_template(path: &Path, mesh: ObjMesh, errors: &mut Vec<DatasetError>) -> Option<Template> {
    let mut ok = true;
    if mesh.face_uvs.is_empty() {
        errors.push(DatasetError::MissingUvs { path: path.to_path_buf() });
        ok = false;
    }
    if mesh.positions.iter().flatten().any(|v| !v.is_finite()) {
        errors.push(DatasetError::NonFinite { path: path.to_path_buf(), what: "vertex positions".into() });
        ok = false;
    }
    if mesh.uvs.iter().flatten().any(|v| !v.is_finite()) {
        errors.push(DatasetError::NonFinite { path: path.to_path_buf(), what: "texture coordinates".into() });
        ok = false;
    }
    ok.then_some(Template { positions: mesh.positions, uvs: mesh.uvs, faces: mesh.faces, face_uvs: mesh.face_uvs })
}

fn pad(v: &[f32], n: usize) -> Vec<f32> {
    let mut out = v.to_vec();
    out.resize(n, 0.0);
    out
}

/// Checks one frame's codes and files; returns the frame (even when broken, for the split
/// checks) and its problems.
fn load_frame(
    dir: &Path,
    mpath: &Path,
    f: &FrameJson,
    cameras: &[Camera],
    template: Option<&Template>,
    background: [f32; 3],
    keep: bool,
) -> (Frame, Vec<DatasetError>) {
    let mut errors = Vec::new();
    let bad = |problem: String| DatasetError::BadFrame { path: mpath.to_path_buf(), timestep: f.timestep, problem };
    if f.expression.len() > EXPRESSION_DIM {
        errors.push(bad(format!("expression has {} values, at most {EXPRESSION_DIM} allowed", f.expression.len())));
    }
    if !f.pose.is_empty() && f.pose.len() != POSE_DIM {
        errors.push(bad(format!("pose has {} values, expected {POSE_DIM}", f.pose.len())));
    }
    if f.emotion.len() > EMOTION_DIM {
        errors.push(bad(format!("emotion has {} values, at most {EMOTION_DIM} allowed", f.emotion.len())));
    }
    let referenced_by = format!("frame {} in {MANIFEST}", f.timestep);
    let mesh_path = dir.join(&f.mesh);
    let mut vertices = Vec::new();
    match read_mesh(&mesh_path, &referenced_by) {
        Err(e) => errors.push(e),
        Ok(mesh) => {
            if mesh.positions.iter().flatten().any(|v| !v.is_finite()) {
                errors.push(DatasetError::NonFinite { path: mesh_path.clone(), what: "vertex positions".into() });
            }
            if let Some(t) = template {
                if mesh.positions.len() != t.positions.len() {
                    errors.push(DatasetError::VertexCount {
                        path: mesh_path.clone(),
                        found: mesh.positions.len(),
                        expected: t.positions.len(),
                    });
                } else if mesh.faces != t.faces {
                    errors.push(DatasetError::Topology { path: mesh_path.clone() });
                }
            }
            vertices = mesh.positions;
        }
    }
    let mut images = BTreeMap::new();
    for (cam_id, rel) in &f.images {
        let path = dir.join(rel);
        let Some(cam) = cameras.iter().find(|c| &c.id == cam_id) else {
            errors.push(bad(format!("image {rel} is for unknown camera {cam_id}")));
            continue;
        };
        let bytes = match read_capped(&path) {
            Ok(b) => b,
            Err(e) => {
                errors.push(io_error(&path, &referenced_by, e));
                continue;
            }
        };
        match decode_png(&bytes, background) {
            Err(e) => errors.push(DatasetError::BadImage { path: path.clone(), message: e.0 }),
            Ok((w, h, rgb)) => {
                if (w, h) != (cam.width, cam.height) {
                    errors.push(DatasetError::ImageSize {
                        path: path.clone(),
                        camera: cam_id.clone(),
                        found_w: w,
                        found_h: h,
                        expected_w: cam.width,
                        expected_h: cam.height,
                    });
                }
                let rgb = if keep { rgb } else { Vec::new() };
                images.insert(cam_id.clone(), FrameImage { path: rel.clone(), width: w, height: h, rgb });
            }
        }
    }
    let frame = Frame {
        timestep: f.timestep,
        mesh: f.mesh.clone(),
        vertices,
        expression: pad(&f.expression, EXPRESSION_DIM),
        pose: pad(&f.pose, POSE_DIM),
        emotion: pad(&f.emotion, EMOTION_DIM),
        images,
        translation: f.translation,
    };
    (frame, errors)
}

fn load_frames(
    dir: &Path,
    mpath: &Path,
    m: &Manifest,
    cameras: &[Camera],
    template: Option<&Template>,
    options: &LoadOptions,
    errors: &mut Vec<DatasetError>,
) -> Vec<Frame> {
    let mut seen = HashSet::new();
    for f in &m.frames {
        if !seen.insert(f.timestep) {
            errors.push(DatasetError::BadFrame {
                path: mpath.to_path_buf(),
                timestep: f.timestep,
                problem: "duplicate timestep".into(),
            });
        }
    }
    let results = crate::parallel::map_in_order(&m.frames, options.threads, "frame loader", |f| {
        load_frame(dir, mpath, f, cameras, template, m.background, options.keep_images)
    });
    let mut frames = Vec::with_capacity(results.len());
    for (frame, errs) in results {
        errors.extend(errs);
        frames.push(frame);
    }
    frames
}

fn check_splits(mpath: &Path, m: &Manifest, cameras: &[Camera], errors: &mut Vec<DatasetError>) -> Splits {
    let s = &m.splits;
    let named: [(&str, &SplitJson); 3] =
        [("train", &s.train), ("novel_view", &s.novel_view), ("novel_expression", &s.novel_expression)];
    let unknown = |split: &str, kind: &str, member: String| DatasetError::UnknownSplitMember {
        path: mpath.to_path_buf(),
        split: split.into(),
        kind: kind.into(),
        member,
    };
    let frame_json: BTreeMap<u32, &FrameJson> = m.frames.iter().map(|f| (f.timestep, f)).collect();
    for (name, split) in named {
        for t in &split.timesteps {
            if !frame_json.contains_key(t) {
                errors.push(unknown(name, "timestep", t.to_string()));
            }
        }
        for c in &split.cameras {
            if !cameras.iter().any(|cam| &cam.id == c) {
                errors.push(unknown(name, "camera", c.clone()));
            }
        }
        // Every (timestep, camera) pair a split names must have an image.
        for t in &split.timesteps {
            let Some(f) = frame_json.get(t) else { continue };
            for c in &split.cameras {
                if cameras.iter().any(|cam| &cam.id == c) && !f.images.contains_key(c) {
                    errors.push(unknown(name, "image", format!("(timestep {t}, camera {c})")));
                }
            }
        }
    }
    if s.train.timesteps.is_empty() || s.train.cameras.is_empty() {
        errors.push(DatasetError::Manifest { path: mpath.to_path_buf(), message: "the train split is empty".into() });
    }
    let conv = |j: &SplitJson| Split { timesteps: j.timesteps.clone(), cameras: j.cameras.clone() };
    Splits { train: conv(&s.train), novel_view: conv(&s.novel_view), novel_expression: conv(&s.novel_expression) }
}
