//! Each job's state, written by its task (`DIR/jobs/NAME/state.json`) and read back by
//! `batch status` together with the run directory.
//!
//! States: `pending` (no task has started it), `running` (with the iteration of its last
//! checkpoint), `stopped` (a signal stopped it with a checkpoint; a requeued or rerun task
//! resumes it), `finished` (trained and evaluated), `failed` (the error's last line).
//!
//! A running task holds an exclusive `flock` on `DIR/jobs/NAME/lock`, which the kernel releases
//! when the process ends however it ends: a job recorded as running whose lock is free had its
//! task vanish (SIGKILL, out of memory, a lost node) and shows as failed, from any host that
//! mounts the batch (NFS serves `flock` as a POSIX lock); where the filesystem cannot lock, it
//! shows as running. The same lock keeps a second task off a job that one is running. A damaged
//! `job.json`, `state.json` or `summary.json` is that job's failure, named, and never stops the
//! others from being read.

use std::path::Path;

use fs4::fs_std::FileExt;
use serde::{Deserialize, Serialize};

use super::plan::{read_job, BatchFile};
use super::{batch_error, job_dir, run_dir, write, Result, STATE_FILE};

/// What the task last wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case", deny_unknown_fields)]
pub enum TaskState {
    /// A task is training or evaluating the job.
    Running,
    /// Stopped by a signal after `iteration` iterations, with a checkpoint.
    Stopped {
        /// Iterations done (the checkpoint's).
        iteration: u32,
    },
    /// Trained and evaluated.
    Finished,
    /// The task failed with this error.
    Failed {
        /// The error.
        error: String,
    },
}

/// `state.json`: the state and which attempt of which task wrote it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateFile {
    /// The state.
    #[serde(flatten)]
    pub state: TaskState,
    /// Tasks that have started the job (1 for the first).
    pub attempt: u32,
    /// The host and process of the task.
    pub host: String,
    /// See `host`.
    pub pid: u32,
    /// `SLURM_ARRAY_JOB_ID_SLURM_ARRAY_TASK_ID` (or `SLURM_JOB_ID`) when run by Slurm.
    pub slurm_job: Option<String>,
    /// Seconds since the Unix epoch when written.
    pub updated: u64,
}

impl StateFile {
    /// Reads the job's `state.json`; `Ok(None)` when no task has written one.
    pub fn read(dir: &Path, name: &str) -> Result<Option<Self>> {
        let path = job_dir(dir, name).join(STATE_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text).map(Some).map_err(|e| batch_error(&path, e)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(batch_error(&path, e)),
        }
    }

    /// Writes it (atomically).
    pub fn write(&self, dir: &Path, name: &str) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a state always serializes") + "\n";
        write(&job_dir(dir, name).join(STATE_FILE), text.as_bytes())
    }
}

/// This machine's host name.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

/// `DIR/jobs/NAME/lock`.
pub const LOCK_FILE: &str = "lock";

/// The running task's hold on its job (module docs); released when dropped or the process ends.
#[derive(Debug)]
pub struct JobLock {
    _file: std::fs::File,
}

impl JobLock {
    /// Takes the job's lock; `Ok(None)` when another task holds it. Retries for a moment, since
    /// `batch status` takes it shared for an instant to see whether it is free.
    pub fn acquire(dir: &Path, name: &str) -> Result<Option<Self>> {
        let path = job_dir(dir, name).join(LOCK_FILE);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| batch_error(&path, e))?;
        for _ in 0..30 {
            if FileExt::try_lock_exclusive(&file).map_err(|e| batch_error(&path, format!("cannot lock: {e}")))? {
                return Ok(Some(Self { _file: file }));
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        Ok(None)
    }
}

/// Whether a task holds the job's lock (`None`: the filesystem cannot tell).
fn lock_held(dir: &Path, name: &str) -> Option<bool> {
    let file = match std::fs::File::open(job_dir(dir, name).join(LOCK_FILE)) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Some(false),
        Err(_) => return None,
    };
    // Through the trait: std 1.89 has an inherent `try_lock_shared` of another signature. Dropping
    // the file releases the shared lock at once.
    FileExt::try_lock_shared(&file).ok().map(|free| !free)
}

/// A job's state as `batch status` shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// No task has started it.
    Pending,
    /// A task is on it.
    Running,
    /// Stopped with a checkpoint, resumable.
    Stopped,
    /// Trained and evaluated.
    Finished,
    /// Failed, or its directory is damaged.
    Failed,
}

impl Status {
    /// The word the table shows.
    pub fn word(self) -> &'static str {
        match self {
            Status::Pending => "pending",
            Status::Running => "running",
            Status::Stopped => "stopped",
            Status::Finished => "finished",
            Status::Failed => "failed",
        }
    }
}

/// One row of `batch status`.
#[derive(Debug, Clone, Serialize)]
pub struct JobStatus {
    /// The job.
    pub name: String,
    /// Its state.
    pub status: Status,
    /// Iterations done as far as the run directory shows (its `loss.csv`, written with each
    /// checkpoint), and the run's length.
    pub iteration: Option<u32>,
    /// See `iteration`.
    pub iterations: Option<u32>,
    /// Attempts so far.
    pub attempt: u32,
    /// Where it runs or ran (`host:pid`, and the Slurm job).
    pub task: Option<String>,
    /// The failure's last line, or what else is worth knowing.
    pub detail: String,
}

/// Every job's state, in array order.
pub fn status(dir: &Path) -> Result<Vec<JobStatus>> {
    let batch = BatchFile::read(dir)?;
    Ok(batch.jobs.iter().map(|name| job_status(dir, name)).collect())
}

fn failed(name: &str, detail: String) -> JobStatus {
    JobStatus {
        name: name.to_string(),
        status: Status::Failed,
        iteration: None,
        iterations: None,
        attempt: 0,
        task: None,
        detail,
    }
}

/// The last non-empty line of `text`.
pub fn last_line(text: &str) -> &str {
    text.lines().rev().map(str::trim).find(|l| !l.is_empty()).unwrap_or("")
}

/// The iteration of the last row of `RUN/loss.csv`.
fn logged_iteration(run: &Path) -> Option<u32> {
    texavatars::run::RunDir::new(run).logged_iteration()
}

fn job_status(dir: &Path, name: &str) -> JobStatus {
    let job = match read_job(dir, name) {
        Ok(j) => j,
        Err(e) => return failed(name, e.to_string()),
    };
    let state = match StateFile::read(dir, name) {
        Ok(s) => s,
        Err(e) => return failed(name, e.to_string()),
    };
    let run = run_dir(dir, name);
    let mut row = JobStatus {
        name: name.to_string(),
        status: Status::Pending,
        iteration: logged_iteration(&run),
        iterations: Some(job.config.iterations),
        attempt: 0,
        task: None,
        detail: String::new(),
    };
    let Some(s) = state else {
        return row;
    };
    row.attempt = s.attempt;
    row.task = Some(match &s.slurm_job {
        Some(j) => format!("{}:{} (slurm {j})", s.host, s.pid),
        None => format!("{}:{}", s.host, s.pid),
    });
    match s.state {
        TaskState::Running => {
            row.status = Status::Running;
            if lock_held(dir, name) == Some(false) {
                row.status = Status::Failed;
                row.detail = format!(
                    "its task ({}:{}) is gone without a word (SIGKILL, out of memory, a lost node?); running it \
                     again resumes from the last checkpoint",
                    s.host, s.pid
                );
            }
        }
        TaskState::Stopped { iteration } => {
            row.status = Status::Stopped;
            row.iteration = Some(iteration);
            row.detail = "stopped by a signal with a checkpoint; a requeued task resumes it".into();
        }
        TaskState::Finished => match finished_check(&run, &job.eval) {
            Ok(()) => {
                row.status = Status::Finished;
                row.iteration = Some(job.config.iterations);
            }
            Err(e) => {
                row.status = Status::Failed;
                row.detail = format!("recorded as finished, but {e}");
            }
        },
        TaskState::Failed { error } => {
            row.status = Status::Failed;
            row.detail = last_line(&error).to_string();
        }
    }
    row
}

/// That a finished run's summary and evaluations are there and readable.
pub(crate) fn finished_check(run: &Path, eval: &[String]) -> std::result::Result<(), String> {
    let dir = texavatars::run::RunDir::new(run);
    let summary = dir.summary();
    let text = std::fs::read_to_string(&summary).map_err(|e| format!("{}: {e}", summary.display()))?;
    serde_json::from_str::<texavatars::run::RunSummary>(&text).map_err(|e| format!("{}: {e}", summary.display()))?;
    for split in eval {
        let path = dir.eval_report(split);
        let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_str::<texavatars::train::eval::EvalReport>(&text)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

/// The `batch status` table.
pub fn table(rows: &[JobStatus]) -> String {
    let width = rows.iter().map(|r| r.name.len()).max().unwrap_or(3).max(3);
    let mut t = format!("{:<width$}  {:<8}  {:>15}  {:>7}  detail\n", "job", "state", "iteration", "attempt");
    for r in rows {
        let progress = match (r.iteration, r.iterations) {
            (Some(i), Some(n)) => format!("{i}/{n}"),
            (None, Some(n)) => format!("-/{n}"),
            _ => "-".into(),
        };
        let detail = match (&r.task, r.status) {
            (Some(task), Status::Running) => format!("{task} {}", r.detail),
            _ => r.detail.clone(),
        };
        t += &format!(
            "{:<width$}  {:<8}  {progress:>15}  {:>7}  {}\n",
            r.name,
            r.status.word(),
            r.attempt,
            detail.trim()
        );
    }
    let count = |s: Status| rows.iter().filter(|r| r.status == s).count();
    t += &format!(
        "{} jobs: {} finished, {} running, {} stopped, {} pending, {} failed\n",
        rows.len(),
        count(Status::Finished),
        count(Status::Running),
        count(Status::Stopped),
        count(Status::Pending),
        count(Status::Failed)
    );
    t
}
