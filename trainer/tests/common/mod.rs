//! Shared test helpers: a tiny generated dataset and scratch directories.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use texavatars::synth::SynthConfig;

/// Small enough to generate in about a second, non-square to catch width/height swaps.
pub fn tiny_config() -> SynthConfig {
    SynthConfig {
        width: 40,
        height: 48,
        train_frames: 3,
        free_frames: 2,
        seed: 7,
        ssaa: 2,
        texture_size: 128,
        columns: 48,
        rows: 40,
        threads: 0,
    }
}

pub fn scratch(name: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("texavatars-test-{}-{name}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The tiny dataset, generated once per test binary.
pub fn tiny_dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("tiny");
        texavatars::synth::generate(&tiny_config(), &dir).expect("generate tiny dataset");
        dir
    })
}

pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}

/// All files under `dir`, relative, sorted.
pub fn files(dir: &Path) -> Vec<PathBuf> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_dir() {
                walk(base, &e.path(), out);
            } else {
                out.push(e.path().strip_prefix(base).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// Runs this build's `texavatars` binary on the test device (`TEXAVATARS_DEVICE`, default
/// lavapipe) with the validation layer on; a validation message fails the test.
pub fn texavatars(args: &[&str]) -> Output {
    let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let out = Command::new(env!("CARGO_BIN_EXE_texavatars"))
        .args(args)
        .env("TEXAVATARS_DEVICE", device)
        .env("TEXAVATARS_VALIDATION", "1")
        .output()
        .expect("running texavatars");
    assert!(!stderr(&out).contains("vulkan: ["), "validation message: {}", stderr(&out));
    out
}

/// A command's stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Trains the tiny dataset for 3 iterations of the small preset into run directory `run`.
pub fn train_tiny(run: &Path) {
    let (data, out) = (tiny_dataset().to_str().unwrap(), run.to_str().unwrap());
    let args = ["train", "--data", data, "--out", out, "--preset", "small", "--iterations", "3", "--eval-views", "1"];
    let o = texavatars(&args);
    assert!(o.status.success(), "{}", stderr(&o));
}
