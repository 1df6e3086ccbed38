//! The `texavatars batch` subcommands: clap arguments and what each prints.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand};
use texavatars_cli::bar::Bar;
use texavatars_cli::batch;

#[derive(Debug, Subcommand)]
pub enum BatchCommand {
    /// Check a manifest's every dataset and configuration, then write one directory per job and
    /// a Slurm array script (DIR/submit.sbatch, one array task per job).
    ///
    /// Nothing is written when anything is refused: a missing dataset, an unknown config field,
    /// a duplicate job name. The manifest's format is in docs/batch.md.
    Plan(PlanArgs),
    /// Run one job of a planned batch (what each array task of submit.sbatch runs): train it,
    /// resuming from its checkpoint when it has one, then evaluate it. SIGTERM (Slurm's
    /// --signal, scancel --signal=TERM) or Ctrl-C finishes the current submission, writes a
    /// checkpoint and exits with 130, so a requeued task resumes it; a job already finished
    /// exits at once with 0.
    Run(TaskArgs),
    /// Each job's state (pending, running, stopped, finished, failed with its error's last
    /// line), read from the run directories.
    Status(StatusArgs),
    /// One table of every finished job's evaluation (PSNR, SSIM, LPIPS per split): printed as
    /// markdown and written to DIR/results.md and DIR/results.json.
    Collect(CollectArgs),
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The manifest (TOML).
    #[arg(long)]
    manifest: PathBuf,
    /// The batch directory to create (must not exist, or be empty).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Args)]
pub struct TaskArgs {
    /// The batch directory.
    dir: PathBuf,
    /// The job's index in the array (default: SLURM_ARRAY_TASK_ID).
    #[arg(long)]
    task: Option<usize>,
}

#[derive(Debug, Args)]
pub struct StatusArgs {
    /// The batch directory.
    dir: PathBuf,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct CollectArgs {
    /// The batch directory.
    dir: PathBuf,
}

pub fn batch(c: BatchCommand) -> texavatars::Result<ExitCode> {
    match c {
        BatchCommand::Plan(a) => {
            let default_binary = std::env::current_exe()
                .map_err(|source| texavatars::Error::System { what: "locating this binary".into(), source })?;
            let opts = batch::plan::PlanOptions { manifest: a.manifest, out: a.out, default_binary };
            let planned = batch::plan::plan(&opts, &mut Bar::new(true))?;
            for job in &planned.jobs {
                eprintln!("  {}: {} ({} iterations)", job.name, job.data.display(), job.config.iterations);
            }
            eprintln!(
                "planned {} job(s) in {}; submit with: sbatch {}",
                planned.jobs.len(),
                planned.dir.display(),
                planned.script.display()
            );
        }
        BatchCommand::Run(a) => {
            let stop = crate::stop_on_signal()?;
            let opts = batch::task::TaskOptions { dir: a.dir, task: a.task, stop, progress: true };
            let (name, end) = batch::task::run_task(&opts)?;
            match end {
                batch::task::TaskEnd::AlreadyFinished => eprintln!("{name}: already finished; nothing to do"),
                batch::task::TaskEnd::Finished => eprintln!("{name}: finished"),
                batch::task::TaskEnd::Stopped { iteration } => {
                    eprintln!("{name}: stopped at iteration {iteration} with a checkpoint; run it again to resume");
                    return Ok(ExitCode::from(crate::EXIT_INTERRUPTED));
                }
            }
        }
        BatchCommand::Status(a) => {
            let rows = batch::state::status(&a.dir)?;
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&rows).map_err(|e| texavatars::Error::json("the batch status", e))?
                );
            } else {
                print!("{}", batch::state::table(&rows));
            }
        }
        BatchCommand::Collect(a) => {
            let (results, markdown) = batch::collect::collect(&a.dir)?;
            print!("{markdown}");
            eprintln!(
                "wrote {} and {} ({} finished job(s))",
                a.dir.join("results.md").display(),
                a.dir.join("results.json").display(),
                results.finished.len()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
