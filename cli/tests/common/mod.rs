//! Test helpers of the CLI suites: the trainer's shared ones (the tiny dataset, scratch
//! directories) and running this build's `texavatars` binary.
#![allow(dead_code)]

#[path = "../../../trainer/tests/common/mod.rs"]
mod shared;
pub use shared::*;
pub mod view;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// This build's `texavatars` binary on the test device (`TEXAVATARS_DEVICE`, default lavapipe)
/// with the validation layer on, for a test that spawns it itself.
pub fn cli() -> Command {
    let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let mut c = Command::new(env!("CARGO_BIN_EXE_texavatars"));
    c.env("TEXAVATARS_DEVICE", device).env("TEXAVATARS_VALIDATION", "1");
    c
}

/// Runs [`cli`] with `args` to its end; a validation message fails the test.
pub fn texavatars(args: &[&str]) -> Output {
    let out = cli().args(args).output().expect("running texavatars");
    assert!(!stderr(&out).contains("vulkan: ["), "validation message: {}", stderr(&out));
    out
}

/// A command's stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The arguments of a `texavatars train` of `data` into `out` with the small preset, then `extra`.
pub fn train_args<'a>(data: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["train", "--data", data, "--out", out, "--preset", "small"];
    args.extend_from_slice(extra);
    args
}

/// Trains the tiny dataset for 3 iterations of the small preset into run directory `run`.
pub fn train_tiny(run: &Path) {
    let o = texavatars(&train_args(s(tiny_dataset()), s(run), &["--iterations", "3", "--eval-views", "1"]));
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A path as an argument of [`texavatars`].
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// [`train_tiny`] into `run`, then its avatar exported to `file`: the export's stderr.
pub fn train_and_export(run: &Path, file: &Path) -> String {
    train_tiny(run);
    let o = texavatars(&["export", "--run", s(run), "--avatar", s(file)]);
    assert!(o.status.success(), "{}", stderr(&o));
    stderr(&o)
}

/// [`train_and_export`] once per test binary, into `name`'s scratch directory: `(its run
/// directory, the avatar file at `avatar` under it)`.
pub fn exported(name: &str, avatar: &str) -> (&'static Path, &'static Path) {
    static EXPORTED: std::sync::OnceLock<(PathBuf, PathBuf)> = std::sync::OnceLock::new();
    let (run, file) = EXPORTED.get_or_init(|| {
        let dir = scratch(name);
        let (run, file) = (dir.join("run"), dir.join(avatar));
        let said = train_and_export(&run, &file);
        assert!(said.contains("wrote the avatar of iteration 3"), "{said}");
        (run, file)
    });
    (run, file)
}

/// The iterations `RUN/loss.csv` logs, in order.
pub fn logged(run: &Path) -> Vec<u32> {
    std::fs::read_to_string(run.join("loss.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}
