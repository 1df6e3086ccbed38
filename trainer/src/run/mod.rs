//! A training run on a run directory: [`run`] decides how it starts by the one resume policy
//! ([`resume`]), trains, checkpoints, evaluates and writes the directory ([`dir::RunDir`]'s
//! layout). Progress and notes go to the caller's [`RunReport`]; the library never prints.
//!
//! What the run writes:
//!
//! - `config.json` — the resolved configuration;
//! - `loss.csv` — per logged iteration: total, photometric, L1, SSIM, MSE, both regularizers,
//!   the perceptual loss (unweighted; empty before the term's kick-in or without it);
//! - `loss_curve.png` — [`crate::train::plot::loss_curve`] of the total loss;
//! - `final_render.png` — the evaluation view rendered (left) beside its ground truth (right);
//! - `profile.txt` — the GPU profile table (per-stage time, aggregated over iterations);
//! - `trace.json` — the GPU timeline of the last iterations (Chrome/Perfetto trace format);
//!   with [`RunOptions::profile_every`] `K > 0` instead, these two and `profile.json` are
//!   [`crate::train::profile`] reports of the latest window of `K` iterations (training only),
//!   rewritten every `K` iterations and, for a shorter remainder, at the end;
//! - `summary.json` — [`RunSummary`] (with the targets' mode, also reported at the start);
//! - `checkpoint.bin` (and `checkpoint.bin.prev`, the one before) — [`crate::train::snapshot`],
//!   every `checkpoint_every` iterations, at the end and when stopped.
//!
//! Resume: the trainer is restored from the checkpoint [`resume::decide`] picked and runs the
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

pub mod dir;
mod job;
mod log;
pub mod resume;
mod summary;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

pub use dir::{RunDir, StudyDir};
pub use job::run;
pub use resume::{OnChangedConfig, OnCheckpoint, ResumeError, ResumePolicy, Start};
pub use summary::{RunSummary, StageTime};

use crate::model::config::TrainConfig;
use crate::progress::Progress;

/// What to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The dataset directory.
    pub data: PathBuf,
    /// The run directory (created).
    pub dir: RunDir,
    /// The configuration asked for (its `iterations` is the run length); `None`: the checkpoint's.
    pub config: Option<TrainConfig>,
    /// Overrides the configuration's `iterations` (the asked one's or the checkpoint's).
    pub iterations: Option<u32>,
    /// What to do with what the directory holds already.
    pub policy: ResumePolicy,
    /// Read the loss back every this many iterations (progress, `loss.csv`).
    pub log_every: u32,
    /// Evaluate at most this many views of the evaluation split.
    pub max_eval_views: usize,
    /// Write `checkpoint.bin` every this many iterations (0: only at the end and when
    /// stopped).
    pub checkpoint_every: u32,
    /// When set (Ctrl-C), stop after the current submission with a checkpoint.
    pub stop: Option<Arc<AtomicBool>>,
    /// Write the profile of the last this many iterations every this many iterations (module
    /// docs; 0: off, one whole-run profile at the end).
    pub profile_every: u32,
}

impl RunOptions {
    /// A new run of `config` on `data` into `dir` (restarting whatever is there), with the
    /// command line's defaults: the loss every 10 iterations, 16 evaluation views, a checkpoint
    /// every 500 iterations, no profile windows, no stop flag.
    pub fn new(data: impl Into<PathBuf>, dir: impl Into<PathBuf>, config: TrainConfig) -> Self {
        Self {
            data: data.into(),
            dir: RunDir::new(dir),
            config: Some(config),
            iterations: None,
            policy: ResumePolicy::RESTART,
            log_every: 10,
            max_eval_views: 16,
            checkpoint_every: 500,
            stop: None,
            profile_every: 0,
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone)]
pub enum RunEnd {
    /// All iterations ran and the run directory is complete.
    Finished(Box<RunSummary>),
    /// Nothing was run: the directory held this run finished at the asked length
    /// ([`ResumePolicy::keep_finished`]).
    Kept(Box<RunSummary>),
    /// Stopped by [`RunOptions::stop`] after `iteration` iterations, checkpoint written.
    Interrupted {
        /// Iterations completed (the checkpoint's).
        iteration: u32,
        /// The checkpoint written.
        checkpoint: PathBuf,
    },
}

impl RunEnd {
    /// The summary of a finished or kept run (panics on an interrupted one: for tests).
    pub fn finished(self) -> RunSummary {
        match self {
            Self::Finished(s) | Self::Kept(s) => *s,
            Self::Interrupted { iteration, .. } => panic!("the run was interrupted at iteration {iteration}"),
        }
    }
}

/// Something a run tells its caller besides progress.
#[derive(Debug, Clone, Copy)]
pub enum RunEvent<'a> {
    /// How the training targets are held (resident or streamed, and why).
    Targets(&'a str),
    /// Resuming from `checkpoint` at `iteration`.
    Resuming {
        /// The checkpoint.
        checkpoint: &'a Path,
        /// Its iteration.
        iteration: u64,
    },
    /// The newest checkpoint was passed over for the previous one; the reason.
    FellBack(&'a str),
    /// The refused newest checkpoint was moved aside.
    SetAside {
        /// Where it was.
        from: &'a Path,
        /// Where it is.
        to: &'a Path,
    },
}

impl std::fmt::Display for RunEvent<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunEvent::Targets(how) => write!(f, "{how}"),
            RunEvent::Resuming { checkpoint, iteration } => {
                write!(f, "resuming {} at iteration {iteration}", checkpoint.display())
            }
            RunEvent::FellBack(why) => write!(f, "warning: {why}"),
            RunEvent::SetAside { from, to } => write!(f, "moved the refused {} to {}", from.display(), to.display()),
        }
    }
}

/// Receives a run's progress (iterations: [`Progress::start`] with the run's length, then
/// [`Progress::advance`] from the starting iteration on; [`Progress::stage`] carries the
/// latest loss and PSNR) and its events.
pub trait RunReport: Progress {
    /// Something happened worth telling (a [`RunEvent`]). Default: nothing.
    fn event(&mut self, _event: RunEvent<'_>) {}
}

impl RunReport for crate::progress::Silent {}
