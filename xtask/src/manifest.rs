//! The shader manifest, `glsl/shaders.toml`.
//!
//! Format: an array of `[[shader]]` tables; each one is one SPIR-V module,
//! `spirv/<name>.spv`, compiled from `glsl/<source>` with the given defines.
//!
//! ```toml
//! [[shader]]
//! name = "scan_reduce"          # [a-z0-9_]+, unique; output is spirv/scan_reduce.spv
//! source = "scan.comp"          # relative to glsl/ (forward slashes, no `..`)
//! defines = { SCAN_PASS = "1" } # optional; values are strings ("" for a bare #define)
//! push_constants = "ScanParams" # optional: the generated push-constant struct's name
//! ```
//!
//! The generated push-constant struct is named after the GLSL block's type name; where defines
//! give one block name two layouts, `push_constants` names the struct of the entries whose
//! layout differs (xtask refuses one name with two layouts).
//!
//! Rules (checked by [`Manifest::load`], errors name the offending entry):
//! * only the keys `shader` (top level) and `name`, `source`, `defines`,
//!   `push_constants` (per entry) are allowed;
//! * `push_constants` is a Rust type name (`[A-Z][A-Za-z0-9]*`);
//! * `name` matches `[a-z0-9_]+` and is unique;
//! * `source` is a relative path inside `glsl/` naming an existing file;
//! * each define name is a GLSL identifier (`[A-Za-z_][A-Za-z0-9_]*`) that
//!   does not start with `GL_` and does not contain `__` (both reserved by
//!   GLSL); values contain no newline.
//!
//! Every entry is compiled as a compute shader (entry point `main`, the
//! source must start with `#version`) for Vulkan 1.1 / SPIR-V 1.3, without
//! spirv-opt (see `compile::OPTIMIZATION`), warnings as errors.
//! `#include "x.glsl"` (or `<x.glsl>`) resolves relative to the including
//! file first, then `glsl/include/`; no `#extension` line is needed. Use
//! `#ifndef` guards in headers included more than once.

use std::collections::{BTreeMap, HashSet};
use std::path::{Component, Path};

use serde::Deserialize;

/// The parsed, validated manifest.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    #[serde(default, rename = "shader")]
    pub shaders: Vec<Entry>,
}

/// One `[[shader]]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    pub name: String,
    pub source: String,
    /// Sorted, so the order defines are passed to the compiler is stable.
    #[serde(default)]
    pub defines: BTreeMap<String, String>,
    /// The generated push-constant struct's name, instead of the GLSL block's.
    #[serde(default)]
    pub push_constants: Option<String>,
}

impl Manifest {
    /// Reads and validates `<glsl_dir>/shaders.toml`. `shown` is the path to
    /// print in errors (e.g. `glsl/shaders.toml`).
    pub fn load(glsl_dir: &Path, shown: &str) -> Result<Self, String> {
        let path = glsl_dir.join("shaders.toml");
        let text = std::fs::read_to_string(&path).map_err(|e| format!("{shown}: {e}"))?;
        let manifest = Self::parse(&text).map_err(|e| format!("{shown}: {e}"))?;
        manifest.check_sources(glsl_dir).map_err(|e| format!("{shown}: {e}"))?;
        Ok(manifest)
    }

    /// Parses and validates everything that does not need the filesystem.
    pub fn parse(text: &str) -> Result<Self, String> {
        let manifest: Manifest = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut seen = HashSet::new();
        for (i, entry) in manifest.shaders.iter().enumerate() {
            let at = entry.describe(i);
            if !valid_name(&entry.name) {
                return Err(format!("{at}: name must match [a-z0-9_]+"));
            }
            if !seen.insert(entry.name.as_str()) {
                return Err(format!("{at}: duplicate name"));
            }
            validate_source(&entry.source).map_err(|e| format!("{at}: source {e}"))?;
            if let Some(name) = &entry.push_constants {
                let mut bytes = name.bytes();
                let ok =
                    bytes.next().is_some_and(|b| b.is_ascii_uppercase()) && bytes.all(|b| b.is_ascii_alphanumeric());
                if !ok {
                    return Err(format!("{at}: push_constants must be a Rust type name ([A-Z][A-Za-z0-9]*)"));
                }
            }
            for (key, value) in &entry.defines {
                validate_define(key, value).map_err(|e| format!("{at}: define {key:?} {e}"))?;
            }
        }
        Ok(manifest)
    }

    /// Checks that every `source` exists (as a file) under `glsl_dir`.
    pub fn check_sources(&self, glsl_dir: &Path) -> Result<(), String> {
        for (i, entry) in self.shaders.iter().enumerate() {
            if !glsl_dir.join(&entry.source).is_file() {
                return Err(format!("{}: source glsl/{} does not exist", entry.describe(i), entry.source));
            }
        }
        Ok(())
    }
}

impl Entry {
    /// `[[shader]] #3 "scan_reduce"`, for error messages (1-based index).
    fn describe(&self, index: usize) -> String {
        format!("[[shader]] #{} {:?}", index + 1, self.name)
    }
}

fn valid_name(name: &str) -> bool {
    !name.is_empty() && name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
}

fn validate_source(source: &str) -> Result<(), String> {
    if source.is_empty() {
        return Err("is empty".into());
    }
    if source.contains('\\') {
        return Err(format!("{source:?} must use forward slashes"));
    }
    let path = Path::new(source);
    if !path.components().all(|c| matches!(c, Component::Normal(_))) {
        return Err(format!("{source:?} must be a plain relative path inside glsl/ (no leading /, `.` or `..`)"));
    }
    Ok(())
}

fn validate_define(key: &str, value: &str) -> Result<(), String> {
    let mut bytes = key.bytes();
    let first_ok = bytes.next().is_some_and(|b| b.is_ascii_alphabetic() || b == b'_');
    if !first_ok || !bytes.all(|b| b.is_ascii_alphanumeric() || b == b'_') {
        return Err("is not a GLSL identifier".into());
    }
    if key.starts_with("GL_") || key.contains("__") {
        return Err("uses a reserved name (GL_ prefix or `__`)".into());
    }
    if value.contains(['\n', '\r', '\0']) {
        return Err("value must not contain a newline or NUL".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
        # comment
        [[shader]]
        name = "scan_reduce"
        source = "scan.comp"
        defines = { SCAN_PASS = "1", BARE = "" }

        [[shader]]
        name = "blit"
        source = "sub/blit.comp"
    "#;

    #[test]
    fn parses_good_manifest() {
        let m = Manifest::parse(GOOD).unwrap();
        assert_eq!(m.shaders.len(), 2);
        assert_eq!(m.shaders[0].name, "scan_reduce");
        assert_eq!(m.shaders[0].defines["SCAN_PASS"], "1");
        assert_eq!(m.shaders[0].defines["BARE"], "");
        assert!(m.shaders[1].defines.is_empty());
        // Defines come out sorted regardless of manifest order.
        let keys: Vec<_> = m.shaders[0].defines.keys().collect();
        assert_eq!(keys, ["BARE", "SCAN_PASS"]);
    }

    #[test]
    fn empty_manifest_is_fine() {
        assert!(Manifest::parse("").unwrap().shaders.is_empty());
    }

    /// Asserts `text` is refused with a message holding every one of `needles`.
    fn refused(text: &str, needles: &[&str]) {
        let e = Manifest::parse(text).unwrap_err();
        assert!(needles.iter().all(|n| e.contains(n)), "{text:?}: {e}");
    }

    #[test]
    fn rejects_unknown_keys() {
        refused("[[shader]]\nname = \"a\"\nsource = \"a.comp\"\nstage = \"vert\"\n", &["unknown field `stage`"]);
        refused("version = 1\n", &["unknown field `version`"]);
    }

    #[test]
    fn rejects_missing_fields() {
        refused("[[shader]]\nname = \"a\"\n", &["missing field `source`"]);
    }

    #[test]
    fn rejects_bad_and_duplicate_names() {
        refused("[[shader]]\nname = \"Scan\"\nsource = \"a.comp\"\n", &["#1 \"Scan\"", "[a-z0-9_]+"]);
        refused("[[shader]]\nname = \"\"\nsource = \"a.comp\"\n", &["[a-z0-9_]+"]);
        refused(
            "[[shader]]\nname = \"a\"\nsource = \"a.comp\"\n\
             [[shader]]\nname = \"a\"\nsource = \"b.comp\"\n",
            &["#2 \"a\"", "duplicate"],
        );
    }

    #[test]
    fn rejects_bad_sources() {
        for bad in ["", "/abs.comp", "../up.comp", "./a.comp", "a\\\\b.comp"] {
            refused(&format!("[[shader]]\nname = \"a\"\nsource = \"{bad}\"\n"), &["#1 \"a\": source"]);
        }
    }

    #[test]
    fn rejects_bad_defines() {
        for bad in ["1X", "GL_FOO", "A__B", "A-B"] {
            let text = format!("[[shader]]\nname = \"a\"\nsource = \"a.comp\"\ndefines = {{ {bad:?} = \"1\" }}\n");
            refused(&text, &[&format!("define {bad:?}")]);
        }
        refused("[[shader]]\nname = \"a\"\nsource = \"a.comp\"\ndefines = { X = 1 }\n", &["string"]);
        refused("[[shader]]\nname = \"a\"\nsource = \"a.comp\"\ndefines = { X = \"1\\n2\" }\n", &["newline"]);
    }

    #[test]
    fn checks_sources_exist() {
        let dir = std::env::temp_dir().join(format!("xtask-manifest-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("scan.comp"), "").unwrap();
        let m = Manifest::parse(GOOD).unwrap();
        let e = m.check_sources(&dir).unwrap_err();
        assert!(e.contains("#2 \"blit\"") && e.contains("glsl/sub/blit.comp"), "{e}");
        std::fs::write(dir.join("sub/blit.comp"), "").unwrap();
        m.check_sources(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
