//! `scripts/install_capi.sh` into a scratch prefix (with `--lib`, the library this build made,
//! so only the script's `cargo build` step is left out): the library carries its SONAME, the
//! symlinks resolve it, `pkg-config` gives the flags, and a C program built with only those
//! flags records the SONAME, starts and reads the same `txav_version` as Rust does. No GPU is
//! used.

mod common;

use std::path::Path;
use std::process::Command;

fn run(command: &mut Command) -> String {
    let out = command.output().unwrap_or_else(|e| panic!("{command:?}: {e}"));
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{command:?} failed:\n{stdout}\n{stderr}");
    stdout.into_owned()
}

fn link_target(path: &Path) -> String {
    std::fs::read_link(path)
        .unwrap_or_else(|e| panic!("{} is not a symlink: {e}", path.display()))
        .display()
        .to_string()
}

#[test]
fn the_installed_library_has_a_soname_symlinks_a_header_and_a_pkg_config_file() {
    let dir = common::scratch("install");
    let prefix = dir.join("prefix");
    common::install(&prefix);
    let (version, major) = (env!("CARGO_PKG_VERSION"), env!("CARGO_PKG_VERSION_MAJOR"));
    let (lib, soname) = (prefix.join("lib"), format!("libtexavatars_capi.so.{major}"));

    let real = lib.join(format!("libtexavatars_capi.so.{version}"));
    assert!(real.is_file() && !real.is_symlink(), "{} is not the installed file", real.display());
    assert_eq!(link_target(&lib.join(&soname)), format!("libtexavatars_capi.so.{version}"));
    assert_eq!(link_target(&lib.join("libtexavatars_capi.so")), soname);
    let dynamic = run(Command::new("readelf").arg("-d").arg(&real));
    assert!(dynamic.contains(&format!("Library soname: [{soname}]")), "no SONAME {soname}:\n{dynamic}");
    let header = Path::new(env!("CARGO_MANIFEST_DIR")).join("include/texavatars.h");
    assert_eq!(std::fs::read(prefix.join("include/texavatars.h")).unwrap(), std::fs::read(header).unwrap());

    let pkg_config = |args: &[&str]| {
        run(Command::new("pkg-config")
            .args(args)
            .env("PKG_CONFIG_PATH", lib.join("pkgconfig"))
            .env_remove("PKG_CONFIG_LIBDIR"))
        .trim()
        .to_string()
    };
    assert_eq!(pkg_config(&["--modversion", "texavatars"]), version);
    let flags = pkg_config(&["--cflags", "--libs", "texavatars"]);
    let words: Vec<&str> = flags.split_whitespace().collect();
    for expected in
        [format!("-I{}", prefix.join("include").display()), format!("-L{}", lib.display()), "-ltexavatars_capi".into()]
    {
        assert!(words.contains(&expected.as_str()), "{expected} not in `pkg-config --cflags --libs`: {flags}");
    }

    let (source, program) = (dir.join("version.c"), dir.join("version"));
    std::fs::write(
        &source,
        "#include <stdio.h>\n#include <texavatars.h>\n\
         int main(void) { uint32_t v = txav_version();\n\
         printf(\"%u.%u.%u\\n\", v >> 22, (v >> 12) & 0x3ffu, v & 0xfffu); return 0; }\n",
    )
    .unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    run(Command::new(cc)
        .args(["-std=c99", "-Wall", "-Werror", "-o"])
        .arg(&program)
        .arg(&source)
        .args(words)
        .arg(format!("-Wl,-rpath,{}", lib.display())));
    let needed = run(Command::new("readelf").arg("-d").arg(&program));
    assert!(needed.contains(&format!("Shared library: [{soname}]")), "the program does not need {soname}:\n{needed}");
    assert_eq!(run(&mut Command::new(&program)).trim(), version);
    let v = texavatars_capi::txav_version();
    assert_eq!(format!("{}.{}.{}", v >> 22, (v >> 12) & 0x3ff, v & 0xfff), version);
    let _ = std::fs::remove_dir_all(&dir);
}
