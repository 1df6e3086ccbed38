//! `texavatars export`: the kept Gaussians of one frame of a trained run as a 3DGS PLY.
//!
//! Render-free: the run's checkpoint is restored into a [`Trainer`], then only the decoders,
//! the lift and the grid sample run for the frame ([`Pipeline::record_gaussians`]); the
//! splatting inputs are read back — means, covariances `(xx, xy, xz, yy, yz, zz)`, colours and
//! sigmoid opacities, all in world space — and written with [`write_3dgs_ply`]. The
//! appearance decoder takes a view direction map, so colours depend on the camera chosen
//! (the first training camera unless one is named).
//!
//! [`Pipeline::record_gaussians`]: crate::train::pipeline::Pipeline::record_gaussians

use std::path::{Path, PathBuf};
use std::time::Instant;

use engine::Context;

use super::ply::{write_3dgs_ply, Gaussians3d};
use crate::dataset::Dataset;
use crate::progress::Progress;
use crate::train::snapshot::trainer_from_run;
use crate::train::Trainer;

/// What to export.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// The run directory (its `checkpoint.bin`).
    pub run: PathBuf,
    /// The dataset (default: the one the checkpoint names).
    pub data: Option<PathBuf>,
    /// The frame's timestep.
    pub frame: u32,
    /// The camera id for the view-dependent colours (default: the first training camera).
    pub camera: Option<String>,
    /// The PLY to write.
    pub out: PathBuf,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct ExportSummary {
    /// Gaussians written (the kept samples, `N`).
    pub gaussians: usize,
    /// The camera used for the colours.
    pub camera: String,
    /// The checkpoint's iteration.
    pub iteration: u32,
    /// Seconds for the decoders and readback, and for writing the file.
    pub compute_seconds: f64,
    /// See `compute_seconds`.
    pub write_seconds: f64,
}

/// The index of frame `timestep` and of camera `id` (or the first training camera) in `ds`.
pub fn frame_and_camera(ds: &Dataset, timestep: u32, id: Option<&str>) -> crate::Result<(usize, usize)> {
    let f = ds.frame_index(timestep)?;
    let c = match id {
        Some(id) => ds.camera_index(id)?,
        None => ds.camera_index(
            ds.splits.train.cameras.first().ok_or_else(|| crate::Error::input("the train split has no cameras"))?,
        )?,
    };
    Ok((f, c))
}

/// The kept Gaussians of frame `f` with colours seen from camera `c`, at the trainer's
/// current parameters.
pub fn frame_gaussians(ctx: &Context, t: &Trainer, f: usize, c: usize) -> crate::Result<Gaussians3d> {
    let mut rec = ctx.recorder()?;
    t.pipeline.record_gaussians(&mut rec, t.step_inputs(), f, c);
    let [means, samples, colors, opacities] = t.pipeline.gaussian_buffers();
    let reads = [rec.download(means)?, rec.download(samples)?, rec.download(colors)?, rec.download(opacities)?];
    ctx.submit(rec)?.wait()?;
    let [means, samples, colors, opacities] = reads.map(|r| r.read());
    let n = t.pipeline.n_gaussians();
    // Planar `[C][N]` on the GPU; one entry per Gaussian in the PLY.
    let at = |v: &[f32], ch: usize, i: usize| v[ch * n + i];
    Ok(Gaussians3d {
        means: (0..n).map(|i| [0, 1, 2].map(|k| at(&means, k, i))).collect(),
        covariances: (0..n).map(|i| [0, 1, 2, 3, 4, 5].map(|k| at(&samples, k, i))).collect(),
        colors: (0..n).map(|i| [0, 1, 2].map(|k| at(&colors, k, i))).collect(),
        opacities: opacities[..n].to_vec(),
    })
}

/// Exports (see the module docs).
pub fn export_frame(ctx: &Context, opts: &ExportOptions, progress: &mut dyn Progress) -> crate::Result<ExportSummary> {
    let (ds, trainer, _) = trainer_from_run(ctx, &opts.run, opts.data.as_deref(), progress)?;
    let (f, c) = frame_and_camera(&ds, opts.frame, opts.camera.as_deref())?;
    let t0 = Instant::now();
    let g = frame_gaussians(ctx, &trainer, f, c)?;
    let t1 = Instant::now();
    write_3dgs_ply(&opts.out, &g).map_err(|e| with_path(&opts.out, e))?;
    Ok(ExportSummary {
        gaussians: g.means.len(),
        camera: ds.cameras[c].id.clone(),
        iteration: trainer.step,
        compute_seconds: (t1 - t0).as_secs_f64(),
        write_seconds: t1.elapsed().as_secs_f64(),
    })
}

fn with_path(path: &Path, e: super::ply::PlyError) -> crate::Error {
    match e {
        super::ply::PlyError::Io { source, .. } => crate::Error::io(path, source),
        other => crate::Error::Input(format!("{}: {other}", path.display())),
    }
}
