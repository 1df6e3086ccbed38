//! Bit-reproducible training through the command line (validation layer on): two `train` runs
//! with the same data, preset and seed write byte-identical checkpoints, at the end and on the
//! way; and `--resume` from the midway checkpoint ends with the same bytes as the straight run.
//! Nothing that training keeps is summed with float atomics (DESIGN §3), so any difference here
//! is a nondeterministic kernel.

mod common;

use std::path::Path;
use std::process::Output;

/// [`common::texavatars`] (a validation message fails), which must succeed.
fn texavatars(args: &[&str]) -> Output {
    let out = common::texavatars(args);
    assert!(out.status.success(), "texavatars {args:?} failed: {}", common::stderr(&out));
    out
}

fn train(data: &str, out: &Path, extra: &[&str]) {
    let out = out.to_str().unwrap();
    let mut args = vec!["train", "--data", data, "--out", out, "--iterations", "6", "--eval-views", "1"];
    args.extend_from_slice(extra);
    texavatars(&args);
}

fn bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn same_seed_same_bytes_and_resume_equals_the_straight_run() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let root = common::scratch("reproducible");
    let (a, b, c) = (root.join("a"), root.join("b"), root.join("c"));
    let fresh = ["--preset", "small", "--checkpoint-every", "3"];
    train(&data, &a, &fresh);
    train(&data, &b, &fresh);
    let (end, mid) = ("checkpoint.bin", "checkpoint.bin.prev");
    assert!(bytes(&a.join(mid)) != bytes(&a.join(end)), "training between iterations 3 and 6 changed nothing");
    assert!(bytes(&a.join(mid)) == bytes(&b.join(mid)), "two runs differ at iteration 3");
    assert!(bytes(&a.join(end)) == bytes(&b.join(end)), "two runs differ at iteration 6");

    // The run as it was at iteration 3, continued to 6.
    common::copy_dir(&a, &c);
    std::fs::copy(a.join(mid), c.join(end)).unwrap();
    std::fs::remove_file(c.join(mid)).unwrap();
    train(&data, &c, &["--resume", "--checkpoint-every", "3"]);
    assert!(bytes(&c.join(end)) == bytes(&a.join(end)), "resumed from iteration 3, the run ends elsewhere");
}
