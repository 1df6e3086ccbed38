//! GPU profile reports over a window of training iterations, shared by `texavatars profile`
//! ([`profile`]) and `texavatars train --profile-every` (the CLI's run loop).
//!
//! Contract:
//! - A [`ProfileReport`] is taken ([`ProfileReport::take`]) right after a window of
//!   iterations, from the context's profiler (reset when the window began, so it holds only
//!   that window's GPU scopes) and the trainer's [`HostTiming`] change over the window.
//! - Rows form a tree: each label sits under the label enclosing its first occurrence
//!   ([`engine::LabelStats::parent`]), siblings by total GPU time, largest first.
//! - Share: a row's total over the window's scoped GPU time, the sum of the top-level
//!   (depth 0) totals. Top-level shares sum to 100 %; a nested row's share is part of its
//!   parent's, never added again. GPU work outside every scope (the readback copies) counts
//!   nowhere.
//! - `ms/it` is a label's total over the window's iterations; `count` is its occurrences
//!   (once per iteration for the stages; `guard` is once per submission).
//! - [`write_report`] writes `profile.txt` ([`ProfileReport::table`]), `profile.json` (the
//!   report serialized) and `trace.json` (the profiler's Chrome/Perfetto trace of the window)
//!   into a directory, each through [`crate::write_atomic`].
//! - `train --profile-every K` ([`ProfileWindows`]): a report per window of about `K`
//!   iterations (exactly `K` when `iterations_per_submit` divides it; a shorter last one at the
//!   end of the run), the profiler reset after each, the run's whole stats kept aside.

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use engine::{Context, LabelStats};
use serde::Serialize;

use super::trainer::{HostTiming, Trainer};
use crate::model::config::TrainConfig;
use crate::progress::Progress;

/// The sizes that decide the cost of an iteration.
#[derive(Debug, Clone, Serialize)]
pub struct ConfigSummary {
    /// Texture side `R`, sample-grid side `G`, rendered image `(W, H)`.
    pub r: usize,
    /// See `r`.
    pub g: usize,
    /// See `r`.
    pub image: (u32, u32),
    /// Texels `R²`, kept Gaussians, trainable parameters.
    pub texels: usize,
    /// See `texels`.
    pub gaussians: usize,
    /// See `texels`.
    pub parameters: usize,
    /// Iterations per command buffer.
    pub iterations_per_submit: u32,
}

/// Host-side time of the window ([`HostTiming`]).
#[derive(Debug, Clone, Serialize)]
pub struct HostSummary {
    /// Wall milliseconds per iteration (recording + waiting + reading back).
    pub ms_per_iteration: f64,
    /// Its inverse.
    pub iterations_per_second: f64,
    /// Share of the wall time blocked on the GPU fence (0..1).
    pub wait_share: f64,
    /// Seconds recording and submitting, waiting, reading back and growing.
    pub record_s: f64,
    /// See `record_s`.
    pub wait_s: f64,
    /// See `record_s`.
    pub after_s: f64,
}

/// One label's GPU time over the window.
#[derive(Debug, Clone, Serialize)]
pub struct LabelRow {
    /// Scope label (`decoders`, `splat.rasterize_backward`, a decoder layer name, ...).
    pub label: String,
    /// The enclosing label (`None` for a top-level stage) and the nesting depth.
    pub parent: Option<String>,
    /// See `parent`.
    pub depth: u32,
    /// Occurrences.
    pub count: u64,
    /// Milliseconds in all, per occurrence (mean, min, max) and per iteration.
    pub total_ms: f64,
    /// See `total_ms`.
    pub mean_ms: f64,
    /// See `total_ms`.
    pub min_ms: f64,
    /// See `total_ms`.
    pub max_ms: f64,
    /// See `total_ms`.
    pub ms_per_iteration: f64,
    /// Percent of the window's scoped GPU time (module docs).
    pub share: f64,
}

/// See the module docs.
#[derive(Debug, Clone, Serialize)]
pub struct ProfileReport {
    /// The Vulkan device.
    pub device: String,
    /// See [`ConfigSummary`].
    pub config: ConfigSummary,
    /// Iterations measured, and the trainer's step numbers (Adam steps, counting from the
    /// restored checkpoint's) of the first and the last.
    pub iterations: u32,
    /// See `iterations`.
    pub first_iteration: u32,
    /// See `iterations`.
    pub last_iteration: u32,
    /// Warm-up iterations run before the window (not measured).
    pub warmup: u32,
    /// Scoped GPU milliseconds per iteration (the share column's denominator).
    pub gpu_ms_per_iteration: f64,
    /// See [`HostSummary`].
    pub host: HostSummary,
    /// In table order (module docs).
    pub labels: Vec<LabelRow>,
}

impl ProfileReport {
    /// The report of the window that ended at `trainer.step` and ran `iterations`, given the
    /// host timing at its start.
    pub fn take(ctx: &Context, trainer: &Trainer, iterations: u32, warmup: u32, host_at_start: &HostTiming) -> Self {
        let host = trainer.timing.since(host_at_start);
        let stats = ctx.profiler().stats();
        let gpu_ns: f64 = stats.iter().filter(|s| s.depth == 0).map(|s| s.total_ns).sum();
        let per_it = f64::from(iterations.max(1));
        let labels = tree_order(&stats)
            .into_iter()
            .map(|s| LabelRow {
                label: s.label.to_string(),
                parent: s.parent.as_deref().map(str::to_owned),
                depth: s.depth,
                count: s.count,
                total_ms: s.total_ns * 1e-6,
                mean_ms: s.mean_ns * 1e-6,
                min_ms: s.min_ns * 1e-6,
                max_ms: s.max_ns * 1e-6,
                ms_per_iteration: s.total_ns * 1e-6 / per_it,
                share: if gpu_ns > 0.0 { 100.0 * s.total_ns / gpu_ns } else { 0.0 },
            })
            .collect();
        let wall = host.wall_s();
        Self {
            device: ctx.caps().device_name.clone(),
            config: ConfigSummary {
                r: trainer.cfg.model.r,
                g: trainer.cfg.g,
                image: trainer.data.size,
                texels: trainer.pipeline.n_texels(),
                gaussians: trainer.pipeline.n_gaussians(),
                parameters: trainer.model.len(),
                iterations_per_submit: trainer.cfg.iterations_per_submit,
            },
            iterations,
            first_iteration: (trainer.step + 1).saturating_sub(iterations),
            last_iteration: trainer.step,
            warmup,
            gpu_ms_per_iteration: gpu_ns * 1e-6 / per_it,
            host: HostSummary {
                ms_per_iteration: 1e3 * host.per_iteration_s(),
                iterations_per_second: if wall > 0.0 { host.iterations as f64 / wall } else { 0.0 },
                wait_share: host.wait_share(),
                record_s: host.record_s,
                wait_s: host.wait_s,
                after_s: host.after_s,
            },
            labels,
        }
    }

    /// The aligned text table with a heading and a host-time footer.
    pub fn table(&self) -> String {
        let c = &self.config;
        let warmup = if self.warmup > 0 { format!(", after {} warm-up", self.warmup) } else { String::new() };
        let mut out = format!(
            "GPU profile of iterations {}..={} ({} measured{warmup}) on {}: R {}, G {}, image {}x{}, {} Gaussians\n",
            self.first_iteration,
            self.last_iteration,
            self.iterations,
            self.device,
            c.r,
            c.g,
            c.image.0,
            c.image.1,
            c.gaussians
        );
        const HEADER: [&str; 7] = ["label", "count", "ms/it", "mean ms", "min ms", "total ms", "share %"];
        let rows: Vec<[String; 7]> = self
            .labels
            .iter()
            .map(|r| {
                // Control characters would break the alignment.
                let label: String = r.label.chars().map(|ch| if ch.is_control() { ' ' } else { ch }).collect();
                let ms = |v: f64| format!("{v:.3}");
                [
                    format!("{}{label}", "  ".repeat(r.depth as usize)),
                    r.count.to_string(),
                    ms(r.ms_per_iteration),
                    ms(r.mean_ms),
                    ms(r.min_ms),
                    ms(r.total_ms),
                    format!("{:.1}", r.share),
                ]
            })
            .collect();
        let mut widths = HEADER.map(|h| h.chars().count());
        for row in &rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        for row in std::iter::once(HEADER.map(str::to_owned)).chain(rows) {
            let mut line = format!("{:<w$}", row[0], w = widths[0]);
            for (cell, w) in row[1..].iter().zip(&widths[1..]) {
                let _ = write!(line, "  {cell:>w$}");
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
        let h = &self.host;
        let _ = writeln!(
            out,
            "GPU {:.3} ms/it in scopes (top-level shares sum to 100 %); wall {:.3} ms/it ({:.2} it/s), {:.0} % of it waiting on the GPU",
            self.gpu_ms_per_iteration, h.ms_per_iteration, h.iterations_per_second, 100.0 * h.wait_share
        );
        out
    }
}

/// `stats` (largest total first) as a depth-first walk of the label tree; labels whose
/// parent is missing, or caught in a cycle (a label nested differently in different places),
/// follow at the end in their original order.
fn tree_order(stats: &[LabelStats]) -> Vec<&LabelStats> {
    let known: HashSet<&str> = stats.iter().map(|s| &*s.label).collect();
    let mut children: HashMap<&str, Vec<&LabelStats>> = HashMap::new();
    let mut roots = Vec::new();
    for s in stats {
        match s.parent.as_deref() {
            Some(p) if known.contains(p) && p != &*s.label => children.entry(p).or_default().push(s),
            _ => roots.push(s),
        }
    }
    let mut out = Vec::with_capacity(stats.len());
    let mut seen = HashSet::new();
    let mut stack: Vec<&LabelStats> = roots.into_iter().rev().collect();
    while let Some(s) = stack.pop() {
        if !seen.insert(&*s.label) {
            continue;
        }
        out.push(s);
        if let Some(kids) = children.get(&*s.label) {
            stack.extend(kids.iter().rev());
        }
    }
    out.extend(stats.iter().filter(|s| !seen.contains(&*s.label)));
    out
}

/// Writes `profile.txt`, `profile.json` and `trace.json` into `dir` (module docs).
pub fn write_report(ctx: &Context, dir: &Path, report: &ProfileReport) -> crate::Result<()> {
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        crate::write_atomic(&path, bytes).map_err(|e| crate::Error::io(&path, e))
    };
    let [table, numbers, trace] = crate::run::dir::PROFILE_FILES;
    write(table, report.table().as_bytes())?;
    write(numbers, serde_json::to_string_pretty(report).map_err(|e| crate::Error::json(numbers, e))?.as_bytes())?;
    write(trace, ctx.profiler().chrome_trace_json().as_bytes())
}

/// Adds `more` to the per-label totals `into` (exact: counts and totals add, extremes
/// combine); the first seen depth and parent are kept. Sorted by total, largest first.
pub fn merge_stats(into: &mut Vec<LabelStats>, more: Vec<LabelStats>) {
    for m in more {
        match into.iter_mut().find(|s| s.label == m.label) {
            Some(s) => {
                s.count += m.count;
                s.total_ns += m.total_ns;
                s.min_ns = s.min_ns.min(m.min_ns);
                s.max_ns = s.max_ns.max(m.max_ns);
                s.mean_ns = s.total_ns / s.count.max(1) as f64;
            }
            None => into.push(m),
        }
    }
    into.sort_by(|a, b| b.total_ns.total_cmp(&a.total_ns).then_with(|| a.label.cmp(&b.label)));
}

/// `train --profile-every` (the CLI's run loop): the open window of iterations and the stats of the
/// written ones, so the run's summary still covers the whole run.
#[derive(Debug)]
pub struct ProfileWindows {
    every: u32,
    /// Iterations in the open window, and the host timing when it opened.
    iterations: u32,
    host: HostTiming,
    /// The whole run's stats so far, before the open window (the profiler is reset per window).
    pub whole: Vec<LabelStats>,
}

impl ProfileWindows {
    pub fn start(ctx: &Context, trainer: &Trainer, every: u32) -> Self {
        let mut whole = Vec::new();
        if every > 0 {
            // The first window holds iterations only, not the setup's uploads.
            let mut p = ctx.profiler();
            whole = p.stats();
            p.reset();
        }
        Self { every, iterations: 0, host: trainer.timing, whole }
    }

    /// Writes the window's report when a multiple of `every` was crossed (submissions may be
    /// several iterations long) or the run ends, then opens the next window.
    pub fn after_submission(
        &mut self,
        ctx: &Context,
        trainer: &Trainer,
        out: &Path,
        k: u32,
        end: bool,
    ) -> crate::Result<()> {
        if self.every == 0 {
            return Ok(());
        }
        self.iterations += k;
        if trainer.step / self.every == (trainer.step - k) / self.every && !end {
            return Ok(());
        }
        let report = ProfileReport::take(ctx, trainer, self.iterations, 0, &self.host);
        write_report(ctx, out, &report)?;
        let mut p = ctx.profiler();
        merge_stats(&mut self.whole, p.stats());
        p.reset();
        self.iterations = 0;
        self.host = trainer.timing;
        Ok(())
    }
}

/// Where `texavatars profile` gets its trainer.
#[derive(Debug, Clone)]
pub enum ProfileSource {
    /// A run directory: the trainer restored from its checkpoint, on the checkpoint's data.
    Run(PathBuf),
    /// A dataset and a configuration: a freshly initialized trainer.
    Data(PathBuf, Box<TrainConfig>),
}

/// What `texavatars profile` runs.
#[derive(Debug, Clone)]
pub struct ProfileOptions {
    /// See [`ProfileSource`].
    pub source: ProfileSource,
    /// Measured iterations (≥ 1) and warm-up iterations before them.
    pub iterations: u32,
    /// See `iterations`.
    pub warmup: u32,
    /// The directory for the three files.
    pub out: PathBuf,
}

/// Builds the trainer, runs the warm-up, then the measured window (in submissions of
/// `iterations_per_submit`), and writes the report into `opts.out`. Nothing is written
/// anywhere else: a restored run's checkpoint and log stay as they were.
pub fn profile(ctx: &Context, opts: &ProfileOptions, progress: &mut dyn Progress) -> crate::Result<ProfileReport> {
    if opts.iterations == 0 {
        return Err(crate::Error::input("--iterations must be at least 1"));
    }
    let mut trainer = match &opts.source {
        ProfileSource::Run(run) => super::snapshot::trainer_from_run(ctx, run, None, progress)?.1,
        // As `train` loads it: checked, no pixels kept (targets are decoded for the upload or the stream).
        ProfileSource::Data(dir, cfg) => Trainer::new(
            ctx,
            &crate::dataset::load_with(dir, &crate::dataset::LoadOptions { keep_images: false, threads: 0 })?,
            cfg,
        )?,
    };
    progress.start(u64::from(opts.warmup + opts.iterations));
    progress.stage("warm-up");
    run_iterations(ctx, &mut trainer, opts.warmup, progress)?;
    // Setup, uploads and warm-up (pipeline creation, first-touch costs) are not measured.
    ctx.profiler().reset();
    let host_at_start = trainer.timing;
    progress.stage("measuring");
    run_iterations(ctx, &mut trainer, opts.iterations, progress)?;
    let report = ProfileReport::take(ctx, &trainer, opts.iterations, opts.warmup, &host_at_start);
    write_report(ctx, &opts.out, &report)?;
    Ok(report)
}

fn run_iterations(ctx: &Context, trainer: &mut Trainer, n: u32, progress: &mut dyn Progress) -> crate::Result<()> {
    let mut done = 0;
    while done < n {
        let k = trainer.cfg.iterations_per_submit.min(n - done);
        // No stats: reading the loss and the gradient back would be timed too.
        trainer.steps(ctx, k, false)?;
        progress.advance(u64::from(k));
        done += k;
    }
    Ok(())
}
