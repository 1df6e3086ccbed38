//! What the trainer's benches share: their synthetic datasets and environment knobs.

use std::path::{Path, PathBuf};

use texavatars::synth::{generate, SynthConfig};

/// An environment variable as a number, or `default`.
pub fn env_u32(name: &str, default: u32) -> u32 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// The built-in synthetic head at `size` with `train_frames` training frames (and 2 held-out
/// ones), generated once under `scratch`.
pub fn dataset(size: (u32, u32), train_frames: usize, scratch: &Path) -> PathBuf {
    let dir = scratch.join(format!("head-{}x{}-{train_frames}", size.0, size.1));
    if !dir.join("dataset.json").exists() {
        let cfg = SynthConfig { width: size.0, height: size.1, train_frames, free_frames: 2, ..SynthConfig::default() };
        generate(&cfg, &dir).unwrap_or_else(|e| panic!("generating the {}x{} dataset: {e}", size.0, size.1));
    }
    dir
}
