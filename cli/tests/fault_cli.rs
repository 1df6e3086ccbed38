//! The command line under injected GPU faults (`TEXAVATARS_FAULT`, `engine::fault`), validation
//! layer on (a validation message fails a test, leaked objects at device destruction included):
//! - `train` losing the device after periodic checkpoints exits 3 naming the GPU failure, its
//!   last checkpoint intact, and `--resume` reaches the uninterrupted run's final checkpoint
//!   byte for byte;
//! - `eval`, `render` and `export` hit by a lost device, an allocation failure or a timed-out
//!   fence exit 3 and leave no output file, partial or temporary;
//! - a `batch run` task losing its device is recorded `failed` with the GPU error, exits 3, and
//!   the next attempt resumes it and finishes;
//! - `view` losing its device mid-session (at the presenter's submission, at a render's wait)
//!   or timing out at the presenter's fence exits 3, its window gone, with no validation
//!   message under synchronization validation;
//! - a bad `TEXAVATARS_FAULT` or `TEXAVATARS_FENCE_TIMEOUT` is refused naming the variable, exit 1.
//!
//! The fault counts (the N of `submit=N`) were picked on this build's submission counts; if a
//! change moves them, the assertions on where the fault landed say so.

mod common;

use std::path::Path;
use std::process::Output;

use texavatars::checkpoint::Checkpoint;

use common::{cli, s, stderr};

/// [`common::texavatars`] with `TEXAVATARS_FAULT=fault`.
fn faulted(fault: &str, args: &[&str]) -> Output {
    let out = cli().env("TEXAVATARS_FAULT", fault).args(args).output().expect("running texavatars");
    assert!(!stderr(&out).contains("vulkan: ["), "validation message under {fault}: {}", stderr(&out));
    out
}

/// Exit 3 and stderr naming the GPU failure (`result`: words of the `vk::Result`'s or the
/// allocator's message).
fn assert_gpu_failure(out: &Output, fault: &str, result: &str) {
    let e = stderr(out);
    assert_eq!(out.status.code(), Some(3), "{fault}: {e}");
    assert!(e.contains("error (GPU)") && e.contains(result), "{fault}: want \"{result}\" in: {e}");
}

/// Files under `dir` a writer left behind: `data::fsio::write_atomic`'s `.NAME.tmp-PID-N`.
fn temporaries(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp-"))
        .collect()
}

fn train_args<'a>(run: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let data = s(common::tiny_dataset());
    let mut args = vec!["train", "--data", data, "--out", run];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--log-every", "1", "--eval-views", "1"]);
    args
}

const ITERATIONS: &str = "6";

#[test]
fn train_losing_the_device_keeps_its_checkpoint_and_resumes_byte_identically() {
    let dir = common::scratch("fault-train");
    let (straight, broken) = (dir.join("straight"), dir.join("broken"));
    let fresh = ["--preset", "small", "--iterations", ITERATIONS, "--checkpoint-every", "2"];
    let o = common::texavatars(&train_args(s(&straight), &fresh));
    assert!(o.status.success(), "{}", stderr(&o));

    let fault = "submit=92";
    let o = faulted(fault, &train_args(s(&broken), &fresh));
    assert_gpu_failure(&o, fault, "device has been lost");
    let ckpt = broken.join("checkpoint.bin");
    let kept = Checkpoint::read(&ckpt).unwrap_or_else(|e| panic!("the last checkpoint is damaged: {e}"));
    assert!(
        kept.iteration >= 2 && kept.iteration < 6,
        "{fault} landed at iteration {}: pick N so it falls after a periodic checkpoint",
        kept.iteration
    );
    assert!(temporaries(&broken).is_empty(), "{:?}", temporaries(&broken));
    assert!(!broken.join("summary.json").exists(), "a failed run is not summarized");

    let o = common::texavatars(&train_args(s(&broken), &["--resume", "--iterations", ITERATIONS]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("at iteration {}", kept.iteration)), "{}", stderr(&o));
    let (a, b) = (std::fs::read(straight.join("checkpoint.bin")).unwrap(), std::fs::read(&ckpt).unwrap());
    assert!(a == b, "the resumed run's final checkpoint differs from the uninterrupted run's");
    assert_eq!(common::logged(&broken), (1..=6).collect::<Vec<_>>(), "every iteration logged once");
}

/// `files` under `dir` (none if it is absent), sorted.
fn names(dir: &Path) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut names: Vec<_> =
        entries.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

#[test]
fn eval_render_and_export_fail_with_exit_3_and_write_no_file() {
    let (run, _) = common::exported("fault-outputs", "avatar.safetensors");
    let dir = run.parent().unwrap();
    let r = s(run);
    let before = names(run);
    let no_new_file_in_the_run = |what: &str| {
        assert_eq!(names(run), before, "{what} wrote into the run directory");
        assert!(temporaries(dir).is_empty(), "{what}: {:?}", temporaries(dir));
    };

    // eval: a lost device at a submission, an allocation failure; no eval_<split>.json.
    for (fault, says) in [("submit=3", "device has been lost"), ("alloc=30", "Out of memory")] {
        let o = faulted(fault, &["eval", "--run", r]);
        assert_gpu_failure(&o, fault, says);
        no_new_file_in_the_run(&format!("eval {fault}"));
    }

    // export of a frame's Gaussians: a lost device, a fence that never signals; no PLY.
    let ply = dir.join("frame1.ply");
    for (fault, says) in [("submit=2", "device has been lost"), ("timeout=3", "no signal within")] {
        let o = faulted(fault, &["export", "--run", r, "--frame", "1", "--out", s(&ply)]);
        assert_gpu_failure(&o, fault, says);
        assert!(!ply.exists(), "export {fault} wrote {}", ply.display());
        no_new_file_in_the_run(&format!("export {fault}"));
    }

    // render of two frames: a lost device at a wait before the first image is written, an
    // allocation failure while the renderer is built, and a lost device at the second image —
    // the first image stays, whole (each image is written atomically), the second is absent.
    let args = |out: &Path| {
        ["render", "--run", r, "--frames", "0,1", "--camera", "cam03", "--out", s(out)].map(String::from).to_vec()
    };
    for (fault, says, left) in [
        ("wait=3", "device has been lost", &[][..]),
        ("alloc=5", "Out of memory", &[][..]),
        ("wait=84", "device has been lost", &["t0000_cam03.png"][..]),
    ] {
        let out = dir.join(format!("renders-{fault}"));
        let args = args(&out);
        let o = faulted(fault, &args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_gpu_failure(&o, fault, says);
        assert_eq!(names(&out), left, "render {fault}: the images written (pick N so the fault lands as said)");
        for name in left {
            let png = image::open(out.join(name)).unwrap_or_else(|e| panic!("render {fault}: {name}: {e}"));
            assert_eq!((png.width(), png.height()), (40, 48), "render {fault}: {name}");
        }
        no_new_file_in_the_run(&format!("render {fault}"));
    }
}

#[test]
fn a_bad_fault_plan_or_fence_timeout_is_refused_by_name() {
    let o = faulted("explode=1", &["selfcheck"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("TEXAVATARS_FAULT") && e.contains("explode"), "{e}");
    let o = cli().env("TEXAVATARS_FENCE_TIMEOUT", "0").arg("selfcheck").output().unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("TEXAVATARS_FENCE_TIMEOUT") && e.contains("\"0\""), "{e}");
}

#[test]
fn a_batch_task_losing_its_device_is_failed_with_the_reason_and_a_rerun_resumes_it() {
    let scratch = common::scratch("fault-batch");
    let manifest = scratch.join("manifest.toml");
    let text = format!(
        "[defaults]\npreset = \"small\"\ncheckpoint_every = 2\nlog_every = 1\neval_views = 1\nlpips_views = 0\n\
         [[job]]\nname = \"job\"\ndata = \"{}\"\niterations = 6\neval = []\n",
        common::tiny_dataset().display()
    );
    std::fs::write(&manifest, text).unwrap();
    let dir = scratch.join("batch");
    let o = common::texavatars(&["batch", "plan", "--manifest", s(&manifest), "--out", s(&dir)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let batch = |fault: Option<&str>, args: &[&str]| {
        let mut c = cli();
        c.env_remove("SLURM_ARRAY_TASK_ID").arg("batch").args(args);
        if let Some(f) = fault {
            c.env("TEXAVATARS_FAULT", f);
        }
        let out = c.output().expect("running texavatars batch");
        assert!(!stderr(&out).contains("vulkan: ["), "validation message: {}", stderr(&out));
        out
    };
    let status = || {
        let o = batch(None, &["status", s(&dir), "--json"]);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice::<Vec<serde_json::Value>>(&o.stdout).unwrap().remove(0)
    };

    let fault = "submit=92";
    let o = batch(Some(fault), &["run", s(&dir), "--task", "0"]);
    assert_gpu_failure(&o, fault, "device has been lost");
    let row = status();
    assert_eq!(row["status"], "failed", "{row}");
    assert!(row["detail"].as_str().unwrap().contains("device has been lost"), "the reason is recorded: {row}");
    let run = dir.join("jobs/job/run");
    let kept = Checkpoint::read(&run.join("checkpoint.bin")).unwrap_or_else(|e| panic!("damaged checkpoint: {e}"));
    assert!((2..6).contains(&kept.iteration), "{fault} landed at iteration {}", kept.iteration);

    // The requeued task resumes at the checkpoint and finishes.
    let o = batch(None, &["run", s(&dir), "--task", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("at iteration {}", kept.iteration)), "{}", stderr(&o));
    let row = status();
    assert_eq!(row["status"], "finished", "{row}");
    assert_eq!(Checkpoint::read(&run.join("checkpoint.bin")).unwrap().iteration, 6);
    assert_eq!(common::logged(&run), (1..=6).collect::<Vec<_>>(), "every iteration logged once");
}

/// Top-level windows of the X server titled `title`.
fn windows_titled(display: &str, title: &str) -> usize {
    use x11rb::connection::Connection;
    use x11rb::protocol::xproto::{AtomEnum, ConnectionExt as _};
    let (conn, screen) = x11rb::connect(Some(display)).unwrap();
    let root = conn.setup().roots[screen].root;
    let children = conn.query_tree(root).unwrap().reply().unwrap().children;
    children
        .into_iter()
        .filter(|&w| {
            let name = conn.get_property(false, w, AtomEnum::WM_NAME, AtomEnum::ANY, 0, 64).unwrap().reply();
            name.is_ok_and(|r| r.value == title.as_bytes())
        })
        .count()
}

#[test]
fn the_viewer_losing_its_device_mid_session_exits_3_and_closes_its_window() {
    let (_, avatar) = common::exported("fault-view", "avatar.safetensors");
    let x = common::view::Xvfb::start();
    // From the 8th frame on, each frame submits the render (engine) then the presenter's copy,
    // and waits for each: these land on frames well after the window is shown.
    for (fault, call) in [
        ("submit=41", "vkQueueSubmit(presenter)"),
        ("wait=40", "vkWaitForFences(submission"),
        ("timeout=41", "vkWaitForFences(presenter): no signal within"),
    ] {
        let args = ["--avatar", s(avatar), "--drive", s(common::tiny_dataset()), "--frames", "1000", "--hide-ui"];
        let mut view = common::view::view_command(Some(&x.display), &args);
        let child = view.env("TEXAVATARS_FAULT", fault).spawn().expect("running texavatars view");
        // `finish` fails on a validation message (synchronization validation on) or a hang.
        let o = common::view::finish(child, std::time::Duration::from_secs(180));
        // The viewer's message is its own (`ViewError`), the exit code the command line's.
        assert_eq!(o.status.code(), Some(3), "{fault}: {}", stderr(&o));
        let (e, timeout) = (stderr(&o), fault.starts_with("timeout"));
        assert!(e.contains(call) && e.contains("device has been lost") != timeout, "{fault}: {e}");
        assert_eq!(windows_titled(&x.display, "texavatars view"), 0, "{fault}: the window is still there");
    }
}
