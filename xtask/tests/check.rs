//! `cargo xtask shaders --check` on a copy of the workspace's shaders: a binding renamed in GLSL
//! makes the generated kernel module stale, and the check says which kernel and binding.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root, from the manifest directory cargo gives the test when it runs it (the
/// compile-time one may name another checkout whose build the shared target directory reused).
fn workspace() -> PathBuf {
    let manifest =
        std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(|| env!("CARGO_MANIFEST_DIR").into(), PathBuf::from);
    manifest.parent().expect("xtask is one level below the root").to_path_buf()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for item in std::fs::read_dir(from).unwrap() {
        let item = item.unwrap();
        let target = to.join(item.file_name());
        if item.file_type().unwrap().is_dir() {
            copy_dir(&item.path(), &target);
        } else {
            std::fs::copy(item.path(), &target).unwrap();
        }
    }
}

/// A temporary root with glsl/, spirv/ and the generated module copied from the workspace.
fn scratch_root(tag: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("xtask-check-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    copy_dir(&workspace().join("glsl"), &root.join("glsl"));
    copy_dir(&workspace().join("spirv"), &root.join("spirv"));
    let module = Path::new("engine/src/kernels/generated.rs");
    std::fs::create_dir_all(root.join(module.parent().unwrap())).unwrap();
    std::fs::copy(workspace().join(module), root.join(module)).unwrap();
    root
}

fn check(root: &Path) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["shaders", "--check", "--root"])
        .arg(root)
        .output()
        .expect("xtask runs");
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout))
}

#[test]
fn the_committed_files_are_current_and_a_renamed_binding_is_named() {
    let root = scratch_root("rename");
    let (ok, text) = check(&root);
    assert!(ok, "the workspace's generated files should be current:\n{text}");

    let scan = root.join("glsl/scan.comp");
    let source = std::fs::read_to_string(&scan).unwrap();
    let renamed = source.replace("buffer Src {", "buffer Source {");
    assert_ne!(source, renamed, "glsl/scan.comp declares `buffer Src {{`");
    std::fs::write(&scan, renamed).unwrap();

    let (ok, text) = check(&root);
    assert!(!ok, "a renamed binding must fail the check:\n{text}");
    assert!(
        text.contains(r#"kernel "scan_reduce": binding "Src" is missing (the shader now has "Source")"#),
        "the check should name the kernel and both binding names:\n{text}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_flag_changed_in_the_source_makes_header_and_module_stale() {
    let root = scratch_root("flag");
    let flags = root.join("glsl/flags.toml");
    let text = std::fs::read_to_string(&flags).unwrap();
    std::fs::write(
        &flags,
        text.replace("name = \"FLAG_SCALE_IN\", value = 16", "name = \"FLAG_SCALE_IN\", value = 256"),
    )
    .unwrap();
    let (ok, text) = check(&root);
    assert!(!ok, "{text}");
    assert!(text.contains("glsl/include/flags_nn.glsl"), "{text}");
    assert!(text.contains("NN_FLAG_SCALE_IN"), "{text}");
    std::fs::remove_dir_all(&root).unwrap();
}
