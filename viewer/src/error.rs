//! The viewer's errors, each with the exit code `texavatars view` ends with.

use std::path::PathBuf;

/// Result alias of the viewer.
pub type Result<T, E = ViewError> = std::result::Result<T, E>;

/// Everything `texavatars view` can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// No window system to open a window on (exit code 4).
    #[error("no display: {0}")]
    NoDisplay(String),
    /// The window system is there but the engine's device cannot present to it (exit code 5).
    #[error("{0}")]
    Present(String),
    /// A file or argument the viewer cannot take (exit code 1).
    #[error("{0}")]
    Input(String),
    /// The driving sequence or FLAME model (the runtime's loaders; exit code 1, or 3 when the
    /// GPU failed).
    #[error(transparent)]
    Play(#[from] avatar::play::PlayError),
    /// The avatar runtime refused a frame (exit code 1).
    #[error(transparent)]
    Avatar(#[from] avatar::AvatarError),
    /// The GPU or driver failed (exit code 3, as for every command).
    #[error("{0}")]
    Engine(engine::Error),
    /// The window system failed after the window opened (exit code 1).
    #[error("window system: {0}")]
    Window(String),
    /// The UI renderer failed (exit code 3).
    #[error("UI renderer: {0}")]
    Overlay(String),
    /// Writing an output file failed (exit code 1).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The failure.
        source: std::io::Error,
    },
}

impl From<engine::Error> for ViewError {
    fn from(e: engine::Error) -> Self {
        match e {
            engine::Error::Present(m) => ViewError::Present(format!("cannot present to the window: {m}")),
            other => ViewError::Engine(other),
        }
    }
}

impl ViewError {
    /// The process exit code for this error (documented in `texavatars view --help`).
    pub fn exit_code(&self) -> u8 {
        match self {
            ViewError::NoDisplay(_) => 4,
            ViewError::Present(_) => 5,
            ViewError::Engine(e) | ViewError::Avatar(avatar::AvatarError::Gpu(e)) if !e.is_caller_input() => 3,
            ViewError::Overlay(_) => 3,
            ViewError::Play(e) if e.is_device() => 3,
            _ => 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_of_failure_has_its_exit_code() {
        let present = ViewError::from(engine::Error::Present("no surface format".into()));
        assert_eq!(present.exit_code(), 5);
        assert_eq!(present.to_string(), "cannot present to the window: no surface format");
        assert_eq!(ViewError::NoDisplay("x".into()).exit_code(), 4);
        assert_eq!(ViewError::from(engine::Error::NoDevice("none".into())).exit_code(), 3);
        assert_eq!(ViewError::Input("bad".into()).exit_code(), 1);
        let caller = || engine::Error::Input { what: "a table".into(), problem: "too short".into() };
        assert_eq!(ViewError::from(caller()).exit_code(), 1, "the caller's data, not the GPU");
        assert_eq!(ViewError::Avatar(avatar::AvatarError::Gpu(caller())).exit_code(), 1);
        let gpu = avatar::AvatarError::Gpu(engine::Error::NoDevice("lost".into()));
        assert_eq!(ViewError::from(avatar::play::PlayError::Avatar(gpu)).exit_code(), 3);
        assert_eq!(ViewError::from(avatar::play::PlayError::NoCameras).exit_code(), 1);
    }
}
