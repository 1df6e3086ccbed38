//! The layout of a run directory ([`RunDir`]) and of an ablation study's directory
//! ([`StudyDir`]): every file name lives here, so the trainer, the study, the command line and
//! a library user agree on where a run keeps what without restating a literal.
//!
//! A run directory holds `config.json` (the resolved configuration), `loss.csv`,
//! `loss_curve.png`, `final_render.png`, `profile.txt` / `profile.json` / `trace.json`,
//! `summary.json` ([`super::RunSummary`]), `eval_<split>.json` and the checkpoint
//! `checkpoint.bin` with its previous generation `checkpoint.bin.prev` (and, after a resume from
//! that previous one, the refused newest set aside as `checkpoint.bin.refused`).

use std::path::{Path, PathBuf};

/// The checkpoint's file name in a run directory.
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";
/// The GPU profile table, its numbers and the GPU timeline (also what `texavatars profile`
/// writes into its output directory).
pub const PROFILE_FILES: [&str; 3] = ["profile.txt", "profile.json", "trace.json"];

/// A directory type's constructor and root, and one path accessor per file of the table: the
/// two layouts below are tables of file names, so each name is written once, in its row.
macro_rules! dir_layout {
    ($dir:ident { $($(#[$doc:meta])* $name:ident => $file:expr,)* }) => {
        impl $dir {
            /// The directory at `root` (nothing is created or read).
            pub fn new(root: impl Into<PathBuf>) -> Self {
                Self { root: root.into() }
            }

            /// The directory itself.
            pub fn root(&self) -> &Path {
                &self.root
            }

            $(
                $(#[$doc])*
                pub fn $name(&self) -> PathBuf {
                    self.root.join($file)
                }
            )*
        }
    };
}

dir_layout!(RunDir {
    /// The newest checkpoint.
    checkpoint => CHECKPOINT_FILE,
    /// The resolved configuration (`config.json`).
    config => "config.json",
    /// The per-iteration losses (`loss.csv`).
    loss_log => "loss.csv",
    /// The plot of the total loss (`loss_curve.png`).
    loss_curve => "loss_curve.png",
    /// The evaluation view beside its ground truth (`final_render.png`).
    final_render => "final_render.png",
    /// The GPU profile table (`profile.txt`).
    profile_table => PROFILE_FILES[0],
    /// The GPU timeline (`trace.json`, Chrome/Perfetto trace format).
    trace => PROFILE_FILES[2],
    /// The outcome of a finished run (`summary.json`).
    summary => "summary.json",
});

dir_layout!(StudyDir {
    /// The markdown table (`ablation.md`).
    table => "ablation.md",
    /// The results as JSON (`ablation.json`).
    results => "ablation.json",
    /// The comparison sheet (`ablation.png`).
    sheet => "ablation.png",
});

/// A run directory: the paths of everything a run writes into it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The checkpoint before the newest (kept by every rotation).
    pub fn previous_checkpoint(&self) -> PathBuf {
        crate::checkpoint::previous_path(&self.checkpoint())
    }

    /// Where a refused newest checkpoint is set aside when a run resumes from the previous one,
    /// so the next rotation keeps the good previous checkpoint instead of the refused one.
    pub fn refused_checkpoint(&self) -> PathBuf {
        self.root.join(format!("{CHECKPOINT_FILE}.refused"))
    }

    /// Whether there is a checkpoint of either generation to resume from.
    pub fn has_checkpoint(&self) -> bool {
        self.checkpoint().exists() || self.previous_checkpoint().exists()
    }

    /// The evaluation of one split (`eval_<split>.json`).
    pub fn eval_report(&self, split: &str) -> PathBuf {
        self.root.join(format!("eval_{split}.json"))
    }

    /// `eval --scales`'s report of one split (`eval_<split>_scales.json`).
    pub fn scales_report(&self, split: &str) -> PathBuf {
        self.root.join(format!("eval_{split}_scales.json"))
    }

    /// The iteration of the last row of `loss.csv`, when it has one.
    pub fn logged_iteration(&self) -> Option<u32> {
        super::log::last_logged_iteration(&self.loss_log())
    }

    /// The iterations of the finished run's summary, when it has a readable one.
    pub fn finished_iterations(&self) -> Option<u32> {
        let text = std::fs::read_to_string(self.summary()).ok()?;
        serde_json::from_str::<super::RunSummary>(&text).ok().map(|s| s.iterations)
    }
}

/// An ablation study's directory: one run directory per variant, the table and the sheet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StudyDir {
    root: PathBuf,
}

impl StudyDir {
    /// The run directory of the variant with id `variant`.
    pub fn run(&self, variant: &str) -> RunDir {
        RunDir::new(self.root.join(variant))
    }
}
