//! `batch collect DIR`: one table of every finished job's evaluation — per evaluated split
//! PSNR, SSIM and LPIPS (mean ± std over its views, from `eval_<split>.json`), with the run's
//! iterations, training time and Gaussians (`summary.json`) — as markdown (`DIR/results.md`,
//! also printed) and JSON (`DIR/results.json`), both written atomically. Jobs that are not
//! finished are listed under the table with their state.

use std::path::Path;

use serde::Serialize;
use texavatars::run::{RunDir, RunSummary};
use texavatars::train::eval::{EvalReport, MeanStd};

use super::plan::read_job;
use super::state::{status, Status};
use super::{run_dir, write, Result};

/// One finished job's row.
#[derive(Debug, Clone, Serialize)]
pub struct JobResult {
    /// The job.
    pub name: String,
    /// Its dataset.
    pub data: String,
    /// Iterations trained.
    pub iterations: u32,
    /// Wall seconds of training (of its last attempt: a resumed run times what it ran).
    pub train_seconds: f64,
    /// Gaussians kept.
    pub gaussians: usize,
    /// Each evaluated split.
    pub splits: Vec<SplitResult>,
}

/// One split's metrics.
#[derive(Debug, Clone, Serialize)]
pub struct SplitResult {
    /// The split.
    pub split: String,
    /// Views evaluated.
    pub views: usize,
    /// PSNR (dB).
    pub psnr: MeanStd,
    /// SSIM.
    pub ssim: MeanStd,
    /// LPIPS-VGG (`None`: not measured).
    pub lpips: Option<MeanStd>,
}

/// `results.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// Every finished job, in array order.
    pub finished: Vec<JobResult>,
    /// `(job, state, detail)` of the others.
    pub not_finished: Vec<(String, String, String)>,
}

fn read<T: serde::de::DeserializeOwned>(path: &Path) -> std::result::Result<T, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

fn job_result(dir: &Path, name: &str) -> std::result::Result<JobResult, String> {
    let job = read_job(dir, name).map_err(|e| e.to_string())?;
    let run = RunDir::new(run_dir(dir, name));
    let summary: RunSummary = read(&run.summary())?;
    let mut splits = Vec::new();
    for split in &job.eval {
        let r: EvalReport = read(&run.eval_report(split))?;
        splits.push(SplitResult { split: split.clone(), views: r.views, psnr: r.psnr, ssim: r.ssim, lpips: r.lpips });
    }
    Ok(JobResult {
        name: name.to_string(),
        data: job.data.display().to_string(),
        iterations: summary.iterations,
        train_seconds: summary.train_seconds,
        gaussians: summary.gaussians,
        splits,
    })
}

/// Collects (see the module docs), writes both files and returns the results and the markdown.
pub fn collect(dir: &Path) -> Result<(Results, String)> {
    let mut results = Results { finished: Vec::new(), not_finished: Vec::new() };
    for row in status(dir)? {
        if row.status != Status::Finished {
            results.not_finished.push((row.name, row.status.word().into(), row.detail));
            continue;
        }
        match job_result(dir, &row.name) {
            Ok(r) => results.finished.push(r),
            Err(e) => results.not_finished.push((row.name, Status::Failed.word().into(), e)),
        }
    }
    let markdown = markdown(&results);
    write(&dir.join("results.md"), markdown.as_bytes())?;
    let json = serde_json::to_string_pretty(&results).expect("results always serialize") + "\n";
    write(&dir.join("results.json"), json.as_bytes())?;
    Ok((results, markdown))
}

/// The markdown table: one row per finished job, three columns per split.
pub fn markdown(results: &Results) -> String {
    let mut splits: Vec<&str> = Vec::new();
    for s in results.finished.iter().flat_map(|r| &r.splits) {
        if !splits.contains(&s.split.as_str()) {
            splits.push(&s.split);
        }
    }
    let mut t = String::from("| job | iterations | train s | Gaussians |");
    let mut rule = String::from("|---|---:|---:|---:|");
    for s in &splits {
        t += &format!(" {s} PSNR ↑ | {s} SSIM ↑ | {s} LPIPS ↓ |");
        rule += "---:|---:|---:|";
    }
    t += &format!("\n{rule}\n");
    for r in &results.finished {
        t += &format!("| {} | {} | {:.0} | {} |", r.name, r.iterations, r.train_seconds, r.gaussians);
        for s in &splits {
            let m = r.splits.iter().find(|x| x.split == *s);
            t += &format!(
                " {} | {} | {} |",
                MeanStd::cell(m.map(|m| m.psnr), 2),
                MeanStd::cell(m.map(|m| m.ssim), 4),
                MeanStd::cell(m.and_then(|m| m.lpips), 4)
            );
        }
        t += "\n";
    }
    t += &format!("\n{} finished job(s); mean ± sample std over each split's views.\n", results.finished.len());
    if !results.not_finished.is_empty() {
        t += "\nNot finished:\n\n";
        for (name, state, detail) in &results.not_finished {
            t += &format!(
                "- {name}: {state}{}\n",
                if detail.is_empty() { String::new() } else { format!(" ({detail})") }
            );
        }
    }
    t
}
