//! Crash-safe file writes.
//!
//! Every file the crate writes goes through [`write_atomic`]: the bytes land in a temporary
//! file in the destination's own directory (same file system, so the rename is atomic) and
//! only a complete file is renamed over the destination. A failure part-way leaves the old
//! file, if any, untouched. Data is not fsync'ed: this guards against errors and kills, not
//! against power loss, which is the trade-off the dataset writer wants for hundreds of PNGs.

use std::io::{self, Write};
use std::path::Path;

/// Writes `bytes` to `path` through a temporary sibling and a rename; creates parent folders.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)?;
    let name = path.file_name().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"))?;
    // The pid and a per-process counter keep concurrent writers (threads or processes)
    // from sharing a temporary file.
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{}.tmp-{}-{n}", name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.flush()?;
        drop(file);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
