//! The `texavatars train` loop: build a [`Trainer`], run the iterations with a progress bar
//! (iterations, loss, PSNR, it/s, ETA), then evaluate and write the run directory:
//!
//! - `config.json` — the resolved configuration;
//! - `loss.csv` — per logged iteration: total, photometric, L1, SSIM, MSE, both regularizers,
//!   the perceptual loss (unweighted; empty before the term's kick-in or without it);
//! - `loss_curve.png` — [`texavatars::train::plot::loss_curve`] of the total loss;
//! - `final_render.png` — the evaluation view rendered (left) beside its ground truth (right);
//! - `profile.txt` — the GPU profile table (per-stage time, aggregated over iterations);
//! - `trace.json` — the GPU timeline of the last iterations (Chrome/Perfetto trace format);
//!   with [`RunOptions::profile_every`] `K > 0` instead, these two and `profile.json` are
//!   [`texavatars::train::profile`] reports of the latest window of `K` iterations (training only),
//!   rewritten every `K` iterations and, for a shorter remainder, at the end;
//! - `summary.json` — [`RunSummary`] (with the targets' mode, also logged on stderr at start);
//! - `checkpoint.bin` (and `checkpoint.bin.prev`, the one before) — [`texavatars::train::snapshot`], every
//!   `checkpoint_every` iterations, at the end and when stopped.
//!
//! Resume ([`RunOptions::resume`]): the trainer is restored from the checkpoint and runs the
//! remaining iterations up to the configuration's `iterations`; `loss.csv` keeps the rows up
//! to the checkpoint's iteration (rows written after it, by a run that went on past its last
//! checkpoint, are dropped: those iterations are run again) and appends the new ones.
//! Stop ([`RunOptions::stop`], set by Ctrl-C): the current submission finishes, then the
//! checkpoint and `loss.csv` are written and [`RunEnd::Interrupted`] is returned; during the
//! final evaluation (the checkpoint already written) it stops between the evaluation phases.
//!
//! Evaluation: PSNR over the `novel_view` split (held-out camera; the train split when it is
//! empty) and, as the bar to clear, the PSNR of the best constant-colour image on the same
//! views (per-channel mean of all their pixels, which minimizes the MSE); and PSNR over the
//! `novel_expression` split (held-out frames, all cameras) when it has views. Every file is
//! written atomically.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use crate::bar::progress_bar;
use engine::Context;
use serde::{Deserialize, Serialize};

use texavatars::checkpoint::{write_rotating, Checkpoint};
use texavatars::dataset::{encode_png, Dataset, LoadOptions};
use texavatars::model::config::TrainConfig;
use texavatars::model::resident::ResidentData;
use texavatars::train::eval::{constant_colour_psnr, eval_views, spread};
use texavatars::train::plot::loss_curve;
use texavatars::train::profile::{merge_stats, ProfileWindows};
use texavatars::train::render::side_by_side;
use texavatars::train::snapshot::CHECKPOINT_FILE;
use texavatars::train::trainer::{psnr, StepStats, Trainer};

/// What to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The dataset directory.
    pub data: PathBuf,
    /// The run directory (created).
    pub out: PathBuf,
    /// The configuration (its `iterations` is the run length).
    pub config: TrainConfig,
    /// Read the loss back every this many iterations (progress bar, `loss.csv`).
    pub log_every: u32,
    /// Draw the progress bar (stderr; hidden when stderr is not a terminal).
    pub progress: bool,
    /// Evaluate at most this many views of the evaluation split.
    pub max_eval_views: usize,
    /// Write `checkpoint.bin` every this many iterations (0: only at the end and when
    /// stopped).
    pub checkpoint_every: u32,
    /// Continue from this checkpoint (read from the path) instead of starting afresh.
    pub resume: Option<(Checkpoint, PathBuf)>,
    /// When set (Ctrl-C), stop after the current submission with a checkpoint.
    pub stop: Option<Arc<AtomicBool>>,
    /// Write the profile of the last this many iterations every this many iterations (module
    /// docs; 0: off, one whole-run profile at the end).
    pub profile_every: u32,
    /// Advance this bar (at `offset` when the run starts from zero) instead of drawing one: a
    /// study of several runs shows one bar over all of them.
    pub shared_bar: Option<SharedBar>,
}

/// A progress bar over several runs (see [`RunOptions::shared_bar`]).
#[derive(Debug, Clone)]
pub struct SharedBar {
    /// The bar.
    pub bar: indicatif::ProgressBar,
    /// Its position at this run's iteration 0.
    pub offset: u64,
}

/// How a run ended.
#[derive(Debug, Clone)]
pub enum RunEnd {
    /// All iterations ran and the run directory is complete.
    Finished(Box<RunSummary>),
    /// Stopped by [`RunOptions::stop`] after `iteration` iterations, checkpoint written.
    Interrupted {
        /// Iterations completed (the checkpoint's).
        iteration: u32,
        /// The checkpoint written.
        checkpoint: PathBuf,
    },
}

impl RunEnd {
    /// The summary of a finished run (panics on an interrupted one: for tests).
    pub fn finished(self) -> RunSummary {
        match self {
            Self::Finished(s) => *s,
            Self::Interrupted { iteration, .. } => panic!("the run was interrupted at iteration {iteration}"),
        }
    }
}

/// One `loss.csv` row: iteration, total loss, the whole line.
type LogRow = (u32, f64, String);

const CSV_HEADER: &str = "iteration,loss,photometric,l1,ssim,mse,reg_mu,reg_scale,perceptual\n";

fn csv_row(i: u32, s: &StepStats) -> LogRow {
    let p = s.photometric;
    let perceptual = s.perceptual.map_or(String::new(), |v| v.to_string());
    (
        i,
        s.total(),
        format!(
            "{i},{},{},{},{},{},{},{},{perceptual}\n",
            s.total(),
            p.loss,
            p.l1,
            p.ssim,
            p.mse,
            s.regularizer.mu,
            s.regularizer.scale
        ),
    )
}

/// The rows of an existing `loss.csv` up to iteration `upto`.
fn read_log(path: &Path, upto: u32) -> texavatars::Result<Vec<LogRow>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(texavatars::Error::Input(format!("{}: {e}", path.display()))),
    };
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let mut fields = line.split(',');
        let parsed =
            (fields.next().and_then(|f| f.parse::<u32>().ok()), fields.next().and_then(|f| f.parse::<f64>().ok()));
        let (Some(i), Some(total)) = parsed else {
            return Err(texavatars::Error::Input(format!(
                "{}: line {}: not `iteration,loss,...`",
                path.display(),
                n + 1
            )));
        };
        if i <= upto {
            rows.push((i, total, format!("{line}\n")));
        }
    }
    Ok(rows)
}

fn write_log(path: &Path, log: &[LogRow]) -> texavatars::Result<()> {
    let csv: String = std::iter::once(CSV_HEADER).chain(log.iter().map(|(_, _, l)| l.as_str())).collect();
    write(path, csv.as_bytes())
}

fn checkpoint(
    ctx: &Context,
    trainer: &Trainer,
    ds: &Dataset,
    out: &Path,
    log: &[LogRow],
) -> texavatars::Result<PathBuf> {
    let path = out.join(CHECKPOINT_FILE);
    write_rotating(&path, &trainer.snapshot(ctx, ds)?).map_err(|e| e.to_string())?;
    // The log matches the checkpoint: a resume from it appends after these rows.
    write_log(&out.join("loss.csv"), log)?;
    Ok(path)
}

/// The outcome of a run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunSummary {
    /// Iterations run.
    pub iterations: u32,
    /// Texels `R²`, kept Gaussians `N`, trainable parameters, image `W × H`.
    pub texels: usize,
    /// See `texels`.
    pub gaussians: usize,
    /// See `texels`.
    pub parameters: usize,
    /// See `texels`.
    pub image: (u32, u32),
    /// Mean total loss over the first and the last tenth of the logged iterations.
    pub loss_start: f64,
    /// See `loss_start`.
    pub loss_end: f64,
    /// Evaluation split name and views evaluated.
    pub eval_split: String,
    /// See `eval_split`.
    pub eval_views: usize,
    /// Mean PSNR on the evaluation views, and that of the best constant colour.
    pub eval_psnr: f64,
    /// See `eval_psnr`.
    pub constant_psnr: f64,
    /// Mean PSNR on (at most as many) `novel_expression` views, when the split has any.
    pub novel_expression_psnr: Option<f64>,
    /// Wall seconds of the iterations, mean milliseconds per iteration, host-wait share (of
    /// this session's iterations: a resumed run times the ones it ran, not those before).
    pub train_seconds: f64,
    /// See `train_seconds`.
    pub ms_per_iteration: f64,
    /// See `train_seconds`.
    pub host_wait_share: f64,
    /// Mean host milliseconds per iteration spent recording and submitting.
    pub record_ms_per_iteration: f64,
    /// How the training targets were held: `"resident"` (on the GPU) or `"streamed"`
    /// ([`TrainConfig::resident_targets_mib`]).
    pub targets: String,
    /// Mean host milliseconds per iteration waiting for streamed targets and copying them.
    pub targets_ms_per_iteration: f64,
    /// Times the tile-intersection capacity grew.
    pub bin_growths: u32,
    /// GPU time per labelled scope over the whole run (training and evaluation), largest
    /// total first (with `profile_every`, too: the windows are added up).
    pub stages: Vec<StageTime>,
}

/// One profiler label's GPU time.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageTime {
    /// Scope label (`decoders`, `splat.rasterize_backward`, a layer name, ...).
    pub label: String,
    /// Occurrences.
    pub count: u64,
    /// Mean and minimum milliseconds per occurrence.
    pub mean_ms: f64,
    /// See `mean_ms`.
    pub min_ms: f64,
}

fn write(path: &Path, bytes: &[u8]) -> texavatars::Result<()> {
    texavatars::write_atomic(path, bytes).map_err(|e| texavatars::Error::io(path, e))
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The ground truth of each view, decoded once for both the PSNR and the baseline.
fn view_targets(ds: &Dataset, views: &[(usize, usize)], downscale: u32) -> texavatars::Result<Vec<Vec<f32>>> {
    views.iter().map(|&(f, c)| ResidentData::target_image(ds, f, c, downscale)).collect()
}

fn mean_psnr(
    trainer: &mut Trainer,
    ctx: &Context,
    views: &[(usize, usize)],
    targets: &[Vec<f32>],
) -> texavatars::Result<f64> {
    let mut psnrs = Vec::with_capacity(views.len());
    for (&(f, c), target) in views.iter().zip(targets) {
        psnrs.push(psnr(f64::from(trainer.evaluate_against(ctx, f, c, target)?.mse)));
    }
    Ok(mean(&psnrs))
}

/// Runs training (see the module docs).
pub fn train(ctx: &Context, opts: &RunOptions) -> texavatars::Result<RunEnd> {
    // Every image is checked, none kept: resident targets are decoded again for the upload
    // (and evaluation targets when evaluated), streamed ones as they are needed.
    let ds = texavatars::dataset::load_with(&opts.data, &LoadOptions { keep_images: false, threads: 0 })
        .map_err(|e| e.to_string())?;
    let cfg = &opts.config;
    // Build (and restore) before creating anything, so a refused run leaves no directory.
    let mut trainer = Trainer::new(ctx, &ds, cfg)?;
    eprintln!("{}", trainer.data.targets.describe(cfg.resident_targets_mib));
    let mut log: Vec<LogRow> = Vec::new();
    if let Some((c, path)) = &opts.resume {
        trainer.restore(ctx, &ds, c, path)?;
        if trainer.step > cfg.iterations {
            return Err(texavatars::Error::Input(format!(
                "{}: the checkpoint is at iteration {}, past --iterations {}",
                path.display(),
                trainer.step,
                cfg.iterations
            )));
        }
        let current = opts.out.join(CHECKPOINT_FILE);
        if *path != current && current.exists() {
            // Resuming from `.prev`: set the refused file aside, so the next rotation keeps
            // the good previous checkpoint instead of turning the refused one into `.prev`.
            let aside = opts.out.join(format!("{CHECKPOINT_FILE}.refused"));
            std::fs::rename(&current, &aside).map_err(|e| format!("{}: {e}", current.display()))?;
            eprintln!("moved the refused {} to {}", current.display(), aside.display());
        }
        log = read_log(&opts.out.join("loss.csv"), trainer.step)?;
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| format!("{}: {e}", opts.out.display()))?;
    write(&opts.out.join("config.json"), cfg.to_json().as_bytes())?;
    let (bar, offset) = match &opts.shared_bar {
        Some(s) => (s.bar.clone(), s.offset),
        None => (progress_bar(u64::from(cfg.iterations), opts.progress), 0),
    };
    bar.set_position(offset + u64::from(trainer.step));
    let log_every = opts.log_every.max(1);
    let t0 = Instant::now();
    let mut done = trainer.step;
    let mut last_checkpoint = opts.resume.as_ref().map(|(_, p)| (p.clone(), done));
    let mut window = ProfileWindows::start(ctx, &trainer, opts.profile_every);
    while done < cfg.iterations {
        let k = cfg.iterations_per_submit.min(cfg.iterations - done);
        let last = done + k;
        // Log the first iteration, the last, and one per `log_every` (the last of its submission).
        let want = done == 0 || last / log_every > done / log_every || last == cfg.iterations;
        let stepped = trainer.steps(ctx, k, want).map_err(|e| match &last_checkpoint {
            Some((path, i)) => format!("{e}; the last good checkpoint, {} (iteration {i}), is intact", path.display()),
            None => format!("{e}; no checkpoint was written"),
        })?;
        if let Some(s) = stepped {
            if !s.total().is_finite() {
                return Err(texavatars::Error::Input(format!(
                    "iteration {last}: the loss is {} (photometric {:?}, regularizers {:?})",
                    s.total(),
                    s.photometric,
                    s.regularizer
                )));
            }
            bar.set_message(format!("loss {:.4} PSNR {:.2} dB", s.total(), s.psnr()));
            log.push(csv_row(last, &s));
        }
        bar.inc(u64::from(k));
        done = last;
        window.after_submission(ctx, &trainer, &opts.out, k, last == cfg.iterations)?;
        if opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst)) {
            if opts.shared_bar.is_none() {
                bar.abandon();
            }
            let checkpoint = checkpoint(ctx, &trainer, &ds, &opts.out, &log)?;
            return Ok(RunEnd::Interrupted { iteration: done, checkpoint });
        }
        // Checkpoint when a multiple of `checkpoint_every` was crossed (submissions may be
        // several iterations long).
        if opts.checkpoint_every > 0
            && last / opts.checkpoint_every > (last - k) / opts.checkpoint_every
            && last < cfg.iterations
        {
            last_checkpoint = Some((checkpoint(ctx, &trainer, &ds, &opts.out, &log)?, last));
        }
    }
    if opts.shared_bar.is_none() {
        bar.finish();
    }
    let train_seconds = t0.elapsed().as_secs_f64();
    let final_checkpoint = checkpoint(ctx, &trainer, &ds, &opts.out, &log)?;
    // Ctrl-C during the evaluation: the checkpoint is complete; stop between its phases.
    let stopped = || opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst));
    let interrupted = || RunEnd::Interrupted { iteration: done, checkpoint: final_checkpoint.clone() };

    let curve = loss_curve(&log.iter().map(|(i, t, _)| (*i, *t)).collect::<Vec<_>>());
    write(&opts.out.join("loss_curve.png"), &encode_png(curve.as_raw(), curve.width(), curve.height())?)?;

    let (eval_split, views) = eval_views(&ds, opts.max_eval_views);
    let targets = view_targets(&ds, &views, cfg.downscale)?;
    let eval_psnr = mean_psnr(&mut trainer, ctx, &views, &targets)?;
    if stopped() {
        return Ok(interrupted());
    }
    let expression_views = spread(ds.views(&ds.splits.novel_expression), opts.max_eval_views);
    let novel_expression_psnr = if expression_views.is_empty() {
        None
    } else {
        Some(mean_psnr(&mut trainer, ctx, &expression_views, &view_targets(&ds, &expression_views, cfg.downscale)?)?)
    };
    if stopped() {
        return Ok(interrupted());
    }
    let (f, c) = views[0];
    let render = trainer.render(ctx, f, c)?;
    let (w, h) = trainer.data.size;
    write(&opts.out.join("final_render.png"), &side_by_side(&render, &targets[0], w as usize, h as usize)?)?;
    if opts.profile_every == 0 {
        write(&opts.out.join("profile.txt"), ctx.profiler().table().as_bytes())?;
        write(&opts.out.join("trace.json"), ctx.profiler().chrome_trace_json().as_bytes())?;
    }

    let totals: Vec<f64> = log.iter().map(|(_, t, _)| *t).collect();
    let tenth = (totals.len() / 10).max(1);
    let summary = RunSummary {
        iterations: cfg.iterations,
        texels: trainer.pipeline.n_texels(),
        gaussians: trainer.pipeline.n_gaussians(),
        parameters: trainer.model.len(),
        image: trainer.data.size,
        loss_start: mean(&totals[..tenth.min(totals.len())]),
        loss_end: mean(&totals[totals.len().saturating_sub(tenth)..]),
        eval_split,
        eval_views: views.len(),
        eval_psnr,
        constant_psnr: constant_colour_psnr(&targets),
        novel_expression_psnr,
        train_seconds,
        ms_per_iteration: 1e3 * trainer.timing.per_iteration_s(),
        host_wait_share: trainer.timing.wait_share(),
        record_ms_per_iteration: 1e3 * trainer.timing.record_s / trainer.timing.iterations.max(1) as f64,
        targets: trainer.data.targets.mode().into(),
        targets_ms_per_iteration: 1e3 * trainer.timing.targets_s / trainer.timing.iterations.max(1) as f64,
        bin_growths: trainer.growths,
        stages: stage_times(ctx, window.whole),
    };
    write(
        &opts.out.join("summary.json"),
        serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?.as_bytes(),
    )?;
    Ok(RunEnd::Finished(Box::new(summary)))
}

fn stage_times(ctx: &Context, mut whole: Vec<engine::LabelStats>) -> Vec<StageTime> {
    merge_stats(&mut whole, ctx.profiler().stats());
    whole
        .into_iter()
        .map(|s| StageTime {
            label: s.label.to_string(),
            count: s.count,
            mean_ms: s.mean_ns * 1e-6,
            min_ms: s.min_ns * 1e-6,
        })
        .collect()
}
