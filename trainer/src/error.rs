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
    /// Another error with what the caller was doing put before it and what is left after it (a
    /// training view's name; the checkpoint a failed run leaves intact; what to try), keeping its
    /// type: a lost device stays a device failure ([`Error::is_device`]).
    #[error("{prefix}{source}{suffix}")]
    Context {
        /// Put before the error's own message, e.g. `"training view t3 cam0: "`.
        prefix: String,
        /// The error itself.
        source: Box<Error>,
        /// Put after it, e.g. `"; the last good checkpoint, run/checkpoint.bin (iteration 200), is intact"`.
        suffix: String,
    },
    /// Writing a report or reading a JSON file the program wrote (the path names which).
    #[error("{what}: {source}")]
    Json {
        /// The file or report.
        what: String,
        /// What serde_json said.
        source: serde_json::Error,
    },
    /// The operating system refused something other than a file: a thread, a process.
    #[error("{what}: {source}")]
    System {
        /// What was being started.
        what: String,
        /// What the operating system said.
        source: std::io::Error,
    },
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

    /// An [`Error::Json`] for `what` (a path or a name).
    pub fn json(what: impl std::fmt::Display, source: serde_json::Error) -> Self {
        Error::Json { what: what.to_string(), source }
    }

    /// An [`Error::Input`] of `message`.
    pub fn input(message: impl Into<String>) -> Self {
        Error::Input(message.into())
    }

    /// The error with `prefix` put before its message and `suffix` after it, keeping its type
    /// ([`Error::Context`]).
    pub fn context(self, prefix: impl Into<String>, suffix: impl Into<String>) -> Self {
        Error::Context { prefix: prefix.into(), source: Box::new(self), suffix: suffix.into() }
    }

    /// The error with `at` (a timestep, a view) put before an input problem's message or an
    /// [`Error::Context`]'s prefix; the other typed errors keep their own message, which names
    /// its file or device already.
    pub fn at(self, at: impl std::fmt::Display) -> Self {
        match self {
            Error::Input(m) => Error::Input(format!("{at}: {m}")),
            Error::Avatar(avatar::AvatarError::Input(m)) => Error::Input(format!("{at}: {m}")),
            Error::Context { prefix, source, suffix } => {
                Error::Context { prefix: format!("{at}: {prefix}"), source, suffix }
            }
            other => other,
        }
    }

    /// Whether the GPU itself failed (device lost, out of memory, driver errors, a missing
    /// device feature): worth a retry on another device, not a fix of the input. An engine error
    /// about the caller's data (a bad weights file, a table of the wrong length) is not.
    pub fn is_device(&self) -> bool {
        match self {
            Error::Engine(e) | Error::Avatar(avatar::AvatarError::Gpu(e)) => !e.is_caller_input(),
            Error::Context { source, .. } => source.is_device(),
            Error::Play(e) => e.is_device(),
            _ => false,
        }
    }
}

/// A trainer library result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::Error;

    fn lost() -> engine::Error {
        engine::Error::Vk { what: "vkQueueSubmit".into(), result: engine::ash::vk::Result::ERROR_DEVICE_LOST }
    }

    /// The exit code follows the kind: a device failure stays one through every wrapper, and
    /// the engine's complaints about the caller's data are bad input.
    #[test]
    fn device_failures_stay_device_failures_and_caller_data_does_not() {
        assert!(Error::from(lost()).is_device());
        let wrapped = Error::from(lost()).context("", "; the last good checkpoint, run/checkpoint.bin, is intact");
        assert!(wrapped.is_device(), "{wrapped}");
        assert!(
            wrapped.to_string().starts_with("vkQueueSubmit failed: The logical device has been lost")
                && wrapped.to_string().ends_with("checkpoint.bin, is intact"),
            "{wrapped}"
        );
        assert!(Error::from(lost()).context("a: ", "").context("b: ", "").is_device());
        assert!(Error::Avatar(avatar::AvatarError::Gpu(lost())).is_device());
        let caller = engine::Error::Input { what: "TEXAVATARS_DEVICE_PROFILE".into(), problem: "unknown".into() };
        assert!(!Error::from(caller).is_device());
        let file = engine::Error::BadFile { path: "vgg16.safetensors".into(), problem: "corrupt".into() };
        assert!(!Error::from(file).context("LPIPS needs the VGG16 weights: ", "").is_device());
        assert!(!Error::input("bad").is_device());
        // `at` names the place of an input problem and leaves a typed error's type alone.
        assert!(Error::from(lost()).at("frame 3").is_device());
        assert_eq!(Error::input("no such camera").at("frame 3").to_string(), "frame 3: no such camera");
        let io = || Error::io("view.png", std::io::Error::from(std::io::ErrorKind::NotFound));
        let named = io().context("training view t1: ", "").at("iteration 7");
        assert!(named.to_string().starts_with("iteration 7: training view t1: view.png: "), "{named}");
        assert!(matches!(&named, Error::Context { source, .. } if matches!(**source, Error::Io { .. })));
    }
}
