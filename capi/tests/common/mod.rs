//! What the C-side tests share: the library this build made, installed as a host would get it
//! (the test binaries each use part of it).

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// `libtexavatars_capi.so` of this build (cargo puts the cdylib next to the test binaries'
/// directory, `deps/`, or in it).
pub fn built_library() -> PathBuf {
    let deps = std::env::current_exe().unwrap().parent().unwrap().to_path_buf();
    [deps.clone(), deps.parent().unwrap().to_path_buf()]
        .into_iter()
        .map(|dir| dir.join("libtexavatars_capi.so"))
        .find(|lib| lib.exists())
        .unwrap_or_else(|| panic!("libtexavatars_capi.so is not next to {} or in its parent", deps.display()))
}

/// Installs the built library under `prefix` with `scripts/install_capi.sh --lib`: the library
/// this `cargo test` built and the other tests load. (The script's own `cargo build` would
/// rebuild it without the dev-dependencies' features, over that same file.)
pub fn install(prefix: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let run = Command::new("bash")
        .arg(root.join("scripts/install_capi.sh"))
        .arg("--lib")
        .arg(built_library())
        .arg(prefix)
        .env_remove("DESTDIR")
        .output()
        .expect("running bash scripts/install_capi.sh");
    assert!(
        run.status.success(),
        "install_capi.sh failed:\n{}\n{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
}

/// A fresh scratch directory named for this test binary and process.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("texavatars-capi-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
