//! [`run`]: one training run on a run directory, from the start [`super::resume::decide`]
//! picks to the written summary (the module docs of [`super`]).

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Instant;

use engine::Context;

use super::dir::RunDir;
use super::log::{csv_row, read_log, write_log, LogRow};
use super::resume::{decide, set_aside_refused, Start};
use super::{RunEnd, RunEvent, RunOptions, RunReport, RunSummary, StageTime};
use crate::checkpoint::write_rotating;
use crate::dataset::{encode_png, Dataset, LoadOptions};
use crate::model::resident::ResidentData;
use crate::train::eval::{constant_colour_psnr, eval_views, spread};
use crate::train::plot::loss_curve;
use crate::train::profile::{merge_stats, ProfileWindows};
use crate::train::render::side_by_side;
use crate::train::trainer::{psnr, Trainer};

fn write(path: &std::path::Path, bytes: &[u8]) -> crate::Result<()> {
    crate::write_atomic(path, bytes).map_err(|e| crate::Error::io(path, e))
}

fn checkpoint(ctx: &Context, trainer: &Trainer, ds: &Dataset, dir: &RunDir, log: &[LogRow]) -> crate::Result<PathBuf> {
    let path = dir.checkpoint();
    write_rotating(&path, &trainer.snapshot(ctx, ds)?)?;
    // The log matches the checkpoint: a resume from it appends after these rows.
    write_log(&dir.loss_log(), log)?;
    Ok(path)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The ground truth of each view, decoded once for both the PSNR and the baseline.
fn view_targets(ds: &Dataset, views: &[(usize, usize)], downscale: u32) -> crate::Result<Vec<Vec<f32>>> {
    views.iter().map(|&(f, c)| ResidentData::target_image(ds, f, c, downscale)).collect()
}

fn mean_psnr(
    trainer: &mut Trainer,
    ctx: &Context,
    views: &[(usize, usize)],
    targets: &[Vec<f32>],
) -> crate::Result<f64> {
    let mut psnrs = Vec::with_capacity(views.len());
    for (&(f, c), target) in views.iter().zip(targets) {
        psnrs.push(psnr(f64::from(trainer.evaluate_against(ctx, f, c, target)?.mse)));
    }
    Ok(mean(&psnrs))
}

/// Runs training on `opts.dir` under `opts.policy` (module docs of [`super`]), reporting to
/// `report`.
pub fn run(ctx: &Context, opts: &RunOptions, report: &mut dyn RunReport) -> crate::Result<RunEnd> {
    let dir = &opts.dir;
    // Decide before creating anything, so a refused run leaves no directory.
    let (cfg, resume) = match decide(dir, &opts.policy, opts.config.as_ref(), opts.iterations)? {
        Start::Finished(summary) => return Ok(RunEnd::Kept(summary)),
        Start::Fresh(cfg) => (*cfg, None),
        Start::Resume(r) => (r.config.clone(), Some(r)),
    };
    if let Some(r) = &resume {
        if let Some(why) = &r.fell_back {
            report.event(RunEvent::FellBack(why));
        }
        report.event(RunEvent::Resuming { checkpoint: &r.path, iteration: r.checkpoint.iteration });
    }
    // Every image is checked, none kept: resident targets are decoded again for the upload
    // (and evaluation targets when evaluated), streamed ones as they are needed.
    let ds = crate::dataset::load_with(&opts.data, &LoadOptions { keep_images: false, threads: 0 })?;
    // Build (and restore) before creating anything, so a refused run leaves no directory.
    let mut trainer = Trainer::new(ctx, &ds, &cfg)?;
    report.event(RunEvent::Targets(&trainer.data.targets.describe(cfg.resident_targets_mib)));
    let mut log: Vec<LogRow> = Vec::new();
    if let Some(r) = &resume {
        trainer.restore(ctx, &ds, &r.checkpoint, &r.path)?;
        if let Some((from, to)) = set_aside_refused(dir, r)? {
            report.event(RunEvent::SetAside { from: &from, to: &to });
        }
        log = read_log(&dir.loss_log(), trainer.step)?;
    }
    std::fs::create_dir_all(dir.root()).map_err(|e| crate::Error::io(dir.root(), e))?;
    write(&dir.config(), cfg.to_json().as_bytes())?;
    report.start(u64::from(cfg.iterations));
    report.advance(u64::from(trainer.step));
    let log_every = opts.log_every.max(1);
    let t0 = Instant::now();
    let mut done = trainer.step;
    let mut last_checkpoint = resume.as_ref().map(|r| (r.path.clone(), done));
    let mut window = ProfileWindows::start(ctx, &trainer, opts.profile_every);
    let stopped = || opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst));
    while done < cfg.iterations {
        let k = cfg.iterations_per_submit.min(cfg.iterations - done);
        let last = done + k;
        // Log the first iteration, the last, and one per `log_every` (the last of its submission).
        let want = done == 0 || last / log_every > done / log_every || last == cfg.iterations;
        let stepped = trainer.steps(ctx, k, want).map_err(|e| match &last_checkpoint {
            Some((path, i)) => {
                e.context("", format!("; the last good checkpoint, {} (iteration {i}), is intact", path.display()))
            }
            None => e.context("", "; no checkpoint was written"),
        })?;
        if let Some(s) = stepped {
            if !s.total().is_finite() {
                return Err(crate::Error::Input(format!(
                    "iteration {last}: the loss is {} (photometric {:?}, regularizers {:?})",
                    s.total(),
                    s.photometric,
                    s.regularizer
                )));
            }
            report.stage(&format!("loss {:.4} PSNR {:.2} dB", s.total(), s.psnr()));
            log.push(csv_row(last, &s));
        }
        report.advance(u64::from(k));
        done = last;
        window.after_submission(ctx, &trainer, dir.root(), k, last == cfg.iterations)?;
        if stopped() {
            let checkpoint = checkpoint(ctx, &trainer, &ds, dir, &log)?;
            return Ok(RunEnd::Interrupted { iteration: done, checkpoint });
        }
        // Checkpoint when a multiple of `checkpoint_every` was crossed (submissions may be
        // several iterations long).
        if opts.checkpoint_every > 0
            && last / opts.checkpoint_every > (last - k) / opts.checkpoint_every
            && last < cfg.iterations
        {
            last_checkpoint = Some((checkpoint(ctx, &trainer, &ds, dir, &log)?, last));
        }
    }
    let train_seconds = t0.elapsed().as_secs_f64();
    let final_checkpoint = checkpoint(ctx, &trainer, &ds, dir, &log)?;
    // Ctrl-C during the evaluation: the checkpoint is complete; stop between its phases.
    let interrupted = || RunEnd::Interrupted { iteration: done, checkpoint: final_checkpoint.clone() };

    let curve = loss_curve(&log.iter().map(|(i, t, _)| (*i, *t)).collect::<Vec<_>>());
    write(&dir.loss_curve(), &encode_png(curve.as_raw(), curve.width(), curve.height())?)?;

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
    write(&dir.final_render(), &side_by_side(&render, &targets[0], w as usize, h as usize)?)?;
    if opts.profile_every == 0 {
        write(&dir.profile_table(), ctx.profiler().table().as_bytes())?;
        write(&dir.trace(), ctx.profiler().chrome_trace_json().as_bytes())?;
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
        &dir.summary(),
        serde_json::to_string_pretty(&summary).map_err(|e| crate::Error::json(dir.summary().display(), e))?.as_bytes(),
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
