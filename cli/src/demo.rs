//! `texavatars demo`: the whole product on the built-in data in one command, sized to finish
//! on lavapipe on two CPU cores in well under 20 minutes:
//!
//! 1. generate the synthetic head dataset (DIR/data; kept and reused when it is already
//!    there, so a second demo skips it);
//! 2. train the `small` preset (DIR/run: checkpoint, loss curve, final render, GPU profile
//!    and Perfetto trace, summary — see [`texavatars::run`]);
//! 3. evaluate the held-out camera (`novel_view`) and the held-out expressions
//!    (`novel_expression`) over every view of each split ([`texavatars::train::eval`]), LPIPS on
//!    [`LPIPS_VIEWS`] of each when the VGG16 weights are provisioned (a note says why not
//!    otherwise);
//! 4. evaluate the held-out camera at other sizes than the training one
//!    ([`texavatars::train::eval_scales`], [`STANDARD_SCALES`] as far as the dataset's
//!    resolution allows: 0.5×, 1× and 2× by default), the table's second part;
//! 5. write DIR/comparison.png: rows of ground truth | render | error (|render − truth| × 4,
//!    averaged over channels), up to four views of each held-out split;
//! 6. print a metrics table with the best constant-colour image's PSNR on the novel views as
//!    the bar: the demo fails (non-zero exit) unless the novel-view PSNR clears it by
//!    [`REQUIRED_MARGIN_DB`].

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

use engine::kernels::perceptual::weights::VggWeights;
use engine::Context;

use crate::bar::Bar;
use texavatars::dataset::{encode_png, Dataset};
use texavatars::model::resident::ResidentData;
use texavatars::model::views::rgb8_from_planar;
use texavatars::model::TrainConfig;
use texavatars::run::{RunEnd, RunOptions, RunSummary};
use texavatars::synth::{generate, SynthConfig};
use texavatars::train::eval::{constant_colour_psnr, spread};
use texavatars::train::eval::{evaluate_run, EvalOptions, EvalReport};
use texavatars::train::eval_scales::{evaluate_scales, feasible_scales, ScalesOptions, ScalesReport, STANDARD_SCALES};
use texavatars::train::snapshot::trainer_from_run;
use texavatars::train::Trainer;

/// LPIPS views per held-out split: VGG16 costs seconds per view on lavapipe.
pub const LPIPS_VIEWS: usize = 4;

/// How far above the best constant colour the novel-view PSNR must be (issue 8).
pub const REQUIRED_MARGIN_DB: f64 = 8.0;

/// What to run.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Output directory (created): `data/`, `run/`, `comparison.png`, `demo.json`.
    pub out: PathBuf,
    /// Training iterations.
    pub iterations: u32,
    /// Side of the generated dataset's images.
    pub size: u32,
    /// Training downscale of the images (2: 256² data trained at 128²).
    pub downscale: u32,
    /// Ctrl-C: stop training after the current iteration with a checkpoint.
    pub stop: Option<Arc<AtomicBool>>,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self { out: PathBuf::from("demo"), iterations: 1000, size: 256, downscale: 2, stop: None }
    }
}

/// What the demo measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DemoReport {
    /// The training run's summary.
    pub train: RunSummary,
    /// Metrics over the held-out camera.
    pub novel_view: EvalReport,
    /// Metrics over the held-out expressions (absent when the split is empty).
    pub novel_expression: Option<EvalReport>,
    /// PSNR of the best constant-colour image over the novel views.
    pub constant_psnr: f64,
    /// The novel views at other sizes (absent when the dataset allows only the training size).
    pub novel_view_scales: Option<ScalesReport>,
    /// Wall seconds of the whole demo.
    pub seconds: f64,
}

impl DemoReport {
    /// Novel-view PSNR minus the constant colour's.
    pub fn margin_db(&self) -> f64 {
        self.novel_view.psnr.mean - self.constant_psnr
    }

    /// The table printed at the end.
    pub fn table(&self) -> String {
        let mut t =
            format!("{:<34} {:>6} {:>16} {:>16} {:>22}\n", "split", "views", "PSNR (dB)", "SSIM", "LPIPS (views)");
        let mut row = |name: &str, r: &EvalReport| {
            let lpips =
                r.lpips.map_or("-".to_string(), |l| format!("{:.4} ± {:.4} ({})", l.mean, l.std, r.lpips_views));
            t += &format!(
                "{name:<34} {:>6} {:>9.2} ± {:<5.2} {:>9.4} ± {:<6.4} {lpips:>22}\n",
                r.views, r.psnr.mean, r.psnr.std, r.ssim.mean, r.ssim.std
            );
        };
        row("novel view (held-out camera)", &self.novel_view);
        if let Some(e) = &self.novel_expression {
            row("novel expression (held-out frames)", e);
        }
        t += &format!(
            "{:<34} {:>6} {:>9.2}\n",
            "best constant colour (novel view)", self.novel_view.views, self.constant_psnr
        );
        if let Some(scales) = &self.novel_view_scales {
            t += &scales.table();
        }
        t += &format!(
            "novel-view PSNR is {:.2} dB above the constant colour (required: {REQUIRED_MARGIN_DB} dB); {} iterations, {:.0} ms/it, {:.0} s in all\n",
            self.margin_db(),
            self.train.iterations,
            self.train.ms_per_iteration,
            self.seconds
        );
        t
    }
}

/// Runs the demo (see the module docs). `Ok(None)`: stopped by Ctrl-C during training.
pub fn run_demo(ctx: &Context, opts: &DemoOptions) -> texavatars::Result<Option<DemoReport>> {
    let t0 = Instant::now();
    let data = opts.out.join("data");
    if data.join("dataset.json").exists() {
        eprintln!("demo: reusing the dataset in {}", data.display());
    } else {
        eprintln!("demo: generating the synthetic head dataset ({0}×{0}) into {1}", opts.size, data.display());
        let s = generate(&SynthConfig { width: opts.size, height: opts.size, ..SynthConfig::default() }, &data)?;
        eprintln!("demo: {} frames, {} images in {:.1} s", s.frames, s.images, s.seconds);
    }
    let run = opts.out.join("run");
    let mut config = TrainConfig::small();
    config.iterations = opts.iterations;
    config.downscale = opts.downscale;
    eprintln!("demo: training the small preset for {} iterations into {}", opts.iterations, run.display());
    let run_opts = RunOptions { max_eval_views: 8, stop: opts.stop.clone(), ..RunOptions::new(&data, &run, config) };
    let summary = match texavatars::run::run(ctx, &run_opts, &mut Bar::new(true))? {
        RunEnd::Finished(s) | RunEnd::Kept(s) => *s,
        RunEnd::Interrupted { iteration, checkpoint } => {
            eprintln!("demo: stopped after iteration {iteration}; {} holds the checkpoint (continue with `texavatars train --data {} --out {} --resume`)", checkpoint.display(), data.display(), run.display());
            return Ok(None);
        }
    };
    let lpips_views = match VggWeights::load(&VggWeights::default_path()) {
        Ok(_) => Some(LPIPS_VIEWS),
        Err(e) => {
            eprintln!("demo: no LPIPS ({e})");
            Some(0)
        }
    };
    let eval = |split: &str| {
        evaluate_run(
            ctx,
            &EvalOptions { run: run.clone(), data: None, split: split.into(), max_views: 0, lpips_views },
            &mut Bar::new(true),
        )
    };
    let novel_view = eval("novel_view")?;
    let (ds, mut trainer, _) = trainer_from_run(ctx, &run, None, &mut Bar::new(true))?;
    let novel_expression =
        if ds.views(&ds.splits.novel_expression).is_empty() { None } else { Some(eval("novel_expression")?) };
    let targets = ds
        .views(&ds.splits.novel_view)
        .iter()
        .map(|&(f, c)| ResidentData::target_image(&ds, f, c, opts.downscale))
        .collect::<Result<Vec<_>, _>>()?;
    let constant_psnr = constant_colour_psnr(&targets);
    let full = ds.cameras.first().map_or((0, 0), |c| (c.width, c.height));
    let scales = feasible_scales(&STANDARD_SCALES, opts.downscale, full);
    let novel_view_scales = if scales.len() > 1 {
        let scales = ScalesOptions { run: run.clone(), data: None, split: "novel_view".into(), max_views: 0, scales };
        Some(evaluate_scales(ctx, &scales, &mut Bar::new(true))?)
    } else {
        None
    };
    let sheet = comparison_sheet(ctx, &ds, &mut trainer, opts.downscale)?;
    let path = opts.out.join("comparison.png");
    texavatars::write_atomic(&path, &sheet).map_err(|e| texavatars::Error::io(&path, e))?;
    let report = DemoReport {
        train: summary,
        novel_view,
        novel_expression,
        constant_psnr,
        novel_view_scales,
        seconds: t0.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&report).map_err(|e| texavatars::Error::json("the demo report", e))?;
    let path = opts.out.join("demo.json");
    texavatars::write_atomic(&path, json.as_bytes()).map_err(|e| texavatars::Error::io(&path, e))?;
    Ok(Some(report))
}

/// Rows of ground truth | render | error for up to four views of each held-out split.
fn comparison_sheet(ctx: &Context, ds: &Dataset, trainer: &mut Trainer, downscale: u32) -> texavatars::Result<Vec<u8>> {
    let mut views = spread(ds.views(&ds.splits.novel_view), 4);
    views.extend(spread(ds.views(&ds.splits.novel_expression), 4));
    let (w, h) = (trainer.data.size.0 as usize, trainer.data.size.1 as usize);
    const GAP: usize = 4;
    let sheet_w = 3 * w + 2 * GAP;
    let sheet_h = views.len() * h + views.len().saturating_sub(1) * GAP;
    let mut sheet = vec![255u8; 3 * sheet_w * sheet_h];
    for (row, &(f, c)) in views.iter().enumerate() {
        let render = trainer.render(ctx, f, c)?;
        let truth = ResidentData::target_image(ds, f, c, downscale)?;
        let n = w * h;
        let error: Vec<f32> = (0..3 * n)
            .map(|i| {
                let p = i % n;
                let e = (0..3).map(|ch| (render[ch * n + p] - truth[ch * n + p]).abs()).sum::<f32>() / 3.0;
                // A warm ramp: dark for no error, yellow-white at ≥ 0.25.
                let v = (4.0 * e).min(1.0);
                [v.sqrt(), v, v * v][i / n]
            })
            .collect();
        for (col, image) in [&truth, &render, &error].into_iter().enumerate() {
            let rgb = rgb8_from_planar(image, w, h);
            let (x0, y0) = (col * (w + GAP), row * (h + GAP));
            for y in 0..h {
                let dst = 3 * ((y0 + y) * sheet_w + x0);
                sheet[dst..dst + 3 * w].copy_from_slice(&rgb[3 * y * w..3 * (y + 1) * w]);
            }
        }
    }
    Ok(encode_png(&sheet, sheet_w as u32, sheet_h as u32)?)
}
