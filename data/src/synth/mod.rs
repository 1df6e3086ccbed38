//! The built-in synthetic dataset: a procedural, UV-mapped, expressive head, scripted
//! performances, a 16-camera rig and ground-truth images from the CPU reference renderer.
//!
//! * [`HeadModel::new`] builds the head from a seed (no external files): a closed mesh of
//!   ~15k triangles ([`mesh`]), its UV layout, expression blendshapes and pose skinning
//!   ([`blend`]), an albedo texture with expression layers ([`texture`]).
//! * [`generate`] writes a dataset in format v1 ([`crate::dataset`]): training frames
//!   (timesteps `0..train_frames`) and held-out free frames after them, every frame seen by
//!   all 16 cameras; splits `train` (training frames, all cameras but the held-out one),
//!   `novel_view` (training frames, the held-out camera), `novel_expression` (free frames,
//!   all cameras).
//! * Output depends only on the [`SynthConfig`] (not on the thread count): the same seed
//!   gives the same bytes.

pub mod blend;
pub mod mesh;
pub mod noise;
pub mod rig;
pub mod sequence;
pub mod shape;
pub mod texture;

use crate::camera::Camera;
use crate::dataset::{
    image_path, mesh_path, DatasetError, DatasetWriter, FrameJson, Manifest, SplitJson, SplitsJson, Template,
};
use crate::render_ref::{self, Image, Settings, Texture};
use glam::Vec3;
use std::path::Path;
use std::time::Instant;

pub use blend::{EXPRESSION_NAMES, JAW_OPEN_ANGLE, N_EXPR};
pub use rig::{HELD_OUT_CAMERA, NUM_CAMERAS};
pub use sequence::Code;

/// Everything that determines a generated dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    pub width: u32,
    pub height: u32,
    pub train_frames: usize,
    pub free_frames: usize,
    pub seed: u64,
    /// Supersampling per axis of the reference renderer.
    pub ssaa: u32,
    pub texture_size: usize,
    /// Mesh resolution: vertices around the head and rows from pole to pole.
    pub columns: usize,
    pub rows: usize,
    /// Worker threads (0: one per core); does not change the output.
    pub threads: usize,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            width: 256,
            height: 256,
            train_frames: 40,
            free_frames: 12,
            seed: 0,
            ssaa: 3,
            texture_size: 1024,
            columns: 96,
            rows: 80,
            threads: 0,
        }
    }
}

impl SynthConfig {
    /// The smallest head the host-frame tests render: two training frames and one free frame of
    /// `width × height` at one sample per pixel, a 64² texture and a 40 × 32 mesh, seed 11.
    pub const fn thumbnail(width: u32, height: u32) -> Self {
        SynthConfig {
            width,
            height,
            train_frames: 2,
            free_frames: 1,
            seed: 11,
            ssaa: 1,
            texture_size: 64,
            columns: 40,
            rows: 32,
            threads: 0,
        }
    }
}

/// The procedural head: rest mesh, UVs, rig and texture.
#[derive(Clone, Debug)]
pub struct HeadModel {
    pub shape: shape::Shape,
    pub mesh: mesh::GridMesh,
    pub rig: blend::Rig,
    pub texture: texture::TextureModel,
}

fn threads_for(n: usize) -> usize {
    if n == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        n
    }
}

impl HeadModel {
    pub fn new(seed: u64, columns: usize, rows: usize, texture_size: usize, threads: usize) -> HeadModel {
        let shape = shape::Shape::from_seed(seed);
        let mesh = mesh::build(&shape, columns, rows);
        let rig = blend::Rig::new(&shape, &mesh.params, &mesh.positions);
        let texture = texture::TextureModel::new(&shape, &mesh.rows, seed, texture_size, threads_for(threads));
        HeadModel { shape, mesh, rig, texture }
    }

    pub fn from_config(c: &SynthConfig) -> HeadModel {
        HeadModel::new(c.seed, c.columns, c.rows, c.texture_size, c.threads)
    }

    pub fn template(&self) -> Template {
        Template {
            positions: self.mesh.positions.iter().map(|p| p.to_array()).collect(),
            uvs: self.mesh.uvs.clone(),
            faces: self.mesh.faces.clone(),
            face_uvs: self.mesh.face_uvs.clone(),
        }
    }

    /// Vertices for a code (ψ, θ).
    pub fn vertices(&self, code: &Code) -> Vec<Vec3> {
        self.rig.deform(&code.expression, &code.pose)
    }

    /// Albedo for an expression.
    pub fn albedo(&self, expression: &[f32]) -> Texture {
        self.texture.compose(expression)
    }

    /// Renders the head with vertices `v` and albedo `tex` from `camera`.
    pub fn render(&self, v: &[Vec3], tex: &Texture, camera: &Camera, settings: &Settings) -> Image {
        let mesh = render_ref::Mesh {
            positions: v,
            faces: &self.mesh.faces,
            uvs: &self.mesh.uvs,
            face_uvs: &self.mesh.face_uvs,
        };
        render_ref::render(&mesh, tex, camera, settings)
    }
}

/// What [`generate`] produced.
#[derive(Clone, Debug)]
pub struct Summary {
    pub frames: usize,
    pub images: usize,
    pub seconds: f64,
}

pub const TEMPLATE: &str = "template.obj";

/// The codes of all frames: training first, then free.
pub fn codes(config: &SynthConfig) -> Vec<Code> {
    let mut all = sequence::training(config.train_frames);
    all.extend(sequence::free(config.free_frames));
    all
}

/// Generates the synthetic dataset into `out` (see the module comment).
pub fn generate(config: &SynthConfig, out: &Path) -> Result<Summary, DatasetError> {
    let start = Instant::now();
    let head = HeadModel::from_config(config);
    let cameras = rig::cameras(config.width, config.height);
    let writer = DatasetWriter::create(out)?;
    writer.write_template(TEMPLATE, &head.template())?;
    let settings = Settings { ssaa: config.ssaa, threads: 1, ..Settings::default() };
    let threads = threads_for(config.threads).min(cameras.len());
    let codes = codes(config);
    let mut frames = Vec::new();
    for (t, code) in codes.iter().enumerate() {
        let t = t as u32;
        let v = head.vertices(code);
        let verts: Vec<[f32; 3]> = v.iter().map(|p| p.to_array()).collect();
        writer.write_mesh(&mesh_path(t), &verts, &head.mesh.faces)?;
        let tex = head.albedo(&code.expression);
        // Cameras are independent, so each thread renders and writes whole images.
        let next = std::sync::atomic::AtomicUsize::new(0);
        std::thread::scope(|scope| -> Result<(), DatasetError> {
            let work = || -> Result<(), DatasetError> {
                loop {
                    let ci = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(cam) = cameras.get(ci) else { return Ok(()) };
                    let img = head.render(&v, &tex, cam, &settings);
                    writer.write_image(&image_path(t, ci), cam.width, cam.height, &img.to_rgb8())?;
                }
            };
            let handles: Vec<_> = (1..threads).map(|_| scope.spawn(work)).collect();
            let mut result = work();
            for h in handles {
                let r = h.join().expect("render thread panicked");
                result = result.and(r);
            }
            result
        })?;
        frames.push(FrameJson {
            timestep: t,
            mesh: mesh_path(t),
            expression: code.expression.clone(),
            pose: code.pose.to_vec(),
            emotion: Vec::new(),
            images: cameras.iter().enumerate().map(|(ci, c)| (c.id.clone(), image_path(t, ci))).collect(),
            translation: None,
        });
    }
    let ids: Vec<String> = cameras.iter().map(|c| c.id.clone()).collect();
    let train_t: Vec<u32> = (0..config.train_frames as u32).collect();
    let free_t: Vec<u32> = (config.train_frames as u32..codes.len() as u32).collect();
    let held = ids[HELD_OUT_CAMERA].clone();
    let manifest = Manifest {
        version: crate::dataset::FORMAT_VERSION,
        template: TEMPLATE.into(),
        background: Settings::default().background,
        cameras: cameras.to_vec(),
        frames,
        splits: SplitsJson {
            train: SplitJson {
                timesteps: train_t.clone(),
                cameras: ids.iter().filter(|c| **c != held).cloned().collect(),
            },
            novel_view: SplitJson { timesteps: train_t, cameras: vec![held] },
            novel_expression: SplitJson { timesteps: free_t, cameras: ids.clone() },
        },
        flame: None,
    };
    writer.finish(&manifest)?;
    Ok(Summary { frames: codes.len(), images: codes.len() * cameras.len(), seconds: start.elapsed().as_secs_f64() })
}
