//! `texavatars eval --scales`: a trained run seen at other screen sizes than it was trained at
//! (issue 34: Gaussians fitted to the training pixels show gaps when rendered finer, and thicken
//! when rendered coarser).
//!
//! Per scale `s` (a multiple of the training resolution): the run's avatar (as `export --avatar`
//! makes it, in memory) renders every evaluated view of the split through the runtime
//! ([`avatar::Renderer`]) at `s` times the training size, with the camera's intrinsics of that
//! size, and the render is compared with the dataset's full-resolution image box-filtered down to
//! that size. The training images are the dataset's at downscale `D`, so scale `s` is downscale
//! `D / s`: it must be a whole number ≥ 1 (never upsampled ground truth); any other scale is
//! refused, naming the sizes, before anything renders.
//!
//! Metrics per view, float64 on the CPU: PSNR `= −10·log10(mse)` and 3DGS's SSIM
//! (`engine::kernels::loss::ssim::ssim_cpu`, the GPU loss kernel's reference); mean ± sample
//! standard deviation per scale go to a table and to `RUN/eval_<split>_scales.json` (atomically).
//! At scale 1 the render is `Trainer::render`'s bit for bit, so its PSNR is `eval`'s. The first
//! view of each scale is also written as a PNG, render | ground truth side by side
//! ([`sheet_path`]), for looking at what the numbers measure.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use avatar::camera::{project_camera, Camera};
use avatar::{Avatar, Renderer};
use engine::kernels::loss::ssim::ssim_cpu;
use engine::kernels::loss::ImageShape;
use engine::Context;
use serde::{Deserialize, Serialize};

use super::eval::{check_split, split_views, spread, MeanStd};
use super::trainer::psnr;
use crate::model::resident::ResidentData;
use crate::progress::Progress;

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct ScalesOptions {
    /// The run directory.
    pub run: PathBuf,
    /// The dataset (default: the one the checkpoint names).
    pub data: Option<PathBuf>,
    /// One of [`SPLITS`].
    pub split: String,
    /// Evaluate at most this many views (spread over the split); 0: all.
    pub max_views: usize,
    /// Multiples of the training resolution, e.g. `[0.5, 1, 2]`.
    pub scales: Vec<f64>,
}

/// One scale's row.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ScaleRow {
    /// The multiple of the training resolution.
    pub scale: f64,
    /// The dataset's images are box-filtered by this for the ground truth.
    pub downscale: u32,
    /// Image `(width, height)`.
    pub image: (u32, u32),
    /// PSNR (dB) over the views.
    pub psnr: MeanStd,
    /// SSIM over the views.
    pub ssim: MeanStd,
    /// Every view's `(timestep, camera, psnr, ssim)`.
    pub per_view: Vec<(u32, String, f64, f64)>,
}

/// `eval_<split>_scales.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ScalesReport {
    /// The split.
    pub split: String,
    /// The checkpoint's iteration.
    pub iteration: u64,
    /// The training images' downscale of the dataset's.
    pub training_downscale: u32,
    /// Views evaluated per scale.
    pub views: usize,
    /// Views in the split (`views` is all of them or a spread of `max_views`).
    pub split_views: usize,
    /// One row per scale, in the order asked.
    pub rows: Vec<ScaleRow>,
}

impl ScalesReport {
    /// The stdout table.
    pub fn table(&self) -> String {
        let mut t = format!(
            "{} at other sizes (iteration {}, {} views; trained at 1/{} of the dataset's resolution)\n",
            self.split, self.iteration, self.views, self.training_downscale
        );
        t += &format!("{:>6} {:>10} {:>16} {:>16}\n", "scale", "image", "PSNR (dB)", "SSIM");
        for r in &self.rows {
            let size = format!("{}×{}", r.image.0, r.image.1);
            t += &format!(
                "{:>6} {:>10} {:>16} {:>16}\n",
                r.scale,
                size,
                MeanStd::cell(Some(r.psnr), 2),
                MeanStd::cell(Some(r.ssim), 4)
            );
        }
        t
    }
}

/// The scales the demo evaluates at: half, the training size, twice and four times, as far as the
/// dataset's resolution allows ([`feasible_scales`]).
pub const STANDARD_SCALES: [f64; 4] = [0.5, 1.0, 2.0, 4.0];

/// Those of `scales` that a run trained at downscale `training` of `dataset_size` images can be
/// evaluated at.
pub fn feasible_scales(scales: &[f64], training: u32, dataset_size: (u32, u32)) -> Vec<f64> {
    scales.iter().copied().filter(|&s| scale_downscale(s, training, dataset_size).is_ok()).collect()
}

/// The downscale of the dataset's images that scale `scale` of training downscale `training` is,
/// or why there is none.
pub fn scale_downscale(scale: f64, training: u32, dataset_size: (u32, u32)) -> crate::Result<u32> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(crate::Error::Input(format!("scale {scale}: must be a finite number > 0")));
    }
    let d = f64::from(training) / scale;
    if d < 1.0 - 1e-9 {
        let (w, h) = dataset_size;
        return Err(crate::Error::Input(format!(
            "scale {scale}: {}×{} exceeds the dataset's {w}×{h} images (trained at 1/{training}; the ground truth is \
             never upsampled, so {} is the largest scale)",
            (f64::from(w) * scale / f64::from(training)).round(),
            (f64::from(h) * scale / f64::from(training)).round(),
            training
        )));
    }
    let rounded = d.round();
    if (d - rounded).abs() > 1e-9 {
        return Err(crate::Error::Input(format!(
            "scale {scale}: the training images are 1/{training} of the dataset's, so this scale is 1/{d:.4} of \
             them, which no box filter makes (a scale must divide {training} into a whole number)"
        )));
    }
    Ok(rounded as u32)
}

/// Evaluates (module docs) and writes `RUN/eval_<split>_scales.json`.
pub fn evaluate_scales(
    ctx: &Context,
    opts: &ScalesOptions,
    progress: &mut dyn Progress,
) -> crate::Result<ScalesReport> {
    check_split(&opts.split)?;
    if opts.scales.is_empty() {
        return Err(crate::Error::input("no scales to evaluate at"));
    }
    let (file, ds) = crate::export::avatar::avatar_and_dataset_of_run(&opts.run, opts.data.as_deref(), progress)?;
    let full = ds.cameras.first().map(|c| (c.width, c.height)).ok_or_else(|| crate::Error::input("no cameras"))?;
    let training = file.downscale;
    // Every scale checked before anything renders.
    let downscales =
        opts.scales.iter().map(|&s| scale_downscale(s, training, full)).collect::<crate::Result<Vec<u32>>>()?;
    let all = split_views(&ds, &opts.split)?;
    let split_len = all.len();
    let views = spread(all, if opts.max_views == 0 { usize::MAX } else { opts.max_views });
    let iteration = file.iteration;
    let avatar = Avatar::from_file(ctx, file)?;
    progress.start((views.len() * downscales.len()) as u64);
    let mut renderers: HashMap<(u32, u32), Renderer> = HashMap::new();
    let mut rows = Vec::with_capacity(downscales.len());
    for (&scale, &d) in opts.scales.iter().zip(&downscales) {
        progress.stage(&format!("scale {scale}"));
        let mut per_view = Vec::with_capacity(views.len());
        let mut size = (0, 0);
        for &(f, c) in &views {
            let p = project_camera(&ds.cameras[c], d);
            let camera = Camera {
                width: p.width,
                height: p.height,
                fx: p.fx,
                fy: p.fy,
                cx: p.cx,
                cy: p.cy,
                ..ds.cameras[c].clone()
            };
            size = (camera.width, camera.height);
            let renderer = match renderers.entry(size) {
                std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::hash_map::Entry::Vacant(e) => e.insert(Renderer::new(ctx, &avatar, size.0, size.1)?),
            };
            let image = renderer.render(ctx, &avatar, &avatar::play::frame_input(&ds.frames[f], &camera))?;
            let target = ResidentData::target_image(&ds, f, c, d)?;
            if target.len() != image.len() {
                return Err(crate::Error::Input(format!(
                    "view t{} {}: the ground truth at downscale {d} has {} values, the {}×{} render {}",
                    ds.frames[f].timestep,
                    ds.cameras[c].id,
                    target.len(),
                    size.0,
                    size.1,
                    image.len()
                )));
            }
            if per_view.is_empty() {
                write_pair(&sheet_path(&opts.run, &opts.split, scale), &image, &target, size)?;
            }
            let (x, y): (Vec<f64>, Vec<f64>) =
                image.iter().zip(&target).map(|(&a, &b)| (f64::from(a), f64::from(b))).unzip();
            let mse = x.iter().zip(&y).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / x.len() as f64;
            let shape = ImageShape { channels: 3, height: size.1 as usize, width: size.0 as usize };
            per_view.push((ds.frames[f].timestep, ds.cameras[c].id.clone(), psnr(mse), ssim_cpu(&x, &y, shape)));
            progress.advance(1);
        }
        let of = |k: fn(&(u32, String, f64, f64)) -> f64| MeanStd::of(&per_view.iter().map(k).collect::<Vec<f64>>());
        rows.push(ScaleRow { scale, downscale: d, image: size, psnr: of(|v| v.2), ssim: of(|v| v.3), per_view });
    }
    let report = ScalesReport {
        split: opts.split.clone(),
        iteration,
        training_downscale: training,
        views: views.len(),
        split_views: split_len,
        rows,
    };
    let out = report_path(&opts.run, &opts.split);
    let json = serde_json::to_string_pretty(&report).map_err(|e| crate::Error::json(out.display(), e))?;
    crate::write_atomic(&out, json.as_bytes()).map_err(|e| crate::Error::io(&out, e))?;
    Ok(report)
}

/// Writes `render | truth` (planar `[3][H][W]` each) side by side as a PNG, atomically.
fn write_pair(path: &Path, render: &[f32], truth: &[f32], (w, h): (u32, u32)) -> crate::Result<()> {
    let (w, h) = (w as usize, h as usize);
    let [a, b] = [render, truth].map(|p| crate::dataset::rgb8_from_planar(p, w, h));
    let rows: Vec<u8> = (0..h)
        .flat_map(|y| a[3 * w * y..3 * w * (y + 1)].iter().chain(&b[3 * w * y..3 * w * (y + 1)]).copied())
        .collect();
    let png = crate::dataset::encode_png(&rows, 2 * w as u32, h as u32)?;
    crate::write_atomic(path, &png).map_err(|e| crate::Error::io(path, e))
}

/// `RUN/eval_<split>_x<scale>.png`: the first view at `scale`, render | ground truth.
pub fn sheet_path(run: &Path, split: &str, scale: f64) -> PathBuf {
    run.join(format!("eval_{split}_x{scale}.png"))
}

/// `RUN/eval_<split>_scales.json`.
pub fn report_path(run: &Path, split: &str) -> PathBuf {
    crate::run::RunDir::new(run).scales_report(split)
}
