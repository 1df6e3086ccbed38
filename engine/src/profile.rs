//! GPU profile aggregation and Chrome/Perfetto trace export.
//!
//! Contract:
//! - The recorder hands [`Profiler::record_submission`] one submission's
//!   [`TimedScope`]s (GPU nanoseconds against some device epoch, any order)
//!   after that submission's fence has signalled.
//! - Statistics per label are exact over everything recorded since creation or
//!   [`Profiler::reset`]; only the trace is bounded (most recent events kept,
//!   [`DEFAULT_TRACE_CAPACITY`] unless chosen otherwise).
//! - A scope with a non-finite timestamp is dropped (it carries no usable
//!   time); one that ends before it starts counts with duration 0.
//! - Trace timeline: each submission keeps its internal spacing. It keeps its
//!   device-time gap to the previous one too, unless it would start before the
//!   previous one ended (device epoch restarted, or queues overlapped); then it
//!   is moved to start exactly where the previous one ended. Exported `ts` are
//!   microseconds relative to the first kept event, so they never decrease.
//! - Trace JSON is the Trace Event Format (`ph: "X"` complete events), built
//!   with serde_json so arbitrary labels are escaped correctly.

use std::collections::{HashMap, VecDeque};
use std::ffi::OsString;
use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde_json::json;

/// Trace events kept by [`Profiler::new`].
pub const DEFAULT_TRACE_CAPACITY: usize = 200_000;

/// One labelled GPU interval from a submission.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedScope {
    pub label: Arc<str>,
    /// GPU time in ns relative to an arbitrary device epoch.
    pub start_ns: f64,
    pub end_ns: f64,
    /// Nesting level, 0 outermost.
    pub depth: u32,
}

impl TimedScope {
    pub fn new(label: impl Into<Arc<str>>, start_ns: f64, end_ns: f64, depth: u32) -> Self {
        Self { label: label.into(), start_ns, end_ns, depth }
    }

    fn duration_ns(&self) -> f64 {
        (self.end_ns - self.start_ns).max(0.0)
    }
}

/// Aggregate timings of every scope with one label.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelStats {
    pub label: Arc<str>,
    pub count: u64,
    pub total_ns: f64,
    pub mean_ns: f64,
    pub min_ns: f64,
    pub max_ns: f64,
    /// Nesting level of the label's first occurrence (0 outermost).
    pub depth: u32,
    /// Label of the scope enclosing the first occurrence (`None` at depth 0), so callers can
    /// print the labels as a tree without double-counting nested time.
    pub parent: Option<Arc<str>>,
}

#[derive(Debug, Clone)]
struct Accum {
    count: u64,
    total_ns: f64,
    min_ns: f64,
    max_ns: f64,
    /// Depth of the label's first occurrence; the table indents by it.
    first_depth: u32,
    /// The enclosing label of the first occurrence.
    parent: Option<Arc<str>>,
}

#[derive(Debug, Clone)]
struct TraceEvent {
    label: Arc<str>,
    /// Start on the profiler's monotone timeline (ns).
    ts_ns: f64,
    dur_ns: f64,
    submission: u64,
}

/// Aggregates GPU scope timings and keeps a bounded trace of recent scopes.
#[derive(Debug, Clone)]
pub struct Profiler {
    stats: HashMap<Arc<str>, Accum>,
    /// Sum of depth-0 durations: the denominator of the table's share column.
    depth0_total_ns: f64,
    submissions: u64,
    events: VecDeque<TraceEvent>,
    capacity: usize,
    /// Added to device times of the current epoch to land on the timeline.
    shift_ns: f64,
    /// Where the latest submission ended on the timeline.
    timeline_end_ns: Option<f64>,
}

impl Default for Profiler {
    fn default() -> Self {
        Self::new()
    }
}

impl Profiler {
    pub fn new() -> Self {
        Self::with_trace_capacity(DEFAULT_TRACE_CAPACITY)
    }

    /// A profiler whose trace keeps at most `max_events` most recent events
    /// (0 disables the trace; statistics are unaffected).
    pub fn with_trace_capacity(max_events: usize) -> Self {
        Self {
            stats: HashMap::new(),
            depth0_total_ns: 0.0,
            submissions: 0,
            events: VecDeque::new(),
            capacity: max_events,
            shift_ns: 0.0,
            timeline_end_ns: None,
        }
    }

    /// Records one submission's scopes; an empty slice still counts as a submission.
    pub fn record_submission(&mut self, scopes: &[TimedScope]) {
        let submission = self.submissions;
        self.submissions += 1;

        let mut scopes: Vec<&TimedScope> =
            scopes.iter().filter(|s| s.start_ns.is_finite() && s.end_ns.is_finite()).collect();
        if scopes.is_empty() {
            return;
        }
        // Start order makes "first occurrence" mean first in time and lets
        // parents precede the children they enclose in the trace.
        scopes.sort_by(|a, b| {
            a.start_ns.total_cmp(&b.start_ns).then(a.depth.cmp(&b.depth)).then(b.end_ns.total_cmp(&a.end_ns))
        });

        // The innermost open scopes while walking in start order: a scope's parent is the
        // nearest earlier one of smaller depth.
        let mut open: Vec<&TimedScope> = Vec::new();
        for s in &scopes {
            while open.last().is_some_and(|o| o.depth >= s.depth) {
                open.pop();
            }
            let parent = open.last().map(|o| o.label.clone());
            open.push(s);
            let dur = s.duration_ns();
            if s.depth == 0 {
                self.depth0_total_ns += dur;
            }
            match self.stats.get_mut(&s.label) {
                Some(a) => {
                    a.count += 1;
                    a.total_ns += dur;
                    a.min_ns = a.min_ns.min(dur);
                    a.max_ns = a.max_ns.max(dur);
                }
                None => {
                    let a = Accum { count: 1, total_ns: dur, min_ns: dur, max_ns: dur, first_depth: s.depth, parent };
                    self.stats.insert(s.label.clone(), a);
                }
            }
        }

        let first_start = scopes[0].start_ns;
        let last_end = scopes.iter().map(|s| s.start_ns + s.duration_ns()).fold(f64::NEG_INFINITY, f64::max);
        // Placing every event at `placed_start + (start - first_start)`, with a
        // non-negative difference, keeps the order exact despite rounding.
        let mut placed_start = first_start + self.shift_ns;
        if let Some(prev_end) = self.timeline_end_ns {
            if placed_start < prev_end {
                placed_start = prev_end;
            }
        }
        self.shift_ns = placed_start - first_start;
        let placed_end = placed_start + (last_end - first_start);
        self.timeline_end_ns = Some(self.timeline_end_ns.map_or(placed_end, |e| e.max(placed_end)));

        if self.capacity == 0 {
            return;
        }
        let skip = scopes.len().saturating_sub(self.capacity);
        for s in &scopes[skip..] {
            if self.events.len() == self.capacity {
                self.events.pop_front();
            }
            self.events.push_back(TraceEvent {
                label: s.label.clone(),
                ts_ns: placed_start + (s.start_ns - first_start),
                dur_ns: s.duration_ns(),
                submission,
            });
        }
    }

    pub fn submissions(&self) -> u64 {
        self.submissions
    }

    /// All labels, by total time descending, ties by label.
    pub fn stats(&self) -> Vec<LabelStats> {
        let mut out: Vec<LabelStats> = self.stats.iter().map(|(label, a)| label_stats(label, a)).collect();
        out.sort_by(|a, b| b.total_ns.total_cmp(&a.total_ns).then_with(|| a.label.cmp(&b.label)));
        out
    }

    pub fn stats_for(&self, label: &str) -> Option<LabelStats> {
        self.stats.get_key_value(label).map(|(label, a)| label_stats(label, a))
    }

    /// Aligned text table, one row per label in [`Profiler::stats`] order.
    pub fn table(&self) -> String {
        const HEADER: [&str; 7] = ["label", "count", "total ms", "mean µs", "min µs", "max µs", "share %"];
        let rows: Vec<[String; 7]> = self
            .stats()
            .iter()
            .map(|s| {
                let depth = self.stats.get(&s.label).map_or(0, |a| a.first_depth);
                // Control characters would break the row alignment.
                let label: String = s.label.chars().map(|c| if c.is_control() { ' ' } else { c }).collect();
                let share = if self.depth0_total_ns > 0.0 {
                    format!("{:.1}", 100.0 * s.total_ns / self.depth0_total_ns)
                } else {
                    "-".to_owned()
                };
                [
                    format!("{}{label}", "  ".repeat(depth as usize)),
                    s.count.to_string(),
                    format!("{:.3}", s.total_ns / 1e6),
                    format!("{:.3}", s.mean_ns / 1e3),
                    format!("{:.3}", s.min_ns / 1e3),
                    format!("{:.3}", s.max_ns / 1e3),
                    share,
                ]
            })
            .collect();

        let mut widths = HEADER.map(|h| h.chars().count());
        for row in &rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        let mut out = String::new();
        let header = HEADER.map(str::to_owned);
        for row in std::iter::once(&header).chain(&rows) {
            let mut line = String::new();
            for (i, (cell, w)) in row.iter().zip(widths).enumerate() {
                if i == 0 {
                    let _ = write!(line, "{cell:<w$}");
                } else {
                    let _ = write!(line, "  {cell:>w$}");
                }
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
        out
    }

    /// The kept events as a Trace Event Format document.
    pub fn chrome_trace_json(&self) -> String {
        let mut out = String::from(TRACE_PREFIX);
        let base = self.trace_base_ns();
        for (i, e) in self.events.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            // `Value`'s Display is its compact JSON form and cannot fail.
            let _ = write!(out, "{}", event_json(e, base));
        }
        out.push_str(TRACE_SUFFIX);
        out
    }

    /// Writes [`Profiler::chrome_trace_json`] to `path` via `PATH.tmp` and a
    /// rename, so readers never see a partial file; the temporary file is
    /// removed on failure.
    pub fn write_chrome_trace(&self, path: &Path) -> io::Result<()> {
        let mut tmp = OsString::from(path.as_os_str());
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let result = self.write_trace_file(&tmp).and_then(|()| fs::rename(&tmp, path));
        if result.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        result
    }

    /// Forgets all statistics, events and timeline state; keeps the capacity.
    pub fn reset(&mut self) {
        *self = Self::with_trace_capacity(self.capacity);
    }

    fn write_trace_file(&self, path: &Path) -> io::Result<()> {
        // Streamed so a 200k-event trace is never held as one string.
        let mut w = BufWriter::new(File::create(path)?);
        w.write_all(TRACE_PREFIX.as_bytes())?;
        let base = self.trace_base_ns();
        for (i, e) in self.events.iter().enumerate() {
            if i > 0 {
                w.write_all(b",")?;
            }
            serde_json::to_writer(&mut w, &event_json(e, base))?;
        }
        w.write_all(TRACE_SUFFIX.as_bytes())?;
        let file = w.into_inner().map_err(io::IntoInnerError::into_error)?;
        // Durable before the rename publishes it.
        file.sync_all()
    }

    fn trace_base_ns(&self) -> f64 {
        self.events.front().map_or(0.0, |e| e.ts_ns)
    }
}

const TRACE_PREFIX: &str = "{\"traceEvents\":[";
const TRACE_SUFFIX: &str = "],\"displayTimeUnit\":\"ns\"}";

fn event_json(e: &TraceEvent, base_ns: f64) -> serde_json::Value {
    json!({
        "name": &*e.label,
        "cat": "gpu",
        "ph": "X",
        "ts": (e.ts_ns - base_ns) / 1e3,
        "dur": e.dur_ns / 1e3,
        "pid": 1,
        "tid": 1,
        "args": { "submission": e.submission },
    })
}

fn label_stats(label: &Arc<str>, a: &Accum) -> LabelStats {
    LabelStats {
        label: label.clone(),
        count: a.count,
        total_ns: a.total_ns,
        mean_ns: a.total_ns / a.count as f64,
        min_ns: a.min_ns,
        max_ns: a.max_ns,
        depth: a.first_depth,
        parent: a.parent.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    fn scope(label: &str, start_ns: f64, end_ns: f64, depth: u32) -> TimedScope {
        TimedScope::new(label, start_ns, end_ns, depth)
    }

    fn events(p: &Profiler) -> Vec<Value> {
        let doc: Value = serde_json::from_str(&p.chrome_trace_json()).expect("valid JSON");
        assert_eq!(doc["displayTimeUnit"], "ns");
        doc["traceEvents"].as_array().expect("array").clone()
    }

    fn f(v: &Value) -> f64 {
        v.as_f64().expect("number")
    }

    #[test]
    fn aggregation_is_exact() {
        let mut p = Profiler::new();
        p.record_submission(&[
            scope("a", 1000.0, 1100.0, 0),
            scope("b", 2000.0, 2050.0, 1),
            scope("a", 3000.0, 3300.0, 0),
        ]);
        p.record_submission(&[scope("a", 10.0, 210.0, 0)]);
        assert_eq!(p.submissions(), 2);
        let a = p.stats_for("a").unwrap();
        assert_eq!(
            a,
            LabelStats {
                label: "a".into(),
                count: 3,
                total_ns: 600.0,
                mean_ns: 200.0,
                min_ns: 100.0,
                max_ns: 300.0,
                depth: 0,
                parent: None,
            }
        );
        let b = p.stats_for("b").unwrap();
        assert_eq!((b.count, b.total_ns, b.min_ns, b.max_ns), (1, 50.0, 50.0, 50.0));
        // `b` starts inside the first `a` in time but sits at depth 1 after it ended: its
        // parent is the nearest earlier scope of smaller depth.
        assert_eq!((b.depth, b.parent.as_deref()), (1, Some("a")));
        assert_eq!(p.stats_for("missing"), None);
    }

    #[test]
    fn bad_scopes_are_dropped_or_clamped() {
        let mut p = Profiler::new();
        p.record_submission(&[
            scope("nan", f64::NAN, 5.0, 0),
            scope("inf", 0.0, f64::INFINITY, 0),
            scope("backwards", 50.0, 40.0, 0),
        ]);
        assert_eq!(p.stats_for("nan"), None);
        assert_eq!(p.stats_for("inf"), None);
        assert_eq!(p.stats_for("backwards").unwrap().total_ns, 0.0);
        assert_eq!(events(&p).len(), 1);
    }

    #[test]
    fn stats_sorted_by_total_then_label() {
        let mut p = Profiler::new();
        p.record_submission(&[
            scope("y", 0.0, 10.0, 0),
            scope("big", 0.0, 100.0, 0),
            scope("x", 0.0, 10.0, 0),
            scope("mid", 0.0, 50.0, 0),
        ]);
        let labels: Vec<String> = p.stats().iter().map(|s| s.label.to_string()).collect();
        assert_eq!(labels, ["big", "mid", "x", "y"]);
    }

    #[test]
    fn parents_follow_nesting() {
        let mut p = Profiler::new();
        // Given out of order, with a child starting at its parent's very timestamp.
        p.record_submission(&[
            scope("blur.inner", 20.0, 30.0, 2),
            scope("sharpen", 60.0, 90.0, 1),
            scope("frame", 0.0, 100.0, 0),
            scope("blur", 0.0, 50.0, 1),
            scope("next", 100.0, 120.0, 0),
            scope("next.child", 100.0, 110.0, 1),
        ]);
        let parent = |l: &str| p.stats_for(l).map(|s| (s.depth, s.parent.as_deref().map(str::to_owned)));
        assert_eq!(parent("frame"), Some((0, None)));
        assert_eq!(parent("blur"), Some((1, Some("frame".into()))));
        assert_eq!(parent("blur.inner"), Some((2, Some("blur".into()))));
        assert_eq!(parent("sharpen"), Some((1, Some("frame".into()))));
        assert_eq!(parent("next"), Some((0, None)));
        assert_eq!(parent("next.child"), Some((1, Some("next".into()))));
    }

    #[test]
    fn table_lists_labels_numbers_and_shares() {
        let mut p = Profiler::new();
        p.record_submission(&[scope("frame", 0.0, 2_000_000.0, 0), scope("blur", 0.0, 1_500_000.0, 1)]);
        p.record_submission(&[scope("frame", 0.0, 2_000_000.0, 0)]);
        let t = p.table();
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3, "{t}");
        assert!(lines[0].starts_with("label"), "{t}");
        assert!(lines[0].contains("mean µs") && lines[0].contains("share %"), "{t}");
        let frame = lines[1];
        assert!(frame.starts_with("frame "), "{t}");
        for n in ["2", "4.000", "2000.000", "100.0"] {
            assert!(frame.split_whitespace().any(|c| c == n), "{n} in {frame}");
        }
        let blur = lines[2];
        assert!(blur.starts_with("  blur"), "child indented: {t}");
        for n in ["1", "1.500", "1500.000", "37.5"] {
            assert!(blur.split_whitespace().any(|c| c == n), "{n} in {blur}");
        }
        // Columns line up: every row has the same length as the header.
        let len = |s: &str| s.chars().count();
        assert!(lines.iter().all(|l| len(l) == len(lines[0])), "{t}");
    }

    #[test]
    fn empty_profiler_exports_an_empty_trace_and_a_header() {
        let p = Profiler::default();
        assert!(events(&p).is_empty());
        assert_eq!(p.table().lines().count(), 1);
        assert!(p.stats().is_empty());
    }

    #[test]
    fn trace_json_has_every_event_with_the_expected_fields() {
        let mut p = Profiler::new();
        p.record_submission(&[scope("inner", 1500.0, 2500.0, 1), scope("outer", 1000.0, 3000.0, 0)]);
        let ev = events(&p);
        assert_eq!(ev.len(), 2);
        // Sorted by start, made relative to the first event, in µs.
        assert_eq!(ev[0]["name"], "outer");
        assert_eq!(f(&ev[0]["ts"]), 0.0);
        assert_eq!(f(&ev[0]["dur"]), 2.0);
        assert_eq!(ev[1]["name"], "inner");
        assert_eq!(f(&ev[1]["ts"]), 0.5);
        assert_eq!(f(&ev[1]["dur"]), 1.0);
        for e in &ev {
            assert_eq!(e["ph"], "X");
            assert_eq!(e["cat"], "gpu");
            assert_eq!(e["pid"], 1);
            assert_eq!(e["tid"], 1);
            assert_eq!(e["args"]["submission"], 0);
        }
    }

    #[test]
    fn ts_monotone_across_restarting_epochs() {
        let mut p = Profiler::new();
        p.record_submission(&[scope("a", 1_000_000.0, 1_004_000.0, 0), scope("b", 1_001_000.0, 1_002_000.0, 1)]);
        // Device epoch restarted: raw times are far before the previous submission.
        p.record_submission(&[scope("c", 500.0, 1500.0, 0), scope("d", 700.0, 900.0, 1)]);
        // Same epoch as the previous one with a real 8.5 µs gap, which is kept.
        p.record_submission(&[scope("e", 10_000.0, 11_000.0, 0)]);
        // Overlaps the previous submission in device time: moved after it.
        p.record_submission(&[scope("f", 10_500.0, 10_600.0, 0)]);

        let ev = events(&p);
        assert_eq!(ev.len(), 6);
        let ts: Vec<f64> = ev.iter().map(|e| f(&e["ts"])).collect();
        assert!(ts.windows(2).all(|w| w[0] <= w[1]), "{ts:?}");
        let end = |i: usize| ts[i] + f(&ev[i]["dur"]);
        // Submission 1 starts exactly where submission 0 ended (4 µs), keeping
        // its own inner offsets.
        assert_eq!(ts[2], 4.0);
        assert_eq!(ts[3], 4.2);
        assert_eq!(ts[4] - ts[2], 9.5);
        assert_eq!(ts[5], end(4));
        assert_eq!(ev[5]["args"]["submission"], 3);
    }

    #[test]
    fn trace_capacity_keeps_most_recent_events_but_stats_stay_complete() {
        let mut p = Profiler::with_trace_capacity(5);
        for k in 0..3 {
            let t = k as f64 * 1000.0;
            p.record_submission(&[
                scope("x", t, t + 10.0, 0),
                scope("y", t + 20.0, t + 30.0, 0),
                scope("z", t + 40.0, t + 50.0, 0),
            ]);
        }
        let ev = events(&p);
        assert_eq!(ev.len(), 5);
        let subs: Vec<u64> = ev.iter().map(|e| e["args"]["submission"].as_u64().unwrap()).collect();
        assert_eq!(subs, [1, 1, 2, 2, 2]);
        assert_eq!(ev[0]["name"], "y");
        assert_eq!(f(&ev[0]["ts"]), 0.0);
        assert_eq!(p.stats_for("x").unwrap().count, 3);

        // A single submission larger than the capacity keeps its latest scopes.
        let mut p = Profiler::with_trace_capacity(2);
        p.record_submission(&[
            scope("late", 30.0, 31.0, 0),
            scope("early", 10.0, 11.0, 0),
            scope("mid", 20.0, 21.0, 0),
        ]);
        let names: Vec<Value> = events(&p).iter().map(|e| e["name"].clone()).collect();
        assert_eq!(names, ["mid", "late"]);

        let mut p = Profiler::with_trace_capacity(0);
        p.record_submission(&[scope("x", 0.0, 1.0, 0)]);
        assert!(events(&p).is_empty());
        assert_eq!(p.stats_for("x").unwrap().count, 1);
    }

    #[test]
    fn labels_are_escaped() {
        let label = "say \"hi\" \\ back\\slash\n\ttab \u{1} ünï";
        let mut p = Profiler::new();
        p.record_submission(&[scope(label, 0.0, 1.0, 0)]);
        let ev = events(&p);
        assert_eq!(ev[0]["name"], label);
        // The table stays one line per label.
        assert_eq!(p.table().lines().count(), 2);
    }

    #[test]
    fn reset_forgets_everything_but_capacity() {
        let mut p = Profiler::with_trace_capacity(1);
        p.record_submission(&[scope("x", 0.0, 1.0, 0), scope("y", 1.0, 2.0, 0)]);
        p.reset();
        assert_eq!(p.submissions(), 0);
        assert!(p.stats().is_empty());
        assert!(events(&p).is_empty());
        p.record_submission(&[scope("x", 5.0, 6.0, 0), scope("y", 6.0, 7.0, 0)]);
        assert_eq!(events(&p).len(), 1);
    }

    fn scratch_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "engine-profile-{name}-{}-{}",
            std::process::id(),
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos())
        ));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn write_chrome_trace_renames_into_place() {
        let dir = scratch_dir("ok");
        let path = dir.join("trace.json");
        let mut p = Profiler::new();
        p.record_submission(&[scope("a \"q\"", 0.0, 1000.0, 0), scope("b", 100.0, 200.0, 1)]);
        p.write_chrome_trace(&path).unwrap();
        let written = fs::read_to_string(&path).unwrap();
        assert_eq!(written, p.chrome_trace_json());
        let entries: Vec<_> = fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(entries, ["trace.json"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn failed_write_chrome_trace_leaves_no_tmp() {
        let dir = scratch_dir("fail");
        // Renaming a file over a non-empty directory fails after the .tmp exists.
        let path = dir.join("trace.json");
        fs::create_dir_all(path.join("occupied")).unwrap();
        let mut p = Profiler::new();
        p.record_submission(&[scope("a", 0.0, 1.0, 0)]);
        assert!(p.write_chrome_trace(&path).is_err());
        assert!(!dir.join("trace.json.tmp").exists());
        assert!(p.write_chrome_trace(&dir.join("missing/trace.json")).is_err());
        fs::remove_dir_all(&dir).unwrap();
    }
}
