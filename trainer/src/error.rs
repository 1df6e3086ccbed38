//! The trainer library's error: what went wrong, typed by where it came from, so a caller can
//! tell a lost device or a driver failure ([`Error::Engine`]) from a damaged file or a request
//! the data cannot satisfy ([`Error::Input`]), and retry, report or fix accordingly.

use std::path::PathBuf;

/// Everything a trainer library call can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The GPU or its driver: device lost, out of memory, a missing feature or limit, a
    /// failed submission.
    #[error(transparent)]
    Engine(#[from] engine::Error),
    /// The avatar runtime refused a file or a frame.
    #[error(transparent)]
    Avatar(#[from] avatar::AvatarError),
    /// A dataset did not load (every problem found, each naming its file).
    #[error(transparent)]
    Dataset(#[from] data::dataset::DatasetErrors),
    /// Writing a dataset failed.
    #[error(transparent)]
    DatasetWrite(#[from] data::dataset::DatasetError),
    /// An import or a FLAME-parameter file.
    #[error(transparent)]
    Import(#[from] data::import::ImportError),
    /// A model configuration the decoders cannot be built from.
    #[error(transparent)]
    Config(#[from] avatar::model::ConfigError),
    /// A timestep or camera the dataset does not have.
    #[error(transparent)]
    NotFound(#[from] data::dataset::NotFound),
    /// A PNG that could not be encoded or decoded.
    #[error(transparent)]
    Png(#[from] data::dataset::PngError),
    /// A FLAME model file.
    #[error(transparent)]
    Flame(#[from] data::flame::FlameError),
    /// A driving sequence, timestep list or playback request (the avatar runtime's).
    #[error(transparent)]
    Play(#[from] avatar::play::PlayError),
    /// A checkpoint file: missing, truncated, corrupt or of another format.
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    /// A run directory's checkpoint refused by the resume policy ([`crate::run::resume`]).
    #[error(transparent)]
    Resume(#[from] crate::run::ResumeError),
    /// Reading or writing a file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Training went non-finite; the message says where it appeared first (loss term,
    /// parameter, gradient) and what to try.
    #[error("{0}")]
    NonFinite(String),
    /// Bad input: a request the data cannot satisfy (an unknown timestep or camera, a
    /// configuration or checkpoint that does not fit, a damaged run directory), named in the
    /// message.
    #[error("{0}")]
    Input(String),
}

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }

    /// The error with `at` (a timestep, a view) put before an input problem's message; the
    /// typed errors keep their own message, which names its file or device already.
    pub fn at(self, at: impl std::fmt::Display) -> Self {
        match self {
            Error::Input(m) => Error::Input(format!("{at}: {m}")),
            Error::Avatar(avatar::AvatarError::Input(m)) => Error::Input(format!("{at}: {m}")),
            other => other,
        }
    }

    /// Whether the GPU itself failed (device lost, out of memory, driver errors): worth a
    /// retry on another device, not a fix of the input.
    pub fn is_device(&self) -> bool {
        match self {
            Error::Engine(_) | Error::Avatar(avatar::AvatarError::Gpu(_)) => true,
            Error::Play(e) => e.is_device(),
            _ => false,
        }
    }
}

impl From<String> for Error {
    fn from(message: String) -> Self {
        Error::Input(message)
    }
}

impl From<&str> for Error {
    fn from(message: &str) -> Self {
        Error::Input(message.to_string())
    }
}

/// A trainer library result.
pub type Result<T, E = Error> = std::result::Result<T, E>;
