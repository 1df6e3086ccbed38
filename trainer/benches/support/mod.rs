//! What the trainer's benches share: their synthetic datasets, environment knobs and where
//! their reports go.

use std::path::{Path, PathBuf};

use serde_json::Value;
use texavatars::synth::{generate, SynthConfig};

/// Writes `report` to `target/bench/{bench}.json` (or `$BENCH_OUT_DIR/{bench}.json`), atomically,
/// and says where.
pub fn write_report(bench: &str, report: &Value) {
    let dir = std::env::var_os("BENCH_OUT_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/bench"));
    let path = dir.join(format!("{bench}.json"));
    texavatars::write_atomic(&path, serde_json::to_string_pretty(report).expect("JSON").as_bytes())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    println!("report: {}", path.display());
}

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
