//! The Slurm array script of a planned batch (`DIR/submit.sbatch`).
//!
//! One array task per job, in `batch.json`'s order; each runs `texavatars batch run DIR`, which
//! takes its job from `SLURM_ARRAY_TASK_ID`. The script `exec`s the binary, so the batch step's
//! process is ours: `--signal=B:TERM@S` (S seconds before the time limit) and
//! `scancel --signal=TERM --full` reach it, and it stops with a checkpoint. `--requeue` lets
//! Slurm (preemption with `PreemptMode=REQUEUE`, a node failure) or `scontrol requeue` run the
//! task again, which resumes from that checkpoint; `--open-mode=append` keeps one log per task
//! across its attempts.

use std::path::Path;

use super::manifest::SlurmSpec;

/// The script's text. `dir` and `binary` are absolute and hold no whitespace, quotes or `%`
/// (checked by the planner).
pub fn script(name: &str, jobs: usize, slurm: &SlurmSpec, dir: &Path, binary: &Path) -> String {
    let mut lines = vec![
        "#!/bin/bash".to_string(),
        format!("# Written by `texavatars batch plan` for {jobs} job(s) in {}.", dir.display()),
        "# Submit with `sbatch` on this file; `texavatars batch status` shows how the jobs stand.".to_string(),
        format!("#SBATCH --job-name={name}"),
    ];
    let throttle = slurm.max_parallel.map_or(String::new(), |n| format!("%{n}"));
    lines.push(format!("#SBATCH --array=0-{}{throttle}", jobs.saturating_sub(1)));
    if slurm.gpus > 0 {
        lines.push(format!("#SBATCH --gres=gpu:{}", slurm.gpus));
    }
    if let Some(c) = slurm.cpus {
        lines.push(format!("#SBATCH --cpus-per-task={c}"));
    }
    if let Some(m) = &slurm.mem {
        lines.push(format!("#SBATCH --mem={m}"));
    }
    if let Some(t) = &slurm.time {
        lines.push(format!("#SBATCH --time={t}"));
    }
    if let Some(p) = &slurm.partition {
        lines.push(format!("#SBATCH --partition={p}"));
    }
    lines.push(format!("#SBATCH --signal=B:TERM@{}", slurm.signal_seconds));
    lines.push("#SBATCH --requeue".into());
    lines.push("#SBATCH --open-mode=append".into());
    lines.push(format!("#SBATCH --output={}/logs/%x_%A_%a.log", dir.display()));
    lines.extend(slurm.extra.iter().map(|e| format!("#SBATCH {e}")));
    lines.push(String::new());
    lines.push(
        "echo \"== $(date -Is) task $SLURM_ARRAY_TASK_ID (job $SLURM_JOB_ID, restart ${SLURM_RESTART_COUNT:-0}) on $(hostname)\""
            .into(),
    );
    lines.push(format!("exec '{}' batch run '{}'", binary.display(), dir.display()));
    lines.join("\n") + "\n"
}

/// Whether `path` can go into the script as is (see [`script`]).
pub fn plain_path(path: &Path) -> bool {
    path.to_str().is_some_and(|s| !s.chars().any(|c| c.is_whitespace() || "'\"%\\$`".contains(c)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_asks_for_what_the_manifest_says() {
        let slurm = SlurmSpec {
            gpus: 2,
            cpus: Some(8),
            mem: Some("64G".into()),
            time: Some("1-00:00:00".into()),
            partition: Some("gpu".into()),
            max_parallel: Some(4),
            signal_seconds: 300,
            extra: vec!["--account=lab".into()],
        };
        let s = script("subjects", 12, &slurm, Path::new("/b/dir"), Path::new("/opt/texavatars"));
        for line in [
            "#SBATCH --job-name=subjects",
            "#SBATCH --array=0-11%4",
            "#SBATCH --gres=gpu:2",
            "#SBATCH --cpus-per-task=8",
            "#SBATCH --mem=64G",
            "#SBATCH --time=1-00:00:00",
            "#SBATCH --partition=gpu",
            "#SBATCH --signal=B:TERM@300",
            "#SBATCH --requeue",
            "#SBATCH --open-mode=append",
            "#SBATCH --output=/b/dir/logs/%x_%A_%a.log",
            "#SBATCH --account=lab",
            "exec '/opt/texavatars' batch run '/b/dir'",
        ] {
            assert!(s.lines().any(|l| l == line), "{line:?} missing from\n{s}");
        }
        let none = script("x", 1, &SlurmSpec { gpus: 0, ..Default::default() }, Path::new("/d"), Path::new("/t"));
        assert!(none.contains("--array=0-0\n") && !none.contains("--gres") && !none.contains("--mem"), "{none}");
        assert!(
            plain_path(Path::new("/a/b-c_d.e")) && !plain_path(Path::new("/a b")) && !plain_path(Path::new("/a%b"))
        );
    }
}
