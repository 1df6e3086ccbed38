//! Progress of the libraries' long calls (playback here; training, evaluation and rendering in
//! the trainer, which re-exports this module), reported to the caller: the CLI draws it as a
//! bar, an embedding program may log it or ignore it. The libraries themselves never print.

/// Receives progress reports. Every method has a no-op default.
pub trait Progress {
    /// Work of `total` steps starts (or restarts, at step 0).
    fn start(&mut self, _total: u64) {}
    /// What is being done now (e.g. `"warm-up"`, `"images"`).
    fn stage(&mut self, _what: &str) {}
    /// `steps` more steps are done.
    fn advance(&mut self, _steps: u64) {}
    /// Something the user should know that is not an error (e.g. a damaged checkpoint was
    /// passed over for the one before it).
    fn note(&mut self, _text: &str) {}
}

/// Reports nowhere.
#[derive(Debug, Default, Clone, Copy)]
pub struct Silent;

impl Progress for Silent {}
