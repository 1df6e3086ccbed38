//! The ablation study (`texavatars ablate`): the paper's Table 2 (§5.4) on your data — the
//! method and each single removal trained with the same seed and schedule, evaluated on
//! `novel_expression` and `novel_view`, tabled, and compared on the same views.
//!
//! Variants ([`Ablation`]): `method` (the configuration as given), `no_vgg` (`vgg_weight = 0`),
//! `no_global_uv` (`sampling = "local_uv"`), `no_jacobian` (`deformation = "scaled_rotation"`),
//! `no_emotion` (`emotion_code = false`); and two additions, `mip2d` (`antialias = "mip2d"`)
//! and `mip` (`antialias = "mip"`), which run when asked for (the paper's table is the default). A variant that would train the
//! method again (no VGG term to remove at a preset without it) is not trained and says so in the
//! table.
//!
//! Layout of `DIR` ([`crate::run::StudyDir`]): one run directory per variant (`DIR/<variant>/`,
//! a [`crate::run::run`] under [`crate::run::ResumePolicy::IDEMPOTENT`]: one finished at the
//! study's length is kept, a stopped or shorter one resumes from its checkpoint, one of another
//! configuration is refused naming the differing fields), its `eval_<split>.json` (kept when it
//! covers the views asked for, redone otherwise), then `DIR/ablation.md` and `DIR/ablation.json`
//! (LPIPS, SSIM, PSNR, mean ± std over the views) and `DIR/ablation.png` ([`sheet`]). With
//! `scales` (`ablate --scales 0.5,1,2`), every variant's held-out camera is also evaluated at
//! those multiples of the training size ([`crate::train::eval_scales`]; each scale checked against
//! the dataset before anything trains), a second table. Progress
//! covers the whole study's iterations as one count ([`crate::run::RunReport`]).

mod mouth;
pub mod sheet;
mod study;
mod table;

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use serde::Serialize;

use crate::model::config::{Antialias, Deformation, Sampling, TrainConfig};
use crate::train::eval::MeanStd;

pub use mouth::most_deforming;
pub use study::ablate;
pub use table::markdown;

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
    /// With gsplat's antialiased 2D filter (an addition, not in the paper's table).
    Mip2d,
    /// With the 2D filter and Mip-Splatting's 3D filter (an addition too).
    Mip,
}

/// Every variant, in the table's order.
pub const ALL: [Ablation; 7] = [
    Ablation::Method,
    Ablation::NoVgg,
    Ablation::NoGlobalUv,
    Ablation::NoJacobian,
    Ablation::NoEmotion,
    Ablation::Mip2d,
    Ablation::Mip,
];

/// The variants a study runs when none are named: the paper's Table 2.
pub const PAPER: [Ablation; 5] =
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
            Ablation::Mip2d => "mip2d",
            Ablation::Mip => "mip",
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
            Ablation::Mip2d => "w/ antialiased 2D filter (mip2d)",
            Ablation::Mip => "w/ 2D and 3D filters (mip)",
        }
    }

    /// A variant by id; unknown ones are refused naming the allowed.
    pub fn parse(id: &str) -> crate::Result<Self> {
        ALL.into_iter().find(|a| a.id() == id).ok_or_else(|| {
            let ids: Vec<&str> = ALL.iter().map(|a| a.id()).collect();
            crate::Error::Input(format!("unknown variant {id:?} (one of {})", ids.join(", ")))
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
            Ablation::Mip2d => (
                std::mem::replace(&mut c.antialias, Antialias::Mip2d) != Antialias::Mip2d,
                "the method already uses the antialiased 2D filter",
            ),
            Ablation::Mip => (
                std::mem::replace(&mut c.antialias, Antialias::Mip) != Antialias::Mip,
                "the method already uses the 2D and 3D filters",
            ),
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
    /// Also evaluate `novel_view` at these multiples of the training size (empty: not).
    pub scales: Vec<f64>,
    /// `train --checkpoint-every`.
    pub checkpoint_every: u32,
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
    /// `novel_view` at each of [`AblateOptions::scales`], in its order (empty: not asked for).
    pub scales: Vec<ScaleCell>,
}

/// One variant at one scale.
#[derive(Debug, Clone, Serialize)]
pub struct ScaleCell {
    /// The multiple of the training size.
    pub scale: f64,
    /// Image `(width, height)`.
    pub image: (u32, u32),
    /// Views evaluated.
    pub views: usize,
    /// SSIM.
    pub ssim: MeanStd,
    /// PSNR (dB).
    pub psnr: MeanStd,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every id parses back; `mip2d` and `mip` are additions the paper's default table leaves
    /// out, and each refuses a method that already has its filter (it would train the method
    /// again).
    #[test]
    fn the_antialiasing_row_adds_the_filter_and_only_when_asked_for() {
        for a in ALL {
            assert_eq!(Ablation::parse(a.id()).unwrap(), a);
        }
        assert!(Ablation::parse("mip3").unwrap_err().to_string().contains("mip2d"));
        assert!(!PAPER.contains(&Ablation::Mip2d) && !PAPER.contains(&Ablation::Mip));
        assert!(PAPER.iter().all(|a| ALL.contains(a)));
        let method = TrainConfig::small();
        assert_eq!(Ablation::Mip.apply(&method).unwrap().antialias, Antialias::Mip);
        let with = Ablation::Mip2d.apply(&method).unwrap();
        assert_eq!(with.antialias, Antialias::Mip2d);
        assert_eq!(TrainConfig { antialias: Antialias::None, ..with.clone() }, method, "only the filter differs");
        assert!(Ablation::Mip2d.apply(&with).is_err());
    }
}
