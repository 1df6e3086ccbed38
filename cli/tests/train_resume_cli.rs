//! Checkpoints through the command line (validation layer on): `train --checkpoint-every`
//! writes `checkpoint.bin` and keeps `checkpoint.bin.prev`; `--resume` continues to the new
//! `--iterations` and appends to `loss.csv`; a corrupt newest checkpoint is refused by name and
//! the previous one used (said on stderr, the refused file set aside); both corrupt: refused,
//! exit 1; Ctrl-C (SIGINT) checkpoints and exits with 130.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};

use texavatars::checkpoint::Checkpoint;

use common::{cli, texavatars};

fn iteration(path: &Path) -> u64 {
    Checkpoint::read(path).unwrap_or_else(|e| panic!("{e}")).iteration
}

fn flip_byte(path: &Path, at: usize) {
    let mut b = std::fs::read(path).unwrap();
    b[at] ^= 0x40;
    std::fs::write(path, b).unwrap();
}

#[test]
fn checkpoint_resume_and_fallback_through_the_cli() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let run = common::scratch("resume-cli").join("run");
    let r = run.to_str().unwrap();
    let ckpt = run.join("checkpoint.bin");
    let prev = run.join("checkpoint.bin.prev");

    let out = texavatars(&common::train_args(
        &data,
        r,
        &["--iterations", "4", "--checkpoint-every", "2", "--log-every", "1", "--eval-views", "1"],
    ));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!((iteration(&ckpt), iteration(&prev)), (4, 2), "the end's checkpoint and the one before");
    assert_eq!(common::logged(&run), [1, 2, 3, 4]);

    let help = String::from_utf8_lossy(&texavatars(&["train", "--help"]).stdout).to_string();
    assert!(
        ["--checkpoint-every", "checkpoint.bin.prev", "--resume", "appending to"].iter().all(|w| help.contains(w)),
        "{help}"
    );
    let out = texavatars(&["train", "--data", &data, "--out", r, "--resume", "--preset", "small"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("drop --preset"), "{}", String::from_utf8_lossy(&out.stderr));

    // A resumed run to `iterations`, logging every iteration.
    let resume = |iterations: &str| {
        let args = ["train", "--data", &data, "--out", r, "--resume", "--iterations", iterations, "--log-every", "1"];
        texavatars(&[&args[..], &["--eval-views", "1"]].concat())
    };
    let out = resume("6");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("at iteration 4"), "{stderr}");
    assert_eq!(iteration(&ckpt), 6);
    assert_eq!(common::logged(&run), [1, 2, 3, 4, 5, 6], "loss.csv continues");

    // A damaged newest checkpoint: refused by name, the previous one (iteration 4) used.
    flip_byte(&ckpt, 40);
    let out = resume("7");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("{}: corrupt checkpoint", ckpt.display()))
            && stderr.contains("resuming from the previous checkpoint")
            && stderr.contains("at iteration 4"),
        "{stderr}"
    );
    assert_eq!((iteration(&ckpt), iteration(&prev)), (7, 4), "the good previous checkpoint survives the rotation");
    assert!(run.join("checkpoint.bin.refused").is_file());
    assert_eq!(
        common::logged(&run),
        [1, 2, 3, 4, 5, 6, 7],
        "rows after the checkpoint used are run again, not duplicated"
    );

    // Evaluating a run whose newest checkpoint is damaged uses the one before, and says so
    // (through the library's progress note, which the command line prints).
    flip_byte(&ckpt, 40);
    let out = texavatars(&["eval", "--run", r, "--max-views", "1", "--lpips-views", "0"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: ") && stderr.contains(&format!("{}: corrupt checkpoint", ckpt.display())),
        "{stderr}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("eval_novel_view.json")).unwrap()).unwrap();
    assert_eq!(report["iteration"], 4, "the previous checkpoint's iteration");

    // Both damaged (a truncation and a flipped byte): refused, nothing resumed.
    let bytes = std::fs::read(&ckpt).unwrap();
    std::fs::write(&ckpt, &bytes[..bytes.len() / 2]).unwrap();
    flip_byte(&prev, 100);
    let out = texavatars(&["train", "--data", &data, "--out", r, "--resume", "--iterations", "9", "--eval-views", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("{}: truncated", ckpt.display()))
            && stderr.contains(&format!("{}: corrupt", prev.display())),
        "{stderr}"
    );
}

#[test]
fn ctrl_c_writes_a_checkpoint_and_exits_130() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let run = common::scratch("ctrl-c").join("run");
    let mut child = cli()
        .args(common::train_args(
            &data,
            run.to_str().unwrap(),
            &["--iterations", "100000", "--checkpoint-every", "0", "--eval-views", "1"],
        ))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // config.json is written once the trainer is built (the handler is installed before).
    let t0 = std::time::Instant::now();
    while !run.join("config.json").exists() {
        assert!(t0.elapsed().as_secs() < 60, "training did not start");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let kill = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    // A watchdog instead of a blocking wait: a handler that failed would run 100,000 iterations.
    let t1 = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t1.elapsed().as_secs() > 60 {
            child.kill().unwrap();
            panic!("no exit within 60 s of SIGINT");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(!stderr.contains("vulkan: ["), "validation message: {stderr}");
    let done = iteration(&run.join("checkpoint.bin"));
    assert!(done > 0 && done < 100_000, "checkpoint at iteration {done}");
    assert!(stderr.contains(&format!("stopped after iteration {done}")), "{stderr}");
    assert!(!run.join("summary.json").exists(), "an interrupted run is not summarized");
}
