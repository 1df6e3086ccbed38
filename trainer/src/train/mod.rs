//! Training (DESIGN §5): [`pipeline`] records one fused iteration — decoders, lift, sample,
//! splat, loss, every adjoint, Adam — into one command buffer; [`trainer`] runs iterations
//! with one host wait each (the `texavatars train` loop around them — run directory, progress,
//! Ctrl-C — is the CLI's, `texavatars-cli`); [`plot`] draws the loss curve; [`eval`] and [`render`] are
//! `texavatars eval` and `texavatars render` on a trained run; [`profile`] reports where the
//! GPU time of training iterations goes (`texavatars profile`, `train --profile-every`).

pub mod eval;
pub mod eval_scales;
pub mod health;
pub mod pipeline;
pub mod plot;
pub mod profile;
pub mod render;
pub mod snapshot;
pub mod trainer;

pub use trainer::{StepStats, Trainer};
