//! `loss.csv`: one row per logged iteration, kept in memory by the run and rewritten with
//! every checkpoint, so the log on disk always matches the checkpoint beside it.

use std::path::Path;

use crate::train::trainer::StepStats;

/// One `loss.csv` row: iteration, total loss, the whole line.
pub(super) type LogRow = (u32, f64, String);

const CSV_HEADER: &str = "iteration,loss,photometric,l1,ssim,mse,reg_mu,reg_scale,perceptual\n";

pub(super) fn csv_row(i: u32, s: &StepStats) -> LogRow {
    let p = s.photometric;
    let perceptual = s.perceptual.map_or(String::new(), |v| v.to_string());
    (
        i,
        s.total(),
        format!(
            "{i},{},{},{},{},{},{},{},{perceptual}\n",
            s.total(),
            p.loss,
            p.l1,
            p.ssim,
            p.mse,
            s.regularizer.mu,
            s.regularizer.scale
        ),
    )
}

/// The rows of an existing `loss.csv` up to iteration `upto`.
pub(super) fn read_log(path: &Path, upto: u32) -> crate::Result<Vec<LogRow>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(crate::Error::Input(format!("{}: {e}", path.display()))),
    };
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        let mut fields = line.split(',');
        let parsed =
            (fields.next().and_then(|f| f.parse::<u32>().ok()), fields.next().and_then(|f| f.parse::<f64>().ok()));
        let (Some(i), Some(total)) = parsed else {
            return Err(crate::Error::Input(format!("{}: line {}: not `iteration,loss,...`", path.display(), n + 1)));
        };
        if i <= upto {
            rows.push((i, total, format!("{line}\n")));
        }
    }
    Ok(rows)
}

pub(super) fn write_log(path: &Path, log: &[LogRow]) -> crate::Result<()> {
    let csv: String = std::iter::once(CSV_HEADER).chain(log.iter().map(|(_, _, l)| l.as_str())).collect();
    crate::write_atomic(path, csv.as_bytes()).map_err(|e| crate::Error::io(path, e))
}

/// The iteration of the last row of a `loss.csv`, when it has one.
pub(super) fn last_logged_iteration(path: &Path) -> Option<u32> {
    let text = std::fs::read_to_string(path).ok()?;
    let last = text.lines().rev().map(str::trim).find(|l| !l.is_empty())?;
    last.split(',').next()?.parse().ok()
}
