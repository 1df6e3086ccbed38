//! Every flag bit a GLSL file defines is generated from glsl/flags.toml and equals the Rust
//! constant of the same name in `engine::kernels::generated` (family prefix in front: the nn and
//! GEMM families reuse names for different bits).

use std::path::{Path, PathBuf};

use engine::kernels::generated::{self, FLAGS};

/// `(file relative to glsl/, name, value)` of every `const uint NAME = Nu;` and `#define NAME N`
/// whose name marks it as a flag bit.
fn glsl_flag_definitions() -> Vec<(String, String, u32)> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for item in std::fs::read_dir(dir).unwrap() {
            let path = item.unwrap().path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "glsl" || e == "comp") {
                out.push(path);
            }
        }
    }
    let glsl = Path::new(env!("CARGO_MANIFEST_DIR")).join("../glsl");
    let mut files = Vec::new();
    walk(&glsl, &mut files);
    let is_flag = |name: &str| name.starts_with("FLAG_") || name.starts_with("PERC_") || name.contains("_FLAG_");
    let mut found = Vec::new();
    for file in files {
        let shown = file.strip_prefix(&glsl).unwrap().to_string_lossy().replace('\\', "/");
        for line in std::fs::read_to_string(&file).unwrap().lines() {
            let line = line.trim();
            let parsed = if let Some(rest) = line.strip_prefix("const uint ") {
                rest.split_once('=')
                    .map(|(name, value)| (name.trim(), value.trim().trim_end_matches(';').trim_end_matches('u')))
            } else if let Some(rest) = line.strip_prefix("#define ") {
                rest.split_once(char::is_whitespace).map(|(name, value)| (name, value.trim().trim_end_matches('u')))
            } else {
                None
            };
            let Some((name, value)) = parsed.filter(|(name, _)| is_flag(name)) else {
                continue;
            };
            let value =
                value.parse().unwrap_or_else(|_| panic!("glsl/{shown}: flag {name} = {value:?} is not a number"));
            found.push((shown.clone(), name.to_owned(), value));
        }
    }
    found
}

#[test]
fn every_glsl_flag_is_generated_and_equals_its_rust_twin() {
    let defined = glsl_flag_definitions();
    assert!(!defined.is_empty(), "no flags found under glsl/");
    for (file, name, value) in &defined {
        let header = file.strip_prefix("include/").unwrap_or(file);
        let twin = FLAGS.iter().find(|(h, n, _)| *h == header && n == name);
        let Some(&(_, _, rust)) = twin else {
            panic!(
                "glsl/{file} defines {name} = {value} by hand; add it to glsl/flags.toml and run `cargo xtask shaders`"
            );
        };
        assert_eq!(
            rust, *value,
            "glsl/{file}: {name} is {value} in GLSL but {rust} in Rust (run `cargo xtask shaders`)"
        );
    }
    for (header, name, _) in FLAGS {
        assert!(
            defined.iter().any(|(file, n, _)| file == &format!("include/{header}") && n == name),
            "{name} is generated for glsl/include/{header} but not defined there (run `cargo xtask shaders`)"
        );
    }
}

#[test]
fn the_families_keep_their_own_bits() {
    // The bits the SPIR-V tests, unchanged by moving them into one source.
    assert_eq!(generated::NN_FLAG_SCALE_IN, 16);
    assert_eq!(generated::NN_FLAG_THREAD_PER_CHANNEL, 64);
    assert_eq!(generated::GEMM_FLAG_SCALE_OUT, 64);
    assert_eq!(generated::GEMM_FLAG_SCALE_IN, 128);
    assert_eq!(generated::PERC_GRAD, 4);
}
