//! [`ablate`]: the study's runs, evaluations, sheet and table (the module docs of [`super`]).

use std::sync::atomic::Ordering;

use engine::Context;

use super::{sheet, AblateOptions, Ablation, ScaleCell, SplitRow, Study, StudyEnd, VariantResult, ALL, SPLITS};
use crate::model::config::TrainConfig;
use crate::progress::Progress;
use crate::run::{run, ResumePolicy, RunDir, RunEnd, RunEvent, RunOptions, RunReport, StudyDir};
use crate::train::eval::{evaluate_run, EvalOptions, EvalReport};
use crate::train::eval_scales::{evaluate_scales, scale_downscale, ScalesOptions, ScalesReport};

/// One variant's run reported into the study's count: its iterations start at `offset`.
struct Offset<'a> {
    study: &'a mut dyn RunReport,
    total: u64,
    offset: u64,
}

impl Progress for Offset<'_> {
    fn start(&mut self, _run_length: u64) {
        self.study.start(self.total);
        self.study.advance(self.offset);
    }

    fn stage(&mut self, what: &str) {
        self.study.stage(what);
    }

    fn advance(&mut self, steps: u64) {
        self.study.advance(steps);
    }

    fn note(&mut self, text: &str) {
        self.study.note(text);
    }
}

impl RunReport for Offset<'_> {
    fn event(&mut self, event: RunEvent<'_>) {
        self.study.event(event);
    }
}

/// An evaluation's stages named by what is evaluated; its own counts are not the study's.
struct Named<'a>(&'a mut dyn RunReport, String);

impl Progress for Named<'_> {
    fn stage(&mut self, what: &str) {
        self.0.stage(&format!("{}: {what}", self.1));
    }

    fn note(&mut self, text: &str) {
        self.0.note(&format!("{}: {text}", self.1));
    }
}

/// Trains `dir` under `cfg` (kept when finished at `cfg.iterations`, resumed from its checkpoint
/// otherwise, which must be of `cfg` but for the length). `Ok(None)`: stopped;
/// `Ok(Some(trained))`: done, `trained` when this call ran iterations (its old evaluations are
/// then stale).
fn train_variant(
    ctx: &Context,
    opts: &AblateOptions,
    cfg: &TrainConfig,
    dir: &RunDir,
    report: &mut Offset<'_>,
) -> crate::Result<Option<bool>> {
    let options = RunOptions {
        dir: dir.clone(),
        policy: ResumePolicy::IDEMPOTENT,
        checkpoint_every: opts.checkpoint_every,
        stop: opts.stop.clone(),
        ..RunOptions::new(&opts.data, dir.root(), cfg.clone())
    };
    Ok(match run(ctx, &options, report)? {
        RunEnd::Finished(_) => Some(true),
        RunEnd::Kept(_) => {
            report.start(0);
            report.advance(u64::from(cfg.iterations));
            Some(false)
        }
        RunEnd::Interrupted { .. } => None,
    })
}

/// How many of a split's `split_views` the study evaluates.
fn views_asked(opts: &AblateOptions, split_views: usize) -> usize {
    if opts.eval_views == 0 {
        split_views
    } else {
        opts.eval_views.min(split_views)
    }
}

/// Whether an evaluation on disk is the one this study asks for (same views and LPIPS views).
fn current(report: &EvalReport, opts: &AblateOptions) -> bool {
    let views = views_asked(opts, report.split_views);
    let lpips = match opts.lpips_views {
        Some(n) => n.min(views),
        None => views,
    };
    report.views == views && report.lpips_views == lpips
}

/// Runs the study (see the module docs of [`super`]), reporting the whole study's iterations,
/// each variant's events and what is being evaluated to `report`.
pub fn ablate(ctx: &Context, opts: &AblateOptions, report: &mut dyn RunReport) -> crate::Result<StudyEnd> {
    opts.method.check()?;
    if !opts.scales.is_empty() {
        check_scales(opts)?;
    }
    let study_dir = StudyDir::new(&opts.out);
    // The method first, then each asked-for removal once, in the table's order.
    let variants: Vec<Ablation> =
        ALL.into_iter().filter(|&v| v == Ablation::Method || opts.variants.contains(&v)).collect();
    let planned: Vec<(Ablation, Result<TrainConfig, &str>)> =
        variants.iter().map(|&v| (v, v.apply(&opts.method))).collect();
    let trained: Vec<(Ablation, &TrainConfig)> =
        planned.iter().filter_map(|(v, c)| c.as_ref().ok().map(|c| (*v, c))).collect();
    let total = u64::from(opts.method.iterations) * trained.len() as u64;
    report.start(total);
    std::fs::create_dir_all(&opts.out).map_err(|e| crate::Error::io(&opts.out, e))?;
    let stopped = || opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst));
    let mut results = Vec::new();
    let mut runs = Vec::new();
    for (i, (v, cfg)) in trained.iter().enumerate() {
        let dir = study_dir.run(v.id());
        report.stage(&format!("{} ({}/{})", v.id(), i + 1, trained.len()));
        let offset = u64::from(opts.method.iterations) * i as u64;
        let mut variant_report = Offset { study: &mut *report, total, offset };
        match train_variant(ctx, opts, cfg, &dir, &mut variant_report)? {
            Some(trained) if !stopped() => {
                if trained {
                    for split in SPLITS {
                        // Stale: evaluated on the run before these iterations.
                        let _ = std::fs::remove_file(dir.eval_report(split));
                        let _ = std::fs::remove_file(dir.scales_report(split));
                    }
                }
            }
            _ => return Ok(StudyEnd::Stopped),
        }
        runs.push((*v, dir));
    }
    for (v, dir) in &runs {
        let mut splits = Vec::new();
        for split in SPLITS {
            if stopped() {
                return Ok(StudyEnd::Stopped);
            }
            let kept = std::fs::read_to_string(dir.eval_report(split))
                .ok()
                .and_then(|text| serde_json::from_str::<EvalReport>(&text).ok())
                .filter(|r| current(r, opts));
            let report = match kept {
                Some(report) => report,
                None => {
                    let eval = EvalOptions {
                        run: dir.root().to_path_buf(),
                        data: Some(opts.data.clone()),
                        split: split.into(),
                        max_views: opts.eval_views,
                        lpips_views: opts.lpips_views,
                    };
                    evaluate_run(ctx, &eval, &mut Named(&mut *report, format!("{} {split}", v.id())))?
                }
            };
            splits.push(SplitRow {
                split: split.into(),
                views: report.views,
                lpips: report.lpips,
                ssim: report.ssim,
                psnr: report.psnr,
            });
        }
        let scales = if opts.scales.is_empty() {
            Vec::new()
        } else {
            if stopped() {
                return Ok(StudyEnd::Stopped);
            }
            variant_scales(ctx, opts, dir, &mut Named(&mut *report, format!("{} novel_view scales", v.id())))?
        };
        results.push(VariantResult { variant: v.id().into(), label: v.label().into(), skipped: None, splits, scales });
    }
    for (v, cfg) in &planned {
        if let Err(why) = cfg {
            results.push(VariantResult {
                variant: v.id().into(),
                label: v.label().into(),
                skipped: Some((*why).into()),
                splits: Vec::new(),
                scales: Vec::new(),
            });
        }
    }
    results.sort_by_key(|r| ALL.iter().position(|a| a.id() == r.variant));
    report.stage("comparison sheet");
    let sheet_runs: Vec<(Ablation, std::path::PathBuf)> =
        runs.iter().map(|(v, dir)| (*v, dir.root().to_path_buf())).collect();
    let sheet = sheet::write_sheet(ctx, &opts.data, &sheet_runs, &study_dir.sheet(), &mut *report)?;
    let study = Study {
        data: opts.data.display().to_string(),
        iterations: opts.method.iterations,
        method: opts.method.clone(),
        variants: results,
        sheet,
    };
    let write = |path: std::path::PathBuf, bytes: &[u8]| {
        crate::write_atomic(&path, bytes).map_err(|e| crate::Error::io(&path, e))
    };
    write(study_dir.table(), super::markdown(&study).as_bytes())?;
    write(
        study_dir.results(),
        (serde_json::to_string_pretty(&study).map_err(|e| crate::Error::json(study_dir.results().display(), e))?
            + "\n")
            .as_bytes(),
    )?;
    Ok(StudyEnd::Finished(Box::new(study)))
}

/// Every asked-for scale against the dataset's resolution, before anything trains.
fn check_scales(opts: &AblateOptions) -> crate::Result<()> {
    let options = crate::dataset::LoadOptions { keep_images: false, threads: 0 };
    let ds = crate::dataset::load_with(&opts.data, &options)?;
    let full = ds.cameras.first().map(|c| (c.width, c.height)).ok_or_else(|| crate::Error::input("no cameras"))?;
    for &s in &opts.scales {
        scale_downscale(s, opts.method.downscale, full)?;
    }
    Ok(())
}

/// A variant's `novel_view` at the study's scales: its kept `eval_novel_view_scales.json` when
/// that has the same scales and views, else evaluated again.
fn variant_scales(
    ctx: &Context,
    opts: &AblateOptions,
    dir: &RunDir,
    progress: &mut dyn Progress,
) -> crate::Result<Vec<ScaleCell>> {
    let split = "novel_view";
    let kept = std::fs::read_to_string(dir.scales_report(split))
        .ok()
        .and_then(|text| serde_json::from_str::<ScalesReport>(&text).ok())
        .filter(|r| {
            r.views == views_asked(opts, r.split_views)
                && r.rows.iter().map(|row| row.scale).eq(opts.scales.iter().copied())
        });
    let report = match kept {
        Some(r) => r,
        None => evaluate_scales(
            ctx,
            &ScalesOptions {
                run: dir.root().to_path_buf(),
                data: Some(opts.data.clone()),
                split: split.into(),
                max_views: opts.eval_views,
                scales: opts.scales.clone(),
            },
            progress,
        )?,
    };
    Ok(report
        .rows
        .iter()
        .map(|r| ScaleCell { scale: r.scale, image: r.image, views: r.per_view.len(), ssim: r.ssim, psnr: r.psnr })
        .collect())
}
