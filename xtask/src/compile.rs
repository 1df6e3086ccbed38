//! GLSL → SPIR-V through shaderc (glslang + spirv-opt).
//!
//! All file names handed to shaderc are relative to the root (`glsl/foo.comp`,
//! `glsl/include/bar.glsl`), so error messages read `glsl/foo.comp:12: error: ...`
//! and nothing about the checkout's location can leak into the output bytes.

use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use shaderc::{
    CompileOptions, Compiler, EnvVersion, IncludeType, OptimizationLevel, ResolvedInclude, ShaderKind, SourceLanguage,
    SpirvVersion, TargetEnv,
};

use crate::manifest::Entry;

/// The optimization level every shader is compiled with.
///
/// Not `Performance`: with shaderc 0.10 / spirv-opt that (a) strips every
/// `OpName`/`OpMemberName` unless debug info is generated, and (b) even with
/// debug info deletes descriptor bindings the code never touches. The engine
/// reflects binding block names and push-constant member names, and builds
/// layouts from the declared bindings, so both break it. Drivers optimize
/// the SPIR-V themselves anyway. `names_and_bindings_survive` guards this.
pub const OPTIMIZATION: OptimizationLevel = OptimizationLevel::Zero;

/// Compiles one manifest entry, returning the SPIR-V module's bytes.
pub fn compile(compiler: &Compiler, root: &Path, entry: &Entry) -> Result<Vec<u8>, String> {
    let shown = format!("glsl/{}", entry.source);
    let text = std::fs::read_to_string(root.join(&shown)).map_err(|e| format!("{shown}: {e}"))?;
    let mut options = options(root)?;
    for (key, value) in &entry.defines {
        options.add_macro_definition(key, (!value.is_empty()).then_some(value.as_str()));
    }
    let artifact = compiler.compile_into_spirv(&text, ShaderKind::Compute, &shown, "main", Some(&options)).map_err(
        |e| match e {
            // glslang's own text already has `file:line: error: ...` lines.
            shaderc::Error::CompilationError(_, msg) => msg.trim_end().to_owned(),
            other => other.to_string(),
        },
    )?;
    let bytes = artifact.as_binary_u8().to_vec();
    // The engine reflects block and member names from OpName/OpMemberName;
    // fail loudly if a shaderc upgrade ever starts stripping them.
    if !crate::spirv::names(&bytes).iter().any(|n| n == "main") {
        return Err(format!("{shown}: compiled module carries no OpName for `main` (debug names stripped?)"));
    }
    Ok(bytes)
}

fn options(root: &Path) -> Result<CompileOptions<'_>, String> {
    let mut o = CompileOptions::new().map_err(|e| e.to_string())?;
    o.set_source_language(SourceLanguage::GLSL);
    o.set_target_env(TargetEnv::Vulkan, EnvVersion::Vulkan1_1 as u32);
    o.set_target_spirv(SpirvVersion::V1_3);
    o.set_optimization_level(OPTIMIZATION);
    o.set_warnings_as_errors();
    // No set_generate_debug_info(): no OpLine/OpString/embedded source, but
    // at level Zero glslang still emits OpName/OpMemberName.
    o.set_include_callback(move |requested, kind, requesting, _depth| {
        resolve_include(root, requested, kind, requesting)
    });
    Ok(o)
}

/// `#include "x"` (and `<x>`): relative to the including file's directory,
/// then `glsl/include/`. Names are root-relative (see module docs).
fn resolve_include(
    root: &Path,
    requested: &str,
    _kind: IncludeType,
    requesting: &str,
) -> Result<ResolvedInclude, String> {
    let parent = Path::new(requesting).parent().unwrap_or(Path::new(""));
    let candidates = [normalize(&parent.join(requested)), normalize(&Path::new("glsl/include").join(requested))];
    for candidate in &candidates {
        let full = root.join(candidate);
        if full.is_file() {
            let content = std::fs::read_to_string(&full).map_err(|e| format!("{}: {e}", candidate.display()))?;
            return Ok(ResolvedInclude { resolved_name: slash(candidate), content });
        }
    }
    Err(format!(
        "cannot find \"{requested}\" included from {requesting} (looked for {} and {})",
        slash(&candidates[0]),
        slash(&candidates[1])
    ))
}

/// Lexically resolves `.` and `..` so resolved names are canonical.
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    out
}

fn slash(path: &Path) -> String {
    path.to_string_lossy().replace('\\', "/")
}

/// A compiled module's bytes, or the compiler's error text.
pub type Outcome = Result<Vec<u8>, String>;

/// Compiles every entry, in parallel, returning results in manifest order.
pub fn compile_all(root: &Path, entries: &[Entry]) -> Vec<Outcome> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(entries.len()).max(1);
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; entries.len()]);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                let compiler = match Compiler::new() {
                    Ok(c) => Some(c),
                    Err(e) => {
                        eprintln!("error: cannot create shaderc compiler: {e}");
                        None
                    }
                };
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(entry) = entries.get(i) else { break };
                    let result = match &compiler {
                        Some(c) => compile(c, root, entry),
                        None => Err("shaderc compiler unavailable".to_owned()),
                    };
                    results.lock().unwrap()[i] = Some(result);
                }
            });
        }
    });
    results.into_inner().unwrap().into_iter().map(|r| r.expect("every entry was compiled")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spirv;
    use std::collections::BTreeMap;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("xtask-compile-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("glsl/include")).unwrap();
        dir
    }

    fn entry(source: &str, defines: &[(&str, &str)]) -> Entry {
        Entry {
            name: "t".into(),
            source: source.into(),
            defines: defines.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect::<BTreeMap<_, _>>(),
            push_constants: None,
        }
    }

    const SHADER: &str = r#"#version 450
#include "common.glsl"
layout(local_size_x = 64) in;
layout(set = 0, binding = 0, std430) readonly buffer InputBuf { float values[]; } src;
layout(set = 0, binding = 1, std430) writeonly buffer OutputBuf { float values[]; } dst;
layout(set = 0, binding = 2, std430) buffer UnusedBuf { float junk[]; } unused_buf;
layout(push_constant) uniform Push { uint count; float scale; uint unused_member; } pc;
void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
#ifdef DOUBLE
    dst.values[i] = twice(src.values[i]) * pc.scale;
#else
    dst.values[i] = src.values[i] * pc.scale;
#endif
}
"#;

    #[test]
    fn names_and_bindings_survive_and_output_is_deterministic() {
        let root = scratch("names");
        std::fs::write(root.join("glsl/a.comp"), SHADER).unwrap();
        std::fs::write(root.join("glsl/include/common.glsl"), "float twice(float x) { return 2.0 * x; }\n").unwrap();
        let compiler = Compiler::new().unwrap();
        let plain = compile(&compiler, &root, &entry("a.comp", &[])).unwrap();
        let names = spirv::names(&plain);
        for want in ["InputBuf", "OutputBuf", "UnusedBuf", "Push", "count", "scale", "unused_member", "main"] {
            assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
        }
        // SPIR-V 1.3 header.
        assert_eq!(&plain[4..8], &0x0001_0300u32.to_le_bytes());
        let doubled = compile(&compiler, &root, &entry("a.comp", &[("DOUBLE", "")])).unwrap();
        assert_ne!(plain, doubled);
        assert_eq!(plain, compile(&compiler, &root, &entry("a.comp", &[])).unwrap());

        // The checkout's location must not affect the bytes.
        let other = scratch("names-moved");
        std::fs::write(other.join("glsl/a.comp"), SHADER).unwrap();
        std::fs::copy(root.join("glsl/include/common.glsl"), other.join("glsl/include/common.glsl")).unwrap();
        assert_eq!(plain, compile(&compiler, &other, &entry("a.comp", &[])).unwrap());
        std::fs::remove_dir_all(&root).unwrap();
        std::fs::remove_dir_all(&other).unwrap();
    }

    #[test]
    fn errors_name_file_and_line() {
        let root = scratch("errors");
        std::fs::write(
            root.join("glsl/bad.comp"),
            "#version 450\nlayout(local_size_x = 1) in;\nvoid main() {\n  nope = 1;\n}\n",
        )
        .unwrap();
        std::fs::write(root.join("glsl/inc.comp"), "#version 450\n#include \"missing.glsl\"\nvoid main() {}\n")
            .unwrap();
        let compiler = Compiler::new().unwrap();
        let e = compile(&compiler, &root, &entry("bad.comp", &[])).unwrap_err();
        assert!(e.contains("glsl/bad.comp:4:"), "{e}");
        let e = compile(&compiler, &root, &entry("inc.comp", &[])).unwrap_err();
        assert!(e.contains("missing.glsl") && e.contains("glsl/inc.comp"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn normalize_resolves_dots() {
        assert_eq!(normalize(Path::new("glsl/./a/../include/x.glsl")), Path::new("glsl/include/x.glsl"));
    }
}
