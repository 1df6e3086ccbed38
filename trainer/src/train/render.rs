//! `texavatars render`: images of a trained run, one PNG per (frame, camera), optionally with
//! the frames of another dataset driving the avatar (cross-reenactment).
//!
//! Inputs:
//! - the run directory's checkpoint, restored into a [`Trainer`] on the dataset it names (or
//!   [`RenderOptions::data`]);
//! - timesteps: a comma list of timesteps and inclusive ranges (`0,3,10-20`,
//!   [`parse_timesteps`]), every one of them a frame of the dataset (a range with a gap is
//!   refused, naming the missing timestep); default: every frame. Listed twice, rendered once;
//! - camera ids of the avatar's dataset; default: the `novel_view` split's cameras (the
//!   held-out view shows what the avatar learned beyond its training views), or the first
//!   training camera when that split has none.
//!
//! Outputs: `OUT/t{timestep:04}_{camera}.png` (default `OUT`: `RUN/renders`, or
//! `RUN/reenact_<driving dir name>`), 8-bit RGB at training resolution (the dataset's image
//! size over the run's `downscale`); with `with_truth`, render | ground truth side by side
//! (2W × H). Frame-major order. Every request is checked (timesteps, cameras, the driving mesh,
//! the ground truth present) before the first file is written, so a refused command writes
//! nothing; files are written atomically and replace ones of the same name.
//!
//! Cross-reenactment ([`RenderOptions::drive`]): the driving dataset's meshes and codes
//! (expression, pose, emotion) replace the avatar's frames ([`ResidentData::drive_with`]) and
//! go through the same forward pipeline. Timesteps are then the driving dataset's; cameras
//! (pose, intrinsics, image size) stay the avatar's, by id: the driving dataset's cameras and
//! images are not used. Its template must have the avatar's vertex count and faces. By
//! default its meshes are used as tracked, so they carry the driver's head shape (the texture
//! and Gaussians are the avatar's). With a FLAME model file ([`RenderOptions::flame`]) and
//! FLAME parameters on both sides, the driver's expression and pose are transferred onto the
//! avatar's own shape instead ([`crate::drive`]); [`RenderSummary::mode`] says which ran.

use std::path::{Path, PathBuf};
use std::time::Instant;

pub use avatar::play::timesteps::{file_name, parse_timesteps, resolve_frames};
use engine::Context;

use super::snapshot::trainer_from_run;
use crate::dataset::{encode_png, Dataset, LoadOptions};
use crate::drive::{flame_drive, mode_for, transfer_meshes, DriveMode};
use crate::model::resident::ResidentData;
use crate::model::views::rgb8_from_planar;
use crate::progress::Progress;

/// What to render.
#[derive(Debug, Clone, Default)]
pub struct RenderOptions {
    /// The run directory (its `checkpoint.bin`).
    pub run: PathBuf,
    /// The avatar's dataset (default: the one the checkpoint names).
    pub data: Option<PathBuf>,
    /// Timesteps as [`parse_timesteps`] reads them (default: every frame).
    pub frames: Option<String>,
    /// Camera ids of the avatar's dataset (empty: the default, see the module docs).
    pub cameras: Vec<String>,
    /// A dataset v1 directory whose frames drive the avatar.
    pub drive: Option<PathBuf>,
    /// A FLAME model file: transfer the driver's FLAME parameters (with `drive`).
    pub flame: Option<PathBuf>,
    /// The output directory (default: see the module docs).
    pub out: Option<PathBuf>,
    /// Put the ground truth beside each render (not with `drive`: there is none).
    pub with_truth: bool,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct RenderSummary {
    /// PNGs written: frames × cameras.
    pub images: usize,
    /// See `images`.
    pub frames: usize,
    /// The camera ids used.
    pub cameras: Vec<String>,
    /// Render `(width, height)` (a side-by-side PNG is twice as wide).
    pub size: (u32, u32),
    /// The output directory.
    pub out: PathBuf,
    /// The checkpoint's iteration.
    pub iteration: u32,
    /// Seconds in [`Trainer::render`] (GPU work and readback), and in the whole loop (with PNG
    /// encoding and writing).
    ///
    /// [`Trainer::render`]: super::Trainer::render
    pub render_seconds: f64,
    /// See `render_seconds`.
    pub seconds: f64,
    /// How the driving frames posed the avatar (with `drive`).
    pub mode: Option<DriveMode>,
}

/// Camera indices of `ds` for `ids` (each once), or the default (module docs).
fn resolve_cameras(ds: &Dataset, ids: &[String]) -> crate::Result<Vec<usize>> {
    let defaults: Vec<String> = match (&ds.splits.novel_view.cameras[..], ds.splits.train.cameras.first()) {
        ([], Some(first)) => vec![first.clone()],
        (novel, _) => novel.to_vec(),
    };
    let ids = if ids.is_empty() { &defaults[..] } else { ids };
    if ids.is_empty() {
        return Err(crate::Error::Input(format!(
            "dataset {}: no split names a camera; pass --camera",
            ds.dir.display()
        )));
    }
    let mut out: Vec<usize> = Vec::new();
    for id in ids {
        let c = ds.camera_index(id)?;
        if !out.contains(&c) {
            out.push(c);
        }
    }
    Ok(out)
}

/// `RUN/renders`, or `RUN/reenact_<name>` for driving directory `drive`.
pub fn default_out(run: &Path, drive: Option<&Path>) -> PathBuf {
    let Some(drive) = drive else { return run.join("renders") };
    // Canonical first: `.` or a trailing slash have no useful file name of their own.
    let name = std::fs::canonicalize(drive).ok().and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
    run.join(format!("reenact_{}", name.unwrap_or_else(|| "driven".into())))
}

/// A PNG of two planar `[3][h][w]` images side by side.
pub fn side_by_side(left: &[f32], right: &[f32], w: usize, h: usize) -> crate::Result<Vec<u8>> {
    let (a, b) = (rgb8_from_planar(left, w, h), rgb8_from_planar(right, w, h));
    let mut out = Vec::with_capacity(2 * a.len());
    for y in 0..h {
        out.extend_from_slice(&a[3 * y * w..3 * (y + 1) * w]);
        out.extend_from_slice(&b[3 * y * w..3 * (y + 1) * w]);
    }
    Ok(encode_png(&out, 2 * w as u32, h as u32)?)
}

/// Renders (see the module docs).
pub fn render_run(ctx: &Context, opts: &RenderOptions, progress: &mut dyn Progress) -> crate::Result<RenderSummary> {
    if opts.with_truth && opts.drive.is_some() {
        return Err(crate::Error::input(
            "--with-truth compares with the avatar's own images; a driven render has no ground truth",
        ));
    }
    if opts.flame.is_some() && opts.drive.is_none() {
        return Err(crate::Error::input("--flame transfers a driver's FLAME parameters: it needs --drive"));
    }
    // The cheap checks first: a typo in --frames should not wait for the dataset to load.
    let ranges = opts.frames.as_deref().map(parse_timesteps).transpose()?;
    let (ds, mut trainer, _) = trainer_from_run(ctx, &opts.run, opts.data.as_deref(), progress)?;
    let mut mode = None;
    let driver = match &opts.drive {
        Some(dir) => {
            // Images are decoded to be validated, then dropped: only meshes and codes are used.
            let mut other = crate::dataset::load_with(dir, &LoadOptions { keep_images: false, threads: 0 })?;
            let m = mode_for(ds.flame.as_ref(), &other, opts.flame.as_deref());
            if let (DriveMode::FlameTransfer, Some(id), Some(flame)) = (&m, &ds.flame, &opts.flame) {
                let drive = flame_drive(ctx, &ds.template, id, flame)?;
                transfer_meshes(ctx, &drive, &mut other)?;
            }
            trainer.data.drive_with(ctx, &ds.template, &other)?;
            mode = Some(m);
            Some(other)
        }
        None => None,
    };
    let timeline = driver.as_ref().unwrap_or(&ds);
    let frames = match &ranges {
        Some(r) => resolve_frames(timeline, r)?,
        None => (0..timeline.frames.len()).collect(),
    };
    if frames.is_empty() {
        return Err(crate::Error::Input(format!("dataset {} has no frames", timeline.dir.display())));
    }
    let cameras = resolve_cameras(&ds, &opts.cameras)?;
    if opts.with_truth {
        for &f in &frames {
            if let Some(&c) = cameras.iter().find(|&&c| !ds.frames[f].images.contains_key(&ds.cameras[c].id)) {
                return Err(crate::Error::Input(format!(
                    "--with-truth: frame {} of dataset {} has no image for camera {}",
                    ds.frames[f].timestep,
                    ds.dir.display(),
                    ds.cameras[c].id
                )));
            }
        }
    }
    let out = opts.out.clone().unwrap_or_else(|| default_out(&opts.run, opts.drive.as_deref()));
    let (w, h) = trainer.data.size;
    let n = frames.len() * cameras.len();
    progress.start(n as u64);
    progress.stage("images");
    let (t0, mut render_seconds) = (Instant::now(), 0.0);
    for &f in &frames {
        for &c in &cameras {
            let t = Instant::now();
            let image = trainer.render(ctx, f, c)?;
            render_seconds += t.elapsed().as_secs_f64();
            let png = if opts.with_truth {
                side_by_side(
                    &image,
                    &ResidentData::target_image(&ds, f, c, trainer.cfg.downscale)?,
                    w as usize,
                    h as usize,
                )?
            } else {
                encode_png(&rgb8_from_planar(&image, w as usize, h as usize), w, h)?
            };
            let path = out.join(file_name(timeline.frames[f].timestep, &ds.cameras[c].id));
            crate::write_atomic(&path, &png).map_err(|e| crate::Error::io(&path, e))?;
            progress.advance(1);
        }
    }
    Ok(RenderSummary {
        images: n,
        frames: frames.len(),
        cameras: cameras.iter().map(|&c| ds.cameras[c].id.clone()).collect(),
        size: (w, h),
        out,
        iteration: trainer.step,
        render_seconds,
        seconds: t0.elapsed().as_secs_f64(),
        mode,
    })
}
