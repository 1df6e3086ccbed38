//! `texavatars batch`: many trainings — one avatar per subject of a capture, the cross product
//! of a sweep — as one Slurm job array, preemption-safe, with their state and results read
//! back from the run directories. We do not schedule anything: Slurm does; this writes what it
//! runs and reads what the runs wrote.
//!
//! - [`manifest`]: the TOML manifest (jobs, subject folders, sweeps, defaults, `sbatch` resources),
//!   expanded into one [`JobSpec`] per job and checked in full before anything is written.
//! - [`plan`]: validates every dataset and configuration, then writes the batch directory:
//!
//!   ```text
//!   DIR/batch.json                  the batch: name, binary, job names in array order, resources
//!   DIR/manifest.toml               the manifest as given
//!   DIR/submit.sbatch               the Slurm array script (one array task per job)
//!   DIR/logs/                       Slurm's output, one file per array task (appended on requeue)
//!   DIR/jobs/NAME/job.json          the job: dataset, resolved configuration, evaluation
//!   DIR/jobs/NAME/state.json        written by the task: running / stopped / finished / failed
//!   DIR/jobs/NAME/run/              the run directory of `texavatars train`
//!   ```
//! - [`task`]: one array task (`batch run DIR --task I`): trains its job (resuming from its
//!   checkpoint when there is one), then evaluates it; SIGTERM finishes the submission,
//!   checkpoints and exits, so a requeued task resumes it; a finished job exits at once.
//! - [`state`]: each job's state (`batch status`), read from its directory; a damaged
//!   directory is one failed job, never a failed status.
//! - [`collect`]: one table of every finished job's evaluation (`batch collect`), markdown and
//!   JSON.

pub mod collect;
pub mod manifest;
pub mod plan;
pub mod sbatch;
pub mod state;
pub mod task;

use std::path::{Path, PathBuf};

pub use manifest::{JobSpec, Manifest, SlurmSpec};

/// `DIR/batch.json`.
pub const BATCH_FILE: &str = "batch.json";
/// `DIR/jobs/NAME/job.json`.
pub const JOB_FILE: &str = "job.json";
/// `DIR/jobs/NAME/state.json`.
pub const STATE_FILE: &str = "state.json";
/// `DIR/submit.sbatch`.
pub const SBATCH_FILE: &str = "submit.sbatch";

/// The directory of job `name` in batch `dir`.
pub fn job_dir(dir: &Path, name: &str) -> PathBuf {
    dir.join("jobs").join(name)
}

/// The run directory (`texavatars train --out`) of job `name` in batch `dir`.
pub fn run_dir(dir: &Path, name: &str) -> PathBuf {
    job_dir(dir, name).join("run")
}

/// What a batch command can fail with.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// The manifest: unreadable, not TOML, an unknown or ill-typed field.
    #[error("{}: {problem}", path.display())]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong, naming the field or entry.
        problem: String,
    },
    /// One job of the manifest: a missing dataset, a configuration that does not build, a
    /// duplicate name.
    #[error("job {job:?}: {problem}")]
    Job {
        /// The job's name.
        job: String,
        /// What is wrong.
        problem: String,
    },
    /// The batch directory: not a planned batch, damaged, or not writable.
    #[error("{}: {problem}", dir.display())]
    Batch {
        /// The batch directory (or the file in it).
        dir: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// Training or evaluating a job.
    #[error(transparent)]
    Train(#[from] texavatars::Error),
}

impl From<BatchError> for texavatars::Error {
    fn from(e: BatchError) -> Self {
        match e {
            BatchError::Train(e) => e,
            other => texavatars::Error::Input(other.to_string()),
        }
    }
}

/// Result of the batch commands.
pub type Result<T> = std::result::Result<T, BatchError>;

fn batch_error(dir: &Path, problem: impl std::fmt::Display) -> BatchError {
    BatchError::Batch { dir: dir.to_path_buf(), problem: problem.to_string() }
}

/// Writes `bytes` to `path` atomically (temporary file, then rename).
fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    texavatars::write_atomic(path, bytes).map_err(|e| batch_error(path, e))
}

/// Seconds since the Unix epoch.
fn now() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}
