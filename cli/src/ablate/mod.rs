//! `texavatars ablate`: the paper's Table 2 (§5.4) on your data — the method and each single
//! removal trained with the same seed and schedule, evaluated on `novel_expression` and
//! `novel_view`, tabled, and compared on the same views.
//!
//! Variants ([`Ablation`]): `method` (the configuration as given), `no_vgg` (`vgg_weight = 0`),
//! `no_global_uv` (`sampling = "local_uv"`), `no_jacobian` (`deformation = "scaled_rotation"`),
//! `no_emotion` (`emotion_code = false`). A removal that would train the method again (no VGG
//! term to remove at a preset without it) is not trained and says so in the table.
//!
//! Layout of `DIR`: one run directory per variant (`DIR/<variant>/`, a `texavatars train` run:
//! resumable — one finished at the study's length is kept, a stopped or shorter one resumes from
//! its checkpoint, one of another configuration is refused), its `eval_<split>.json` (kept when it
//! covers the views asked for, redone otherwise), then `DIR/ablation.md` and `DIR/ablation.json` (LPIPS, SSIM, PSNR, mean
//! ± std over the views) and `DIR/ablation.png` ([`sheet`]). One progress bar covers the whole
//! study's iterations.

pub mod sheet;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use engine::Context;
use serde::Serialize;
use texavatars::model::config::{Deformation, Sampling, TrainConfig};
use texavatars::progress::Progress;
use texavatars::train::eval::{evaluate_run, report_path, EvalOptions, EvalReport, MeanStd};
use texavatars::train::snapshot::{checkpoint_config, read_run_checkpoint, CHECKPOINT_FILE};

use crate::bar::progress_bar;
use crate::run::{train, RunEnd, RunOptions, SharedBar};

/// One variant of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ablation {
    /// The configuration as given.
    Method,
    /// Without the VGG perceptual term.
    NoVgg,
    /// Local-UV instead of global-UV resampling.
    NoGlobalUv,
    /// GaussianAvatars' scaled rotation instead of the Jacobian.
    NoJacobian,
    /// Without the emotion code η.
    NoEmotion,
}

/// Every variant, in the table's order.
pub const ALL: [Ablation; 5] =
    [Ablation::Method, Ablation::NoVgg, Ablation::NoGlobalUv, Ablation::NoJacobian, Ablation::NoEmotion];

/// The splits evaluated, in the table's order.
pub const SPLITS: [&str; 2] = ["novel_expression", "novel_view"];

impl Ablation {
    /// The name on the command line and of its run directory.
    pub fn id(self) -> &'static str {
        match self {
            Ablation::Method => "method",
            Ablation::NoVgg => "no_vgg",
            Ablation::NoGlobalUv => "no_global_uv",
            Ablation::NoJacobian => "no_jacobian",
            Ablation::NoEmotion => "no_emotion",
        }
    }

    /// The table's row label (the paper's wording).
    pub fn label(self) -> &'static str {
        match self {
            Ablation::Method => "Ours (method)",
            Ablation::NoVgg => "w/o VGG loss",
            Ablation::NoGlobalUv => "w/o global UV (local-UV resampling)",
            Ablation::NoJacobian => "w/o Jacobian (scaled rotation)",
            Ablation::NoEmotion => "w/o emotion code",
        }
    }

    /// A variant by id; unknown ones are refused naming the allowed.
    pub fn parse(id: &str) -> texavatars::Result<Self> {
        ALL.into_iter().find(|a| a.id() == id).ok_or_else(|| {
            let ids: Vec<&str> = ALL.iter().map(|a| a.id()).collect();
            texavatars::Error::Input(format!("unknown variant {id:?} (one of {})", ids.join(", ")))
        })
    }

    /// The method's configuration with this removal, or why it is not a removal of it.
    pub fn apply(self, method: &TrainConfig) -> Result<TrainConfig, &'static str> {
        let mut c = method.clone();
        let (changed, why) = match self {
            Ablation::Method => return Ok(c),
            Ablation::NoVgg => (std::mem::replace(&mut c.vgg_weight, 0.0) != 0.0, "the method has no VGG term here"),
            Ablation::NoGlobalUv => (
                std::mem::replace(&mut c.sampling, Sampling::LocalUv) != Sampling::LocalUv,
                "the method already samples in local UV",
            ),
            Ablation::NoJacobian => (
                std::mem::replace(&mut c.deformation, Deformation::ScaledRotation) != Deformation::ScaledRotation,
                "the method already uses the scaled rotation",
            ),
            Ablation::NoEmotion => {
                (std::mem::replace(&mut c.emotion_code, false), "the method already leaves the emotion code out")
            }
        };
        if changed {
            Ok(c)
        } else {
            Err(why)
        }
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct AblateOptions {
    /// The dataset.
    pub data: PathBuf,
    /// The study's directory.
    pub out: PathBuf,
    /// The method's configuration (the removals differ from it in one field each).
    pub method: TrainConfig,
    /// The variants, each once in any order; the table follows [`ALL`]'s (the method is always
    /// trained: the others compare with it).
    pub variants: Vec<Ablation>,
    /// At most this many views per split (0: all).
    pub eval_views: usize,
    /// LPIPS on at most this many of them (`None`: all).
    pub lpips_views: Option<usize>,
    /// `train --checkpoint-every`.
    pub checkpoint_every: u32,
    /// Draw the study's bar.
    pub progress: bool,
    /// Set by a signal: stop with a checkpoint.
    pub stop: Option<Arc<AtomicBool>>,
}

/// One variant's row.
#[derive(Debug, Clone, Serialize)]
pub struct VariantResult {
    /// [`Ablation::id`].
    pub variant: String,
    /// [`Ablation::label`].
    pub label: String,
    /// Why it was not trained (a removal of nothing), else `None`.
    pub skipped: Option<String>,
    /// Per split in [`SPLITS`] order: `(split, views, LPIPS, SSIM, PSNR)`.
    pub splits: Vec<SplitRow>,
}

/// One split of a variant's row.
#[derive(Debug, Clone, Serialize)]
pub struct SplitRow {
    /// The split.
    pub split: String,
    /// Views evaluated.
    pub views: usize,
    /// LPIPS-VGG (`None`: not measured).
    pub lpips: Option<MeanStd>,
    /// SSIM.
    pub ssim: MeanStd,
    /// PSNR (dB).
    pub psnr: MeanStd,
}

/// `DIR/ablation.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Study {
    /// The dataset.
    pub data: String,
    /// Iterations of every variant.
    pub iterations: u32,
    /// The method's configuration.
    pub method: TrainConfig,
    /// Every variant asked for.
    pub variants: Vec<VariantResult>,
    /// The comparison sheet and what its columns are.
    pub sheet: sheet::SheetInfo,
}

/// How a study ended.
#[derive(Debug)]
pub enum StudyEnd {
    /// Everything ran.
    Finished(Box<Study>),
    /// A signal stopped it; every run directory is resumable.
    Stopped,
}

/// Iterations of the run's `summary.json`, when it has one.
fn finished_iterations(run: &Path) -> Option<u32> {
    let text = std::fs::read_to_string(run.join("summary.json")).ok()?;
    serde_json::from_str::<crate::run::RunSummary>(&text).ok().map(|s| s.iterations)
}

/// Trains `run` under `cfg`: kept when it finished at `cfg.iterations`, resumed from its
/// checkpoint otherwise (which must be of `cfg` but for the length). `Ok(None)`: stopped;
/// `Ok(Some(trained))`: done, `trained` when this call ran iterations (its old evaluations are
/// then stale).
fn train_variant(
    ctx: &Context,
    opts: &AblateOptions,
    cfg: &TrainConfig,
    run: &Path,
    bar: SharedBar,
) -> texavatars::Result<Option<bool>> {
    let resume = if run.join(CHECKPOINT_FILE).exists() {
        let (c, path) = read_run_checkpoint(run)?;
        let trained = TrainConfig { iterations: cfg.iterations, ..checkpoint_config(&c, &path)? };
        if trained != *cfg {
            return Err(texavatars::Error::Input(format!(
                "{}: this run was trained with another configuration than the study asks for now; use \
                 another --out, or remove the directory",
                run.display()
            )));
        }
        if finished_iterations(run) == Some(cfg.iterations) && c.iteration == u64::from(cfg.iterations) {
            bar.bar.set_position(bar.offset + u64::from(cfg.iterations));
            return Ok(Some(false));
        }
        Some((c, path))
    } else {
        None
    };
    let options = RunOptions {
        data: opts.data.clone(),
        out: run.to_path_buf(),
        config: cfg.clone(),
        log_every: 10,
        progress: false,
        max_eval_views: 16,
        checkpoint_every: opts.checkpoint_every,
        resume,
        stop: opts.stop.clone(),
        profile_every: 0,
        shared_bar: Some(bar),
    };
    Ok(match train(ctx, &options)? {
        RunEnd::Finished(_) => Some(true),
        RunEnd::Interrupted { .. } => None,
    })
}

/// Whether an evaluation on disk is the one this study asks for (same views and LPIPS views).
fn current(report: &EvalReport, opts: &AblateOptions) -> bool {
    let views = if opts.eval_views == 0 { report.split_views } else { opts.eval_views.min(report.split_views) };
    let lpips = match opts.lpips_views {
        Some(n) => n.min(views),
        None => views,
    };
    report.views == views && report.lpips_views == lpips
}

/// The study's bar as the evaluation's progress: it names what is evaluated.
struct Named<'a>(&'a indicatif::ProgressBar, String);

impl Progress for Named<'_> {
    fn stage(&mut self, what: &str) {
        self.0.set_message(format!("{}: {what}", self.1));
    }
}

/// Runs the study (see the module docs).
pub fn ablate(ctx: &Context, opts: &AblateOptions) -> texavatars::Result<StudyEnd> {
    opts.method.check()?;
    // The method first, then each asked-for removal once, in the table's order.
    let variants: Vec<Ablation> =
        ALL.into_iter().filter(|&v| v == Ablation::Method || opts.variants.contains(&v)).collect();
    let mut planned = Vec::new();
    for &v in &variants {
        planned.push((v, v.apply(&opts.method)));
    }
    let trained: Vec<&(Ablation, Result<TrainConfig, &str>)> = planned.iter().filter(|(_, c)| c.is_ok()).collect();
    let total = u64::from(opts.method.iterations) * trained.len() as u64;
    let bar = progress_bar(total, opts.progress);
    std::fs::create_dir_all(&opts.out).map_err(|e| texavatars::Error::io(&opts.out, e))?;
    let stopped = || opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst));
    let mut results = Vec::new();
    let mut runs = Vec::new();
    for (i, (v, cfg)) in trained.iter().enumerate() {
        let cfg = cfg.as_ref().expect("filtered");
        let run = opts.out.join(v.id());
        bar.set_message(format!("{} ({}/{})", v.id(), i + 1, trained.len()));
        let offset = u64::from(opts.method.iterations) * i as u64;
        match train_variant(ctx, opts, cfg, &run, SharedBar { bar: bar.clone(), offset })? {
            Some(trained) if !stopped() => {
                if trained {
                    for split in SPLITS {
                        let _ = std::fs::remove_file(report_path(&run, split));
                    }
                }
            }
            _ => {
                bar.abandon();
                return Ok(StudyEnd::Stopped);
            }
        }
        runs.push((*v, run));
    }
    for (v, run) in &runs {
        let mut splits = Vec::new();
        for split in SPLITS {
            if stopped() {
                bar.abandon();
                return Ok(StudyEnd::Stopped);
            }
            let path = report_path(run, split);
            let kept = std::fs::read_to_string(&path)
                .ok()
                .and_then(|text| serde_json::from_str::<EvalReport>(&text).ok())
                .filter(|r| current(r, opts));
            let report = match kept {
                Some(report) => report,
                None => {
                    let eval = EvalOptions {
                        run: run.clone(),
                        data: Some(opts.data.clone()),
                        split: split.into(),
                        max_views: opts.eval_views,
                        lpips_views: opts.lpips_views,
                    };
                    evaluate_run(ctx, &eval, &mut Named(&bar, format!("{} {split}", v.id())))?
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
        results.push(VariantResult { variant: v.id().into(), label: v.label().into(), skipped: None, splits });
    }
    for (v, cfg) in &planned {
        if let Err(why) = cfg {
            results.push(VariantResult {
                variant: v.id().into(),
                label: v.label().into(),
                skipped: Some((*why).into()),
                splits: Vec::new(),
            });
        }
    }
    results.sort_by_key(|r| ALL.iter().position(|a| a.id() == r.variant));
    bar.set_message("comparison sheet");
    let sheet = sheet::write_sheet(ctx, &opts.data, &runs, &opts.out.join("ablation.png"))?;
    bar.finish_and_clear();
    let study = Study {
        data: opts.data.display().to_string(),
        iterations: opts.method.iterations,
        method: opts.method.clone(),
        variants: results,
        sheet,
    };
    let write = |name: &str, bytes: &[u8]| {
        let path = opts.out.join(name);
        texavatars::write_atomic(&path, bytes).map_err(|e| texavatars::Error::io(&path, e))
    };
    write("ablation.md", markdown(&study).as_bytes())?;
    write("ablation.json", (serde_json::to_string_pretty(&study).map_err(|e| e.to_string())? + "\n").as_bytes())?;
    Ok(StudyEnd::Finished(Box::new(study)))
}

/// The Table-2-style markdown: one row per variant, LPIPS ↓ / SSIM ↑ / PSNR ↑ per split.
pub fn markdown(study: &Study) -> String {
    let mut t = String::from("| variant |");
    let mut rule = String::from("|---|");
    for split in SPLITS {
        t += &format!(" {split} LPIPS ↓ | {split} SSIM ↑ | {split} PSNR ↑ |");
        rule += "---:|---:|---:|";
    }
    t += &format!("\n{rule}\n");
    for v in &study.variants {
        t += &format!("| {} |", v.label);
        if let Some(why) = &v.skipped {
            t += &format!(" not trained: {why} |{}\n", " |".repeat(3 * SPLITS.len() - 1));
            continue;
        }
        for s in &v.splits {
            t += &format!(
                " {} | {} | {} |",
                MeanStd::cell(s.lpips, 4),
                MeanStd::cell(Some(s.ssim), 4),
                MeanStd::cell(Some(s.psnr), 2)
            );
        }
        t += "\n";
    }
    let views: Vec<String> = study
        .variants
        .iter()
        .find(|v| v.skipped.is_none())
        .map(|v| v.splits.iter().map(|s| format!("{} {}", s.views, s.split)).collect())
        .unwrap_or_default();
    t += &format!(
        "\n{} iterations each, the same seed and schedule; mean ± sample std over {} views. Sheet: {}.\n",
        study.iterations,
        views.join(" and "),
        study.sheet.columns.join(" | ")
    );
    t
}
