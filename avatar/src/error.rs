//! Why an avatar could not be written, read or rendered. Every variant says what was wrong
//! and where (the file, the tensor or metadata field, the input), so a caller can tell a
//! lost device ([`AvatarError::Gpu`]) from bad input.

/// See the module docs.
#[derive(Debug, thiserror::Error)]
pub enum AvatarError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a safetensors file, or a truncated or damaged one.
    #[error("{path}: not a readable avatar file ({message})")]
    Malformed {
        /// The file.
        path: String,
        /// What the safetensors reader or the checksum found.
        message: String,
    },
    /// Written in another format version.
    #[error("{path}: avatar format version {found}; this build reads version {supported}")]
    Version {
        /// The file.
        path: String,
        /// The file's version (as written).
        found: String,
        /// The version this build reads.
        supported: u32,
    },
    /// A tensor is missing, unexpected, or of the wrong type, shape or values.
    #[error("{path}: tensor `{name}`: {message}")]
    Tensor {
        /// The file.
        path: String,
        /// The tensor.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A metadata field is missing or wrong.
    #[error("{path}: metadata field `{field}`: {message}")]
    Field {
        /// The file.
        path: String,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A frame's input (mesh, code, camera) or a renderer size the avatar cannot take;
    /// nothing was recorded.
    #[error("{0}")]
    Input(String),
    /// The device refused (out of memory, lost device, a missing feature).
    #[error(transparent)]
    Gpu(#[from] engine::Error),
}

/// Results of this crate.
pub type Result<T> = std::result::Result<T, AvatarError>;
