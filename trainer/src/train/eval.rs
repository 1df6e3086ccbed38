//! `texavatars eval`: image metrics of a trained run on one split of its dataset.
//!
//! The run's checkpoint is restored; every view of the split (or at most `max_views` of them,
//! spread over it) is rendered and compared with its ground truth by the engine's loss kernel
//! (`engine::kernels::loss`, on the GPU), which writes `[loss, l1, ssim, mse]`:
//!
//! - PSNR `= −10·log10(mse)` per image (images in `[0, 1]`, the mean over pixels and channels);
//! - SSIM: the kernel's mean SSIM — exactly 3DGS `ssim()` (11×11 Gaussian window, σ = 1.5,
//!   zero padding, C1 = 0.01², C2 = 0.03², averaged over pixels and channels; DESIGN §6);
//! - LPIPS: not computed yet (`lpips` is `null` in the JSON, absent from the table).
//!
//! The mean and the sample standard deviation (n − 1; 0 for one view) over the views go to a
//! table on stdout and to `RUN/eval_<split>.json` (written atomically) with every view's
//! values.

use std::path::{Path, PathBuf};

use engine::Context;
use serde::Serialize;

use super::snapshot::trainer_from_run;
use super::trainer::psnr;

/// The splits `eval` knows.
pub const SPLITS: [&str; 3] = ["novel_view", "novel_expression", "train"];

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// The run directory.
    pub run: PathBuf,
    /// The dataset (default: the one the checkpoint names).
    pub data: Option<PathBuf>,
    /// One of [`SPLITS`].
    pub split: String,
    /// Evaluate at most this many views (spread over the split); 0: all.
    pub max_views: usize,
}

/// Mean and sample standard deviation.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub std: f64,
}

impl MeanStd {
    /// Of `v` (not empty).
    pub fn of(v: &[f64]) -> Self {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        Self { mean, std: var.sqrt() }
    }
}

/// One view's metrics.
#[derive(Debug, Clone, Serialize)]
pub struct ViewMetrics {
    /// The frame's timestep and the camera id.
    pub timestep: u32,
    /// See `timestep`.
    pub camera: String,
    /// PSNR (dB), SSIM, L1.
    pub psnr: f64,
    /// See `psnr`.
    pub ssim: f64,
    /// See `psnr`.
    pub l1: f64,
}

/// `eval_<split>.json`.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// The split.
    pub split: String,
    /// The checkpoint evaluated and its iteration.
    pub checkpoint: String,
    /// See `checkpoint`.
    pub iteration: u32,
    /// Views evaluated, and in the split.
    pub views: usize,
    /// See `views`.
    pub split_views: usize,
    /// Image `(width, height)`.
    pub image: (u32, u32),
    /// PSNR (dB) over the views.
    pub psnr: MeanStd,
    /// SSIM over the views.
    pub ssim: MeanStd,
    /// LPIPS: not implemented yet (always `null`).
    pub lpips: Option<MeanStd>,
    /// How the metrics were computed.
    pub method: String,
    /// Every view.
    pub per_view: Vec<ViewMetrics>,
}

impl EvalReport {
    /// The stdout table.
    pub fn table(&self) -> String {
        let mut t = format!("{} of {} (iteration {}), {} of {} views, {}×{}\n", self.split, self.checkpoint, self.iteration, self.views, self.split_views, self.image.0, self.image.1);
        t += &format!("{:<10} {:>10} {:>8}\n", "metric", "mean", "std");
        t += &format!("{:<10} {:>10.3} {:>8.3}\n", "PSNR (dB)", self.psnr.mean, self.psnr.std);
        t += &format!("{:<10} {:>10.4} {:>8.4}\n", "SSIM", self.ssim.mean, self.ssim.std);
        t += "LPIPS      (not implemented yet)\n";
        t
    }
}

/// Evaluates (see the module docs) and writes `RUN/eval_<split>.json`.
pub fn evaluate_run(ctx: &Context, opts: &EvalOptions) -> Result<EvalReport, String> {
    if !SPLITS.contains(&opts.split.as_str()) {
        return Err(format!("unknown split {:?} (one of {})", opts.split, SPLITS.join(", ")));
    }
    let (ds, mut trainer, path) = trainer_from_run(ctx, &opts.run, opts.data.as_deref())?;
    let split = match opts.split.as_str() {
        "novel_view" => &ds.splits.novel_view,
        "novel_expression" => &ds.splits.novel_expression,
        _ => &ds.splits.train,
    };
    let all = ds.views(split);
    if all.is_empty() {
        return Err(format!("split {} of dataset {} has no views", opts.split, ds.dir.display()));
    }
    let max = if opts.max_views == 0 { all.len() } else { opts.max_views };
    let split_views = all.len();
    let views = super::run::spread(all, max);
    let mut per_view = Vec::with_capacity(views.len());
    for &(f, c) in &views {
        let v = trainer.evaluate_view(ctx, &ds, f, c)?;
        per_view.push(ViewMetrics { timestep: ds.frames[f].timestep, camera: ds.cameras[c].id.clone(), psnr: psnr(f64::from(v.mse)), ssim: f64::from(v.ssim), l1: f64::from(v.l1) });
    }
    let report = EvalReport {
        split: opts.split.clone(),
        checkpoint: path.display().to_string(),
        iteration: trainer.step,
        views: views.len(),
        split_views,
        image: trainer.data.size,
        psnr: MeanStd::of(&per_view.iter().map(|v| v.psnr).collect::<Vec<_>>()),
        ssim: MeanStd::of(&per_view.iter().map(|v| v.ssim).collect::<Vec<_>>()),
        lpips: None,
        method: "GPU loss kernel values [loss, l1, ssim, mse] per image: PSNR = -10 log10(mse), SSIM = 3DGS ssim() (11x11 Gaussian window, sigma 1.5)".into(),
        per_view,
    };
    let out = report_path(&opts.run, &opts.split);
    let json = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
    crate::write_atomic(&out, json.as_bytes()).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(report)
}

/// `RUN/eval_<split>.json`.
pub fn report_path(run: &Path, split: &str) -> PathBuf {
    run.join(format!("eval_{split}.json"))
}
