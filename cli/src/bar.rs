//! The progress bar of every long command: elapsed, bar, position, message, rate, ETA on
//! stderr (indicatif hides it when stderr is not a terminal), fed by the library's
//! [`texavatars::progress::Progress`] reports.

use indicatif::{ProgressBar, ProgressStyle};
use texavatars::progress::Progress;
use texavatars::run::{RunEvent, RunReport};

/// A bar of `len` steps; `show = false`: hidden.
pub fn progress_bar(len: u64, show: bool) -> ProgressBar {
    let bar = if show { ProgressBar::new(len) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{wide_bar}] {pos}/{len} {msg} {per_sec} ETA {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar
}

/// A bar drawn from a library call's progress reports; cleared when dropped.
#[derive(Debug)]
pub struct Bar(pub ProgressBar);

impl Bar {
    /// A visible bar (hidden when stderr is not a terminal), or a hidden one.
    pub fn new(show: bool) -> Self {
        Bar(progress_bar(0, show))
    }
}

impl Progress for Bar {
    fn start(&mut self, total: u64) {
        self.0.set_length(total);
        self.0.set_position(0);
    }

    fn stage(&mut self, what: &str) {
        self.0.set_message(what.to_string());
    }

    fn note(&mut self, text: &str) {
        self.0.suspend(|| eprintln!("warning: {text}"));
    }

    fn advance(&mut self, steps: u64) {
        self.0.inc(steps);
    }
}

/// A run's events on stderr, above the bar.
impl RunReport for Bar {
    fn event(&mut self, event: RunEvent<'_>) {
        self.0.suspend(|| eprintln!("{event}"));
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}
