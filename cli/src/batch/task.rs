//! `batch run DIR [--task I]`: one array task. Its job is `batch.json`'s `jobs[I]`, `I` from
//! `--task` or `SLURM_ARRAY_TASK_ID`.
//!
//! - Finished already (state, summary and every evaluation there): returns at once, touching
//!   nothing — a requeued or resubmitted finished task costs nothing.
//! - A job another task is running (its lock held: [`super::state`]) is refused.
//! - Otherwise it records `running`, then trains the run directory with the library's run
//!   ([`texavatars::run::run`] under [`ResumePolicy::IDEMPOTENT`]): from its checkpoint (or the
//!   previous one) when there is one, `loss.csv` cut back to it, afresh otherwise, kept when it
//!   finished already; a checkpoint of another configuration than the job's is refused, naming
//!   the fields. Then it evaluates each split of the job's `eval` that has no
//!   `eval_<split>.json` yet.
//! - The stop flag (SIGTERM from Slurm's `--signal` or `scancel --signal=TERM`, or Ctrl-C) ends
//!   training after the current submission with a checkpoint (or between evaluations), and
//!   records `stopped`: at most one submission's iterations are run again by the next attempt.
//! - An error is recorded as `failed` with its message, and returned.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use texavatars::progress::Progress;
use texavatars::run::{ResumePolicy, RunDir, RunEnd, RunEvent, RunOptions, RunReport};
use texavatars::train::eval::{evaluate_run, EvalOptions};

use super::plan::{read_job, BatchFile};
use super::state::{finished_check, host_name, JobLock, StateFile, TaskState};
use super::{batch_error, run_dir, Result};
use crate::bar::Bar;

/// What to run.
#[derive(Debug, Clone)]
pub struct TaskOptions {
    /// The batch directory.
    pub dir: PathBuf,
    /// The array index (`None`: `SLURM_ARRAY_TASK_ID`).
    pub task: Option<usize>,
    /// Set by a signal: stop with a checkpoint.
    pub stop: Arc<AtomicBool>,
    /// Draw progress bars (hidden anyway when stderr is not a terminal, as in Slurm's logs).
    pub progress: bool,
}

/// How a task ended.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskEnd {
    /// The job was finished before this task began.
    AlreadyFinished,
    /// This task finished it.
    Finished,
    /// Stopped by the stop flag after `iteration` iterations, checkpoint written.
    Stopped {
        /// Iterations done.
        iteration: u32,
    },
}

/// The job this task runs: its index from the options or Slurm's environment.
pub fn task_index(task: Option<usize>) -> Result<usize> {
    if let Some(i) = task {
        return Ok(i);
    }
    let id = std::env::var("SLURM_ARRAY_TASK_ID").map_err(|_| super::BatchError::Batch {
        dir: PathBuf::from("SLURM_ARRAY_TASK_ID"),
        problem: "not set: give --task I, or run this from the batch's submit.sbatch".into(),
    })?;
    id.trim().parse().map_err(|_| super::BatchError::Batch {
        dir: PathBuf::from("SLURM_ARRAY_TASK_ID"),
        problem: format!("{id:?} is not an array index"),
    })
}

fn slurm_job() -> Option<String> {
    match (std::env::var("SLURM_ARRAY_JOB_ID"), std::env::var("SLURM_ARRAY_TASK_ID")) {
        (Ok(job), Ok(task)) => Some(format!("{job}_{task}")),
        _ => std::env::var("SLURM_JOB_ID").ok(),
    }
}

/// Runs the task (see the module docs); returns the job's name and how it ended.
pub fn run_task(opts: &TaskOptions) -> Result<(String, TaskEnd)> {
    let batch = BatchFile::read(&opts.dir)?;
    let index = task_index(opts.task)?;
    let name = batch.jobs.get(index).cloned().ok_or_else(|| {
        batch_error(
            &opts.dir,
            format!(
                "task {index}: the batch has {} jobs (0..={})",
                batch.jobs.len(),
                batch.jobs.len().saturating_sub(1)
            ),
        )
    })?;
    let job = read_job(&opts.dir, &name)?;
    let run = run_dir(&opts.dir, &name);
    let finished = |state: &Option<StateFile>| {
        state.as_ref().is_some_and(|s| s.state == TaskState::Finished) && finished_check(&run, &job.eval).is_ok()
    };
    if finished(&StateFile::read(&opts.dir, &name)?) {
        return Ok((name, TaskEnd::AlreadyFinished));
    }
    let Some(_lock) = JobLock::acquire(&opts.dir, &name)? else {
        let holder =
            StateFile::read(&opts.dir, &name).ok().flatten().map_or("?".into(), |s| format!("{}:{}", s.host, s.pid));
        return Err(batch_error(
            &run_dir(&opts.dir, &name),
            format!("job {name:?} is being run by another task ({holder}); not starting a second one"),
        ));
    };
    // Read again under the lock: the task that held it may have just finished the job.
    let previous = StateFile::read(&opts.dir, &name)?;
    if finished(&previous) {
        return Ok((name, TaskEnd::AlreadyFinished));
    }
    let mut state = StateFile {
        state: TaskState::Running,
        attempt: previous.map_or(0, |s| s.attempt) + 1,
        host: host_name(),
        pid: std::process::id(),
        slurm_job: slurm_job(),
        updated: super::now(),
    };
    state.write(&opts.dir, &name)?;
    let ended = train_and_evaluate(opts, &job, &run);
    state.state = match &ended {
        Ok(TaskEnd::Stopped { iteration }) => TaskState::Stopped { iteration: *iteration },
        Ok(_) => TaskState::Finished,
        Err(e) => TaskState::Failed { error: e.to_string() },
    };
    state.updated = super::now();
    state.write(&opts.dir, &name)?;
    Ok((name, ended?))
}

/// The job's bar, its events on stderr prefixed with the job's name.
struct JobBar<'a>(Bar, &'a str);

impl Progress for JobBar<'_> {
    fn start(&mut self, total: u64) {
        self.0.start(total);
    }

    fn stage(&mut self, what: &str) {
        self.0.stage(what);
    }

    fn advance(&mut self, steps: u64) {
        self.0.advance(steps);
    }

    fn note(&mut self, text: &str) {
        self.0.note(&format!("{}: {text}", self.1));
    }
}

impl RunReport for JobBar<'_> {
    fn event(&mut self, event: RunEvent<'_>) {
        self.0 .0.suspend(|| eprintln!("{}: {event}", self.1));
    }
}

fn train_and_evaluate(opts: &TaskOptions, job: &super::JobSpec, run: &Path) -> Result<TaskEnd> {
    let ctx = engine::Context::headless().map_err(texavatars::Error::from)?;
    let stopped = || opts.stop.load(Ordering::SeqCst);
    let dir = RunDir::new(run);
    let options = RunOptions {
        data: job.data.clone(),
        dir: dir.clone(),
        config: Some(job.config.clone()),
        iterations: None,
        policy: ResumePolicy::IDEMPOTENT,
        log_every: job.log_every,
        max_eval_views: if job.eval_views == 0 { 16 } else { job.eval_views },
        checkpoint_every: job.checkpoint_every,
        stop: Some(opts.stop.clone()),
        profile_every: 0,
    };
    match texavatars::run::run(&ctx, &options, &mut JobBar(Bar::new(opts.progress), &job.name))? {
        RunEnd::Finished(s) => eprintln!(
            "{}: trained {} iterations in {:.1} s; {} PSNR {:.2} dB",
            job.name, s.iterations, s.train_seconds, s.eval_split, s.eval_psnr
        ),
        RunEnd::Kept(_) => {}
        RunEnd::Interrupted { iteration, .. } => return Ok(TaskEnd::Stopped { iteration }),
    }
    for split in &job.eval {
        if dir.eval_report(split).is_file() {
            continue;
        }
        if stopped() {
            return Ok(TaskEnd::Stopped { iteration: job.config.iterations });
        }
        let eval = EvalOptions {
            run: run.to_path_buf(),
            data: Some(job.data.clone()),
            split: split.clone(),
            max_views: job.eval_views,
            lpips_views: job.lpips_views,
        };
        let report = evaluate_run(&ctx, &eval, &mut Bar::new(opts.progress))?;
        eprint!("{}: {}", job.name, report.table());
    }
    Ok(TaskEnd::Finished)
}
