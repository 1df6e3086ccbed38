//! The one resume policy: what a run does with a checkpoint already in its directory, which
//! configuration it trains with, and which checkpoint it continues from.
//!
//! - **Existing checkpoint** ([`OnCheckpoint`]): start afresh anyway (`Restart`: the first new
//!   checkpoint rotates the old one to `.prev`), resume when there is one (`Resume`), or resume
//!   and refuse a directory without one (`Require`). Either generation counts: a run whose newest
//!   checkpoint was lost or set aside still resumes from its `.prev`.
//! - **Configuration**: the checkpoint's wins — a run continues as it was trained. A configuration
//!   asked for that differs from it in anything but `iterations` (the run's length, which a
//!   resume may extend) is refused by default, naming every differing field
//!   ([`ResumeError::ChangedConfig`]): silently continuing a seed-3 run as if it were the seed-5
//!   one asked for gives a run that is neither, and silently training the asked one from the
//!   checkpoint's weights is worse. [`OnChangedConfig::UseCheckpoint`] takes the checkpoint's
//!   configuration over the asked one instead, for a caller that knows the asked one is only a
//!   default. No configuration asked for means the checkpoint's, which must then exist.
//! - **Which checkpoint**: the newest; when it is missing or unreadable (truncated, corrupt, of
//!   another version), the previous generation, with the reason kept in [`Resume::fell_back`];
//!   both unreadable is an error naming both files. A run resumed from `.prev` sets the refused
//!   newest aside ([`set_aside_refused`]) so the next rotation keeps the good one.
//! - **Finished runs**: with [`ResumePolicy::keep_finished`], a run whose `summary.json` and
//!   checkpoint are both at the asked length is kept as it is ([`Start::Finished`]).
//! - A checkpoint past the asked length is refused ([`ResumeError::PastEnd`]).

use std::path::PathBuf;

use super::dir::RunDir;
use super::RunSummary;
use crate::checkpoint::{read_latest, Checkpoint, CheckpointError};
use crate::model::config::TrainConfig;
use crate::train::snapshot::checkpoint_config;

/// What to do with a checkpoint already in the run directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnCheckpoint {
    /// Start afresh even when there is one.
    Restart,
    /// Resume from it when there is one, start afresh otherwise.
    Resume,
    /// Resume from it; a directory without one is an error.
    Require,
}

/// What to do when the configuration asked for differs from the checkpoint's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnChangedConfig {
    /// Refuse, naming the differing fields.
    Refuse,
    /// Continue with the checkpoint's configuration (the asked one's `iterations` still sets the
    /// length).
    UseCheckpoint,
}

/// How a run treats what its directory already holds (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResumePolicy {
    /// An existing checkpoint.
    pub on_checkpoint: OnCheckpoint,
    /// A configuration that differs from the checkpoint's.
    pub on_changed_config: OnChangedConfig,
    /// Keep a run finished at the asked length instead of evaluating it again.
    pub keep_finished: bool,
}

impl ResumePolicy {
    /// Always a new run (`texavatars train` without `--resume`).
    pub const RESTART: Self =
        Self { on_checkpoint: OnCheckpoint::Restart, on_changed_config: OnChangedConfig::Refuse, keep_finished: false };
    /// Continue a run that must have a checkpoint (`texavatars train --resume`).
    pub const REQUIRE: Self =
        Self { on_checkpoint: OnCheckpoint::Require, on_changed_config: OnChangedConfig::Refuse, keep_finished: false };
    /// Continue a run when there is one, keep a finished one, start it otherwise (a study's
    /// variant, a batch job: idempotent reruns).
    pub const IDEMPOTENT: Self =
        Self { on_checkpoint: OnCheckpoint::Resume, on_changed_config: OnChangedConfig::Refuse, keep_finished: true };
}

/// How a run starts.
#[derive(Debug)]
pub enum Start {
    /// From a freshly initialized model.
    Fresh(Box<TrainConfig>),
    /// From a checkpoint.
    Resume(Box<Resume>),
    /// Nothing to train: the run finished at the asked length.
    Finished(Box<RunSummary>),
}

impl Start {
    /// The configuration the run trains with (`None` for a finished one).
    pub fn config(&self) -> Option<&TrainConfig> {
        match self {
            Start::Fresh(c) => Some(c.as_ref()),
            Start::Resume(r) => Some(&r.config),
            Start::Finished(_) => None,
        }
    }
}

/// A resume from a checkpoint.
#[derive(Debug)]
pub struct Resume {
    /// The checkpoint's configuration with the asked length.
    pub config: TrainConfig,
    /// The checkpoint.
    pub checkpoint: Checkpoint,
    /// The file it was read from (the newest, or the previous generation).
    pub path: PathBuf,
    /// Why the newest was not used, when `path` is the previous generation.
    pub fell_back: Option<String>,
}

/// One field in which the asked configuration differs from the checkpoint's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigDifference {
    /// The field of `config.json`.
    pub field: String,
    /// Its value in the checkpoint (JSON; `-` when absent).
    pub checkpoint: String,
    /// Its value asked for.
    pub asked: String,
}

impl std::fmt::Display for ConfigDifference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {} there, {} here", self.field, self.checkpoint, self.asked)
    }
}

/// Why a run cannot start as asked.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// Resuming was required (or no configuration was given) and there is no checkpoint.
    #[error("{}: no checkpoint in run directory {} (train it first, or with --checkpoint-every)", path.display(), dir.display())]
    NoCheckpoint {
        /// The run directory.
        dir: PathBuf,
        /// The checkpoint looked for.
        path: PathBuf,
    },
    /// Neither generation could be read; the error names each file and why.
    #[error(transparent)]
    Unreadable(#[from] CheckpointError),
    /// The checkpoint's configuration could not be read.
    #[error(transparent)]
    CheckpointConfig(Box<crate::Error>),
    /// The configuration asked for is another than the checkpoint's.
    #[error(
        "{}: this run was trained with another configuration than the one asked for ({}); resume it with its own, \
         use another directory, or remove this one",
        path.display(),
        differences.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ")
    )]
    ChangedConfig {
        /// The checkpoint.
        path: PathBuf,
        /// Every differing field.
        differences: Vec<ConfigDifference>,
    },
    /// The checkpoint is past the asked length.
    #[error("{}: the checkpoint is at iteration {iteration}, past --iterations {target}", path.display())]
    PastEnd {
        /// The checkpoint.
        path: PathBuf,
        /// Its iteration.
        iteration: u64,
        /// The asked length.
        target: u32,
    },
    /// Setting the refused newest checkpoint aside failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
}

/// The newest readable checkpoint of `dir`: the checkpoint, its file, and why the newest was
/// passed over when the file is the previous generation.
pub fn latest_checkpoint(dir: &RunDir) -> Result<(Checkpoint, PathBuf, Option<String>), ResumeError> {
    if !dir.has_checkpoint() {
        return Err(ResumeError::NoCheckpoint { dir: dir.root().to_path_buf(), path: dir.checkpoint() });
    }
    Ok(read_latest(&dir.checkpoint())?)
}

/// Decides how the run in `dir` starts under `policy`, asked for `config` (`None`: the
/// checkpoint's) with `iterations` overriding its length (module docs).
pub fn decide(
    dir: &RunDir,
    policy: &ResumePolicy,
    config: Option<&TrainConfig>,
    iterations: Option<u32>,
) -> Result<Start, ResumeError> {
    let with_length = |mut c: TrainConfig| {
        if let Some(n) = iterations {
            c.iterations = n;
        }
        c
    };
    let resume = match policy.on_checkpoint {
        OnCheckpoint::Restart => false,
        OnCheckpoint::Resume => dir.has_checkpoint(),
        OnCheckpoint::Require => true,
    };
    if !resume {
        if let Some(c) = config {
            return Ok(Start::Fresh(Box::new(with_length(c.clone()))));
        }
    }
    let (checkpoint, path, fell_back) = latest_checkpoint(dir)?;
    let trained = checkpoint_config(&checkpoint, &path).map_err(|e| ResumeError::CheckpointConfig(Box::new(e)))?;
    if !resume {
        return Ok(Start::Fresh(Box::new(with_length(trained))));
    }
    let asked = config.cloned().map(with_length);
    let target = asked.as_ref().map_or(iterations.unwrap_or(trained.iterations), |c| c.iterations);
    let resumed = TrainConfig { iterations: target, ..trained };
    if let Some(asked) = &asked {
        if *asked != resumed && policy.on_changed_config == OnChangedConfig::Refuse {
            return Err(ResumeError::ChangedConfig { path, differences: differences(&resumed, asked) });
        }
    }
    if checkpoint.iteration > u64::from(target) {
        return Err(ResumeError::PastEnd { path, iteration: checkpoint.iteration, target });
    }
    if policy.keep_finished && checkpoint.iteration == u64::from(target) && dir.finished_iterations() == Some(target) {
        if let Some(summary) = read_summary(dir) {
            return Ok(Start::Finished(Box::new(summary)));
        }
    }
    Ok(Start::Resume(Box::new(Resume { config: resumed, checkpoint, path, fell_back })))
}

fn read_summary(dir: &RunDir) -> Option<RunSummary> {
    serde_json::from_str(&std::fs::read_to_string(dir.summary()).ok()?).ok()
}

/// Every field of `config.json` in which `asked` differs from `trained`.
pub fn differences(trained: &TrainConfig, asked: &TrainConfig) -> Vec<ConfigDifference> {
    let fields = |c: &TrainConfig| match serde_json::from_str::<serde_json::Value>(&c.to_json()) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => serde_json::Map::new(),
    };
    let (there, here) = (fields(trained), fields(asked));
    let mut names: Vec<&String> = there.keys().chain(here.keys()).collect();
    names.sort();
    names.dedup();
    let show = |v: Option<&serde_json::Value>| v.map_or("-".to_string(), ToString::to_string);
    names
        .into_iter()
        .filter(|n| there.get(*n) != here.get(*n))
        .map(|n| ConfigDifference { field: n.clone(), checkpoint: show(there.get(n)), asked: show(here.get(n)) })
        .collect()
}

/// After a resume from the previous generation: moves the refused newest checkpoint to
/// [`RunDir::refused_checkpoint`], so the next rotation keeps the good previous one. Returns
/// `(from, to)` when it moved one.
pub fn set_aside_refused(dir: &RunDir, resume: &Resume) -> Result<Option<(PathBuf, PathBuf)>, ResumeError> {
    let current = dir.checkpoint();
    if resume.path == current || !current.exists() {
        return Ok(None);
    }
    let aside = dir.refused_checkpoint();
    std::fs::rename(&current, &aside).map_err(|source| ResumeError::Io { path: current.clone(), source })?;
    Ok(Some((current, aside)))
}

#[cfg(test)]
#[path = "resume_tests.rs"]
mod tests;
