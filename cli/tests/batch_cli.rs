//! `texavatars batch` without Slurm (validation layer on): `plan` refuses bad manifests before
//! writing anything; a task stopped by SIGTERM checkpoints and exits 130, the next attempt resumes
//! it and finishes, a finished task exits at once; `status` and `collect` read the run
//! directories, and a damaged one is one failed job. `scripts/test_slurm.sh` runs the same on a
//! real one-node Slurm cluster.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::stderr;

fn cli() -> Command {
    let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let mut c = Command::new(env!("CARGO_BIN_EXE_texavatars"));
    c.env("TEXAVATARS_DEVICE", device).env("TEXAVATARS_VALIDATION", "1").env_remove("SLURM_ARRAY_TASK_ID");
    c
}

fn run(c: &mut Command) -> Output {
    let out = c.output().expect("running texavatars");
    assert!(!stderr(&out).contains("vulkan: ["), "validation message: {}", stderr(&out));
    out
}

fn batch(args: &[&str]) -> Output {
    run(cli().arg("batch").args(args))
}

fn plan(manifest: &Path, out: &Path) -> Output {
    batch(&["plan", "--manifest", manifest.to_str().unwrap(), "--out", out.to_str().unwrap()])
}

fn write_manifest(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("manifest.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn refused(dir: &Path, text: &str, words: &[&str]) {
    let out = dir.join("refused-batch");
    let o = plan(&write_manifest(dir, text), &out);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(words.iter().all(|w| e.contains(w)), "{words:?} not all in: {e}");
    assert!(!out.exists(), "a refused plan writes nothing");
    let strays: Vec<_> = std::fs::read_dir(dir).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).collect();
    assert!(strays.iter().all(|n| !n.to_string_lossy().contains("planning")), "{strays:?}");
}

#[test]
fn plan_refuses_bad_manifests_before_writing_anything() {
    let dir = common::scratch("batch-refused");
    let data = common::tiny_dataset().display().to_string();
    let job = |extra: &str| {
        format!("[defaults]\npreset = \"small\"\nlpips_views = 0\n[[job]]\nname = \"a\"\ndata = \"{data}\"\n{extra}")
    };
    refused(&dir, &job("config = { gg = 3 }"), &["job \"a\"", "unknown field `gg`"]);
    refused(&dir, &job("[[job]]\nname = \"a\"\ndata = \"elsewhere\""), &["job \"a\"", "twice"]);
    let missing = dir.join("no-such-dataset");
    refused(
        &dir,
        &format!("[[job]]\nname = \"m\"\ndata = \"{}\"\nlpips_views = 0", missing.display()),
        &["job \"m\"", "no-such-dataset"],
    );
    let damaged = dir.join("damaged");
    common::copy_dir(common::tiny_dataset(), &damaged);
    std::fs::write(damaged.join("dataset.json"), "{ not json").unwrap();
    refused(
        &dir,
        &format!("[[job]]\nname = \"d\"\ndata = \"{}\"\nlpips_views = 0", damaged.display()),
        &["job \"d\"", "dataset.json"],
    );
    refused(&dir, &job("eval = [\"test\"]"), &["unknown split \"test\""]);
    refused(&dir, &format!("[slurm]\nmem = \"lots\"\n{}", job("")), &["[slurm]", "mem"]);
    refused(&dir, &format!("[slurm]\ngpu = 1\n{}", job("")), &["unknown field `gpu`"]);

    // The perceptual weights, looked for where the engine will look.
    let o = run(cli()
        .env("TEXAVATARS_VGG16", dir.join("none.safetensors"))
        .args(["batch", "plan", "--manifest"])
        .arg(write_manifest(&dir, &format!("[[job]]\nname = \"v\"\ndata = \"{data}\"\npreset = \"small\"")))
        .arg("--out")
        .arg(dir.join("vgg-batch")));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("VGG16") && stderr(&o).contains("lpips_views = 0"), "{}", stderr(&o));

    let busy = dir.join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("keep.txt"), "mine").unwrap();
    let o = plan(&write_manifest(&dir, &job("")), &busy);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(busy.join("keep.txt")).unwrap(), "mine");
}

fn wait_for(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn state(dir: &Path, job: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("jobs").join(job).join("state.json")).unwrap()).unwrap()
}

fn status_json(dir: &Path) -> Vec<serde_json::Value> {
    let o = batch(&["status", dir.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice::<Vec<serde_json::Value>>(&o.stdout).unwrap()
}

fn states(dir: &Path) -> Vec<String> {
    status_json(dir).iter().map(|r| r["status"].as_str().unwrap().to_string()).collect()
}

#[test]
fn tasks_stop_on_sigterm_resume_finish_once_and_are_collected() {
    let scratch = common::scratch("batch-run");
    let gone = scratch.join("gone-dataset");
    common::copy_dir(common::tiny_dataset(), &gone);
    let manifest = write_manifest(
        &scratch,
        &format!(
            r#"
            name = "tiny"
            [slurm]
            gpus = 0
            [defaults]
            preset = "small"
            checkpoint_every = 5
            log_every = 1
            eval_views = 1
            lpips_views = 0
            [[job]]
            name = "long"
            data = "{data}"
            iterations = 30
            [[job]]
            name = "short"
            data = "{data}"
            iterations = 3
            eval = ["novel_expression"]
            [[job]]
            name = "orphan"
            data = "{gone}"
            iterations = 3
            "#,
            data = common::tiny_dataset().display(),
            gone = gone.display()
        ),
    );
    let dir = scratch.join("batch");
    let o = plan(&manifest, &dir);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["batch.json", "manifest.toml", "submit.sbatch", "logs", "jobs/long/job.json", "jobs/short/job.json"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let script = std::fs::read_to_string(dir.join("submit.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-2\n") && !script.contains("--gres"), "{script}");
    assert!(script.contains(&format!("batch run '{}'", dir.display())), "{script}");
    assert_eq!(states(&dir), ["pending", "pending", "pending"]);
    let d = dir.to_str().unwrap();

    // SIGTERM once training has checkpointed: the submission ends, a checkpoint, exit 130.
    let long = dir.join("jobs/long/run");
    let mut child = cli().args(["batch", "run", d, "--task", "0"]).stderr(Stdio::piped()).spawn().unwrap();
    wait_for("the first checkpoint", Duration::from_secs(120), || long.join("checkpoint.bin").exists());
    assert_eq!(states(&dir)[0], "running");
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    wait_for("exit after SIGTERM", Duration::from_secs(60), || child.try_wait().unwrap().is_some());
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", stderr(&out));
    let stopped = state(&dir, "long");
    assert_eq!(stopped["state"], "stopped", "{stopped}");
    let at = stopped["iteration"].as_u64().unwrap() as u32;
    assert!((5..30).contains(&at), "stopped at {at}");
    let checkpoint = texavatars::checkpoint::Checkpoint::read(&long.join("checkpoint.bin")).unwrap();
    assert_eq!(checkpoint.iteration, u64::from(at), "the stop's own checkpoint");
    assert_eq!(common::logged(&long), (1..=at).collect::<Vec<_>>());
    assert_eq!(status_json(&dir)[0]["iteration"], at);

    // The next attempt resumes from it and finishes; the one after that does nothing.
    let o = batch(&["run", d, "--task", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("resuming {} at iteration {at}", long.join("checkpoint.bin").display())));
    assert_eq!(common::logged(&long), (1..=30).collect::<Vec<_>>(), "every iteration once");
    assert_eq!(state(&dir, "long")["attempt"], 2);
    for f in ["summary.json", "eval_novel_view.json", "eval_novel_expression.json"] {
        assert!(long.join(f).is_file(), "{f}");
    }
    // Stopped and resumed is trained straight through, byte for byte.
    let job: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("jobs/long/job.json")).unwrap()).unwrap();
    let straight = scratch.join("straight");
    let o = common::texavatars(&common::train_args(
        job["data"].as_str().unwrap(),
        straight.to_str().unwrap(),
        &["--iterations", "30", "--eval-views", "1"],
    ));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::read(straight.join("checkpoint.bin")).unwrap() == std::fs::read(long.join("checkpoint.bin")).unwrap(),
        "the resumed job's checkpoint differs from a straight run's"
    );
    let summary_before = std::fs::read(long.join("summary.json")).unwrap();
    let state_before = std::fs::read(dir.join("jobs/long/state.json")).unwrap();
    let t0 = Instant::now();
    let o = batch(&["run", d, "--task", "0"]);
    assert!(o.status.success() && stderr(&o).contains("long: already finished"), "{}", stderr(&o));
    assert!(t0.elapsed() < Duration::from_secs(10), "a finished task exits at once");
    assert_eq!(std::fs::read(long.join("summary.json")).unwrap(), summary_before);
    assert_eq!(std::fs::read(dir.join("jobs/long/state.json")).unwrap(), state_before);

    // A job whose lock another task holds is not run twice.
    let lock = std::fs::File::create(dir.join("jobs/short/lock")).unwrap();
    assert!(fs4::fs_std::FileExt::try_lock_exclusive(&lock).unwrap());
    let o = batch(&["run", d, "--task", "1"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("being run by another task"), "{}", stderr(&o));
    assert!(!dir.join("jobs/short/state.json").exists() && !dir.join("jobs/short/run").exists());
    drop(lock);

    // A task killed outright (SIGKILL) leaves `running` in its state, but not its lock: failed.
    let mut child =
        cli().env("SLURM_ARRAY_TASK_ID", "1").args(["batch", "run", d]).stderr(Stdio::null()).spawn().unwrap();
    let short_state = dir.join("jobs/short/state.json");
    wait_for("task 1 starting", Duration::from_secs(60), || short_state.exists());
    assert!(Command::new("kill").args(["-KILL", &child.id().to_string()]).status().unwrap().success());
    child.wait().unwrap();
    assert_eq!(state(&dir, "short")["state"], "running");
    let row = &status_json(&dir)[1];
    assert_eq!(row["status"], "failed", "{row}");
    assert!(row["detail"].as_str().unwrap().contains("gone without a word"), "{row}");

    // The array index from Slurm's environment; the killed task's job runs again.
    let o = run(cli().env("SLURM_ARRAY_TASK_ID", "1").args(["batch", "run", d]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(state(&dir, "short")["attempt"], 2);
    assert!(dir.join("jobs/short/run/eval_novel_expression.json").is_file());
    assert!(!dir.join("jobs/short/run/eval_novel_view.json").exists(), "only the splits asked for");

    // A dataset gone since planning: the task fails, the state says why.
    std::fs::remove_dir_all(&gone).unwrap();
    let o = batch(&["run", d, "--task", "2"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let rows = status_json(&dir);
    assert_eq!(
        rows.iter().map(|r| r["status"].as_str().unwrap()).collect::<Vec<_>>(),
        ["finished", "finished", "failed"]
    );
    assert!(rows[2]["detail"].as_str().unwrap().contains("gone-dataset"), "{}", rows[2]);
    let table = String::from_utf8(batch(&["status", d]).stdout).unwrap();
    assert!(table.contains("3 jobs: 2 finished, 0 running, 0 stopped, 0 pending, 1 failed"), "{table}");

    for (task, words) in [("3", "the batch has 3 jobs"), ("x", "invalid value")] {
        let o = batch(&["run", d, "--task", task]);
        assert_ne!(o.status.code(), Some(0));
        assert!(stderr(&o).contains(words), "{}", stderr(&o));
    }
    let o = batch(&["run", d]);
    assert!(stderr(&o).contains("SLURM_ARRAY_TASK_ID") && stderr(&o).contains("--task"), "{}", stderr(&o));

    // One table of the finished jobs' evaluations; the failed one listed under it.
    let o = batch(&["collect", d]);
    assert!(o.status.success(), "{}", stderr(&o));
    let markdown = String::from_utf8(o.stdout).unwrap();
    assert_eq!(std::fs::read_to_string(dir.join("results.md")).unwrap(), markdown);
    assert!(markdown.contains("| long | 30 |") && markdown.contains("| short | 3 |"), "{markdown}");
    assert!(markdown.contains("novel_view PSNR") && markdown.contains("- orphan: failed"), "{markdown}");
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    let finished = results["finished"].as_array().unwrap();
    assert_eq!(finished.len(), 2);
    let psnr = finished[0]["splits"][0]["psnr"]["mean"].as_f64().unwrap();
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(long.join("eval_novel_view.json")).unwrap()).unwrap();
    assert_eq!(psnr, eval["psnr"]["mean"].as_f64().unwrap(), "collected from the job's own evaluation");

    // A damaged job directory is that job's failure; the others still read.
    std::fs::write(dir.join("jobs/short/state.json"), "{ damaged").unwrap();
    std::fs::remove_file(dir.join("jobs/orphan/job.json")).unwrap();
    let rows = status_json(&dir);
    assert_eq!(
        rows.iter().map(|r| r["status"].as_str().unwrap()).collect::<Vec<_>>(),
        ["finished", "failed", "failed"]
    );
    assert!(rows[1]["detail"].as_str().unwrap().contains("state.json"), "{}", rows[1]);
    assert!(rows[2]["detail"].as_str().unwrap().contains("job.json"), "{}", rows[2]);
    let o = batch(&["status", dir.join("jobs").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("batch.json"), "{}", stderr(&o));
}
