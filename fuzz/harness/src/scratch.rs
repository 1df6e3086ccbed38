//! A scratch folder per process for the readers that take a path only: the input is written
//! there and read back through the reader's own entry. One fuzz process runs one input at a
//! time, so the same file name is reused.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The process's scratch folder (`<temp>/texavatars-fuzz-<pid>`), made on first use.
pub fn dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("texavatars-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("scratch folder in the temporary directory");
        d
    })
}

/// `bytes` written to `name` in the scratch folder (or its subfolder), and the file's path.
pub fn file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir().join(name);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).expect("scratch subfolder");
    }
    std::fs::write(&path, bytes).expect("scratch file written");
    path
}
