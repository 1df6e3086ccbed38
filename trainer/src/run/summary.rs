//! `summary.json`: the outcome of a finished run.

use serde::{Deserialize, Serialize};

#[cfg(doc)]
use crate::model::config::TrainConfig;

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
