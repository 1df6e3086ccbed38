//! `texavatars`: train and render TexAvatars head avatars on the engine.
//!
//! For now this crate holds the self-check (the README's main job until the trainer lands)
//! and the dataset tooling.

pub mod selfcheck;
