//! The TexAvatars model (DESIGN §5, §7) as the trainer holds it: the configuration
//! ([`config`], JSON, presets `paper` and `small`), the per-template texel tables
//! ([`template`]), cameras, images and Plücker maps at training resolution ([`views`]), the
//! per-run GPU-resident data ([`resident`]; its training targets resident or streamed,
//! [`targets`]) and the trainable state ([`params`]).
//!
//! Everything here is allocated and uploaded once per run; [`crate::train`] records the
//! iterations over it.

pub mod config;
pub mod params;
pub mod resident;
pub mod targets;
pub use avatar::template;
pub mod views;

pub use config::TrainConfig;
