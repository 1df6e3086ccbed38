//! Dataset problems. Every variant names the file it is about; the loader collects them
//! all into [`DatasetErrors`] instead of stopping at the first.

use std::fmt;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DatasetError {
    #[error("{path}: missing (referenced by {referenced_by})", path = .path.display())]
    Missing { path: PathBuf, referenced_by: String },
    #[error("{path}: cannot read: {message}", path = .path.display())]
    Unreadable { path: PathBuf, message: String },
    #[error("{path}: cannot write: {message}", path = .path.display())]
    Write { path: PathBuf, message: String },
    #[error("{path}: invalid manifest: {message}", path = .path.display())]
    Manifest { path: PathBuf, message: String },
    #[error("{path}: unsupported dataset version {found} (this build reads version {supported})", path = .path.display())]
    UnsupportedVersion { path: PathBuf, found: String, supported: u32 },
    #[error("{path}: not a valid OBJ mesh: {message}", path = .path.display())]
    BadMesh { path: PathBuf, message: String },
    #[error("{path}: has {found} vertices but the template has {expected}", path = .path.display())]
    VertexCount { path: PathBuf, found: usize, expected: usize },
    #[error("{path}: faces differ from the template's (frame meshes must share its topology and vertex order)", path = .path.display())]
    Topology { path: PathBuf },
    #[error("{path}: no texture coordinates (the template needs `vt` and `f v/vt` on every face corner)", path = .path.display())]
    MissingUvs { path: PathBuf },
    #[error("{path}: non-finite value in {what}", path = .path.display())]
    NonFinite { path: PathBuf, what: String },
    #[error("{path}: camera {camera}: world_to_camera is not invertible ({reason})", path = .path.display())]
    Extrinsics { path: PathBuf, camera: String, reason: String },
    #[error("{path}: camera {camera}: {problem}", path = .path.display())]
    BadCamera { path: PathBuf, camera: String, problem: String },
    #[error("{path}: not a readable PNG: {message}", path = .path.display())]
    BadImage { path: PathBuf, message: String },
    #[error("{path}: image is {found_w}x{found_h} but camera {camera} is {expected_w}x{expected_h}", path = .path.display())]
    ImageSize { path: PathBuf, camera: String, found_w: u32, found_h: u32, expected_w: u32, expected_h: u32 },
    #[error("{path}: frame {timestep}: {problem}", path = .path.display())]
    BadFrame { path: PathBuf, timestep: u32, problem: String },
    #[error("{path}: split {split}: unknown {kind} {member}", path = .path.display())]
    UnknownSplitMember { path: PathBuf, split: String, kind: String, member: String },
}

/// All problems found in one dataset.
#[derive(Debug, PartialEq)]
pub struct DatasetErrors {
    pub dir: PathBuf,
    pub errors: Vec<DatasetError>,
}

impl fmt::Display for DatasetErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.errors.len();
        write!(f, "{n} problem{} in dataset {}:", if n == 1 { "" } else { "s" }, self.dir.display())?;
        for e in &self.errors {
            write!(f, "\n  - {e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for DatasetErrors {}
