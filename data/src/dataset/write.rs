//! Writing datasets: incrementally ([`DatasetWriter`]) or all at once ([`write`]).
//!
//! File names: `template.obj`, `meshes/{timestep:05}.obj`,
//! `images/{timestep:05}_{camera index:02}.png`, `dataset.json` (written last). Every file
//! goes through a temporary sibling and a rename, so nothing already written is lost when a
//! write fails.

use super::error::DatasetError;
use super::format::{FlameJson, FrameJson, Manifest, SplitJson, SplitsJson};
use super::obj::to_obj_string;
use super::{encode_png, Dataset, Split, Template, FORMAT_VERSION, MANIFEST};
use crate::write_atomic;
use std::path::{Path, PathBuf};

pub fn mesh_path(timestep: u32) -> String {
    format!("meshes/{timestep:05}.obj")
}

pub fn image_path(timestep: u32, camera_index: usize) -> String {
    format!("images/{timestep:05}_{camera_index:02}.png")
}

#[derive(Debug, Clone)]
pub struct DatasetWriter {
    dir: PathBuf,
}

impl DatasetWriter {
    pub fn create(dir: impl AsRef<Path>) -> Result<DatasetWriter, DatasetError> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(|e| DatasetError::Write { path: dir.clone(), message: e.to_string() })?;
        Ok(DatasetWriter { dir })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn put(&self, rel: &str, bytes: &[u8]) -> Result<(), DatasetError> {
        let path = self.dir.join(rel);
        write_atomic(&path, bytes).map_err(|e| DatasetError::Write { path, message: e.to_string() })
    }

    pub fn write_template(&self, rel: &str, t: &Template) -> Result<(), DatasetError> {
        self.put(rel, to_obj_string(&t.positions, &t.faces, Some((&t.uvs, &t.face_uvs))).as_bytes())
    }

    pub fn write_mesh(&self, rel: &str, vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Result<(), DatasetError> {
        self.put(rel, to_obj_string(vertices, faces, None).as_bytes())
    }

    /// Writes an 8-bit RGB image as PNG.
    pub fn write_image(&self, rel: &str, width: u32, height: u32, rgb: &[u8]) -> Result<(), DatasetError> {
        let bytes = encode_png(rgb, width, height)
            .map_err(|e| DatasetError::Write { path: self.dir.join(rel), message: e.0 })?;
        self.put(rel, &bytes)
    }

    /// Writes `dataset.json`; call last.
    pub fn finish(&self, manifest: &Manifest) -> Result<(), DatasetError> {
        let mut text = serde_json::to_string_pretty(manifest)
            .map_err(|e| DatasetError::Write { path: self.dir.join(MANIFEST), message: e.to_string() })?;
        text.push('\n');
        self.put(MANIFEST, text.as_bytes())
    }
}

fn split_json(s: &Split) -> SplitJson {
    SplitJson { timesteps: s.timesteps.clone(), cameras: s.cameras.clone() }
}

/// The manifest describing `dataset` (paths as recorded in it).
pub fn manifest_of(dataset: &Dataset) -> Manifest {
    Manifest {
        version: FORMAT_VERSION,
        template: dataset.template_path.clone(),
        background: dataset.background,
        cameras: dataset.cameras.clone(),
        frames: dataset
            .frames
            .iter()
            .map(|f| FrameJson {
                timestep: f.timestep,
                mesh: f.mesh.clone(),
                expression: f.expression.clone(),
                pose: f.pose.clone(),
                emotion: f.emotion.clone(),
                images: f.images.iter().map(|(k, v)| (k.clone(), v.path.clone())).collect(),
                translation: f.translation,
            })
            .collect(),
        splits: SplitsJson {
            train: split_json(&dataset.splits.train),
            novel_view: split_json(&dataset.splits.novel_view),
            novel_expression: split_json(&dataset.splits.novel_expression),
        },
        flame: dataset
            .flame
            .as_ref()
            .map(|id| FlameJson { shape: id.shape.clone(), static_offset: id.static_offset.clone() }),
    }
}

/// Writes a whole dataset (with its images, which must have been kept) under `dir`.
pub fn write(dataset: &Dataset, dir: impl AsRef<Path>) -> Result<(), DatasetError> {
    let w = DatasetWriter::create(dir)?;
    w.write_template(&dataset.template_path, &dataset.template)?;
    for f in &dataset.frames {
        w.write_mesh(&f.mesh, &f.vertices, &dataset.template.faces)?;
        for img in f.images.values() {
            w.write_image(&img.path, img.width, img.height, &img.rgb)?;
        }
    }
    w.finish(&manifest_of(dataset))
}
