//! `texavatars play`: an avatar file driven by a sequence, rendered to PNGs by the forward-only
//! runtime ([`avatar::Renderer`]) — no checkpoint, trainer or training data.
//!
//! - The avatar: a file written by `texavatars export --avatar`.
//! - The driving sequence: a dataset v1 directory whose tracked meshes and expression / pose /
//!   emotion codes drive the avatar (its images are not decoded beyond validation and not
//!   used; its template must have the avatar's vertex count and faces). FLAME-parameter
//!   sequences are not taken yet: they need FLAME skinning on the GPU (issue 18, item 3).
//! - Cameras: ids of the avatar's training cameras (default: the first), at the training
//!   resolution; each distinct image size gets one renderer.
//! - Timesteps: as `render --frames` reads them (default: every frame of the sequence).
//!
//! Output: `OUT/t{timestep:04}_{camera}.png`, 8-bit RGB, frame-major, each written atomically.
//! Everything asked for is checked before the first file is written.

use std::path::{Path, PathBuf};
use std::time::Instant;

use avatar::{Avatar, FrameInput, Renderer};
use engine::Context;

use crate::camera::Camera;
use crate::dataset::{encode_png, load_with, Frame, LoadOptions};
use crate::model::views::rgb8_from_planar;
use crate::train::render::{file_name, parse_timesteps, resolve_frames};

/// What to play.
#[derive(Debug, Clone)]
pub struct PlayOptions {
    /// The avatar file.
    pub avatar: PathBuf,
    /// The driving sequence (a dataset v1 directory).
    pub drive: PathBuf,
    /// Timesteps of the sequence (`render --frames` syntax; default: all).
    pub frames: Option<String>,
    /// Training-camera ids of the avatar (empty: the first).
    pub cameras: Vec<String>,
    /// The output directory.
    pub out: PathBuf,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct PlaySummary {
    /// PNGs written.
    pub images: usize,
    /// Frames of the sequence played.
    pub frames: usize,
    /// Camera ids used.
    pub cameras: Vec<String>,
    /// Seconds in the renderer (GPU work and readback), and in the whole loop.
    pub render_seconds: f64,
    /// See `render_seconds`.
    pub seconds: f64,
    /// GPU memory the avatar and its renderers hold, bytes.
    pub gpu_bytes: u64,
}

/// Plays (module docs); `progress(done, total)` is called after every image.
pub fn play(ctx: &Context, opts: &PlayOptions, progress: &mut dyn FnMut(u64, u64)) -> Result<PlaySummary, String> {
    let ranges = opts.frames.as_deref().map(parse_timesteps).transpose()?;
    let driver = driving_sequence(&opts.drive)?;
    let before = ctx.allocated_bytes();
    let avatar = Avatar::load(ctx, &opts.avatar).map_err(|e| e.to_string())?;
    let t = &avatar.file().template;
    if driver.template.positions.len() != t.positions.len() || driver.template.faces != t.faces {
        return Err(format!(
            "the driving sequence {} has {} vertices and {} faces; the avatar's template has {} and {} (or other faces): it drives avatars of its own topology only",
            opts.drive.display(),
            driver.template.positions.len(),
            driver.template.faces.len(),
            t.positions.len(),
            t.faces.len()
        ));
    }
    let frames = match &ranges {
        Some(r) => resolve_frames(&driver, r)?,
        None => (0..driver.frames.len()).collect(),
    };
    if frames.is_empty() {
        return Err(format!("the driving sequence {} has no frames", opts.drive.display()));
    }
    let known = || avatar.file().cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ");
    let ids: Vec<String> = match &opts.cameras[..] {
        [] => vec![avatar.file().cameras.first().ok_or("the avatar file has no cameras; name one")?.id.clone()],
        ids => ids.to_vec(),
    };
    let mut cameras = Vec::new();
    for id in &ids {
        let camera = avatar
            .file()
            .training_camera(id)
            .ok_or_else(|| format!("the avatar has no camera {id:?} (its cameras: {})", known()))?;
        cameras.push(camera);
    }
    let mut renderers: Vec<Renderer> = Vec::new();
    for c in &cameras {
        if !renderers.iter().any(|r| r.size() == (c.width, c.height)) {
            renderers.push(Renderer::new(ctx, &avatar, c.width, c.height).map_err(|e| e.to_string())?);
        }
    }
    let gpu_bytes = ctx.allocated_bytes().saturating_sub(before);
    let total = (frames.len() * cameras.len()) as u64;
    let (t0, mut render_seconds, mut done) = (Instant::now(), 0.0, 0);
    for &f in &frames {
        let fr = &driver.frames[f];
        for camera in &cameras {
            let renderer =
                renderers.iter_mut().find(|r| r.size() == (camera.width, camera.height)).expect("made above");
            let input = frame_input(fr, camera);
            let t = Instant::now();
            let image = renderer
                .render(ctx, &avatar, &input)
                .map_err(|e| format!("timestep {} of {}: {e}", fr.timestep, opts.drive.display()))?;
            render_seconds += t.elapsed().as_secs_f64();
            let (w, h) = (camera.width, camera.height);
            let png = encode_png(&rgb8_from_planar(&image, w as usize, h as usize), w, h)?;
            let path = opts.out.join(file_name(fr.timestep, &camera.id));
            crate::write_atomic(&path, &png).map_err(|e| format!("{}: {e}", path.display()))?;
            done += 1;
            progress(done, total);
        }
    }
    Ok(PlaySummary {
        images: total as usize,
        frames: frames.len(),
        cameras: ids,
        render_seconds,
        seconds: t0.elapsed().as_secs_f64(),
        gpu_bytes,
    })
}

/// The runtime's input for dataset frame `fr` (its tracked mesh and codes) seen by `camera`.
pub fn frame_input<'a>(fr: &'a Frame, camera: &'a Camera) -> FrameInput<'a> {
    FrameInput { vertices: &fr.vertices, expression: &fr.expression, pose: &fr.pose, emotion: &fr.emotion, camera }
}

/// The dataset v1 directory at `path`, or why it cannot drive.
fn driving_sequence(path: &Path) -> Result<crate::dataset::Dataset, String> {
    if path.is_file() {
        return Err(format!(
            "{}: FLAME-parameter sequences cannot drive an avatar yet (FLAME skinning on the GPU is still to come); give a dataset v1 directory",
            path.display()
        ));
    }
    load_with(path, &LoadOptions { keep_images: false, threads: 0 }).map_err(|e| e.to_string())
}
