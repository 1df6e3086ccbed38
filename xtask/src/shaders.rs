//! `cargo xtask shaders [--check]`: keep spirv/, the generated flag headers
//! (glsl/include/flags_*.glsl) and the generated kernel module
//! (engine/src/kernels/generated.rs) in sync with glsl/shaders.toml and glsl/flags.toml.

use std::collections::HashSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::compile;
use crate::flags::Flags;
use crate::kernels;
use crate::manifest::{Entry, Manifest};
use crate::render;

#[derive(Debug)]
pub struct Options {
    pub check: bool,
    /// Directory holding glsl/ and spirv/.
    pub root: PathBuf,
    /// Set when `--root` was given, so the printed fix command repeats it.
    pub explicit_root: bool,
}

#[derive(Debug, PartialEq, Eq)]
enum State {
    Current,
    Stale,
    Missing,
}

/// Runs the command. `Err` means "already reported on stderr; exit 1".
pub fn run(opts: &Options) -> Result<(), ()> {
    let glsl = opts.root.join("glsl");
    let spirv = opts.root.join("spirv");
    let manifest = Manifest::load(&glsl, "glsl/shaders.toml").map_err(|e| eprintln!("error: {e}"))?;
    let entries = &manifest.shaders;
    let flags = Flags::load(&glsl).map_err(|e| eprintln!("error: {e}"))?;
    // Headers first: the shaders include them.
    let headers = flags.headers();
    let mut stale_generated = Vec::new();
    for (path, text) in &headers {
        if fs::read_to_string(opts.root.join(path)).ok().as_deref() == Some(text.as_str()) {
            continue;
        }
        if opts.check {
            stale_generated.push(format!("  stale:   {path}  (generated from glsl/flags.toml)"));
        } else {
            write_text(&opts.root, path, text).map_err(|e| eprintln!("error: {e}"))?;
            println!("updated {path}");
        }
    }

    let start = Instant::now();
    let results = compile::compile_all(&opts.root, entries);
    let elapsed = start.elapsed();

    let mut modules = Vec::with_capacity(entries.len());
    let mut failed = 0;
    for (entry, result) in entries.iter().zip(results) {
        match result {
            Ok(bytes) => modules.push((entry, bytes)),
            Err(msg) => {
                failed += 1;
                eprintln!("error: shader `{}` ({}):\n{msg}\n", entry.name, describe(entry));
            }
        }
    }
    if failed > 0 {
        eprintln!("error: {failed} of {} shaders failed to compile; spirv/ left untouched", entries.len());
        return Err(());
    }

    let model = kernels::model(&modules).map_err(|e| eprintln!("error: {e}"))?;
    let by_name = |name: &str| entries.iter().find(|e| e.name == name).map(describe).unwrap_or_default();
    let module = render::module(&model, &flags.rust(), by_name);
    let module_on_disk = fs::read_to_string(opts.root.join(render::MODULE_PATH)).unwrap_or_default();
    let module_changes = render::differences(&module_on_disk, &module);

    let planned: Vec<(&Entry, Vec<u8>, State)> = modules
        .into_iter()
        .map(|(entry, bytes)| {
            let state = match fs::read(spirv.join(format!("{}.spv", entry.name))) {
                Ok(old) if old == bytes => State::Current,
                Ok(_) => State::Stale,
                Err(_) => State::Missing,
            };
            (entry, bytes, state)
        })
        .collect();
    let extras = extra_files(&spirv, entries).map_err(|e| eprintln!("error: {e}"))?;

    if opts.check {
        for change in &module_changes {
            stale_generated.push(format!("  stale:   {}: {change}", render::MODULE_PATH));
        }
        check_report(opts, &planned, &extras, &stale_generated)
    } else {
        write(&spirv, &planned, &extras, elapsed.as_millis())?;
        if !module_changes.is_empty() {
            write_text(&opts.root, render::MODULE_PATH, &module).map_err(|e| eprintln!("error: {e}"))?;
            for change in &module_changes {
                println!("updated {}: {change}", render::MODULE_PATH);
            }
        }
        Ok(())
    }
}

/// Writes a generated text file (creating its directory), via a temporary sibling + rename.
fn write_text(root: &Path, path: &str, text: &str) -> Result<(), String> {
    let target = root.join(path);
    let dir = target.parent().ok_or_else(|| format!("{path}: no parent directory"))?;
    fs::create_dir_all(dir).map_err(|e| format!("{path}: {e}"))?;
    let file = target.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    write_atomic(dir, &file, text.as_bytes()).map_err(|e| e.replacen("spirv/", "", 1))
}

fn describe(entry: &Entry) -> String {
    let mut s = format!("glsl/{}", entry.source);
    if !entry.defines.is_empty() {
        let defs: Vec<String> =
            entry.defines.iter().map(|(k, v)| if v.is_empty() { k.clone() } else { format!("{k}={v}") }).collect();
        s.push_str(&format!(" -D {}", defs.join(" -D ")));
    }
    s
}

/// `*.spv` files in spirv/ that no manifest entry produces, sorted.
fn extra_files(spirv: &Path, entries: &[Entry]) -> Result<Vec<String>, String> {
    let wanted: HashSet<String> = entries.iter().map(|e| format!("{}.spv", e.name)).collect();
    let dir = match fs::read_dir(spirv) {
        Ok(dir) => dir,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(format!("spirv/: {e}")),
    };
    let mut extras = Vec::new();
    for item in dir {
        let item = item.map_err(|e| format!("spirv/: {e}"))?;
        let file_name = item.file_name().to_string_lossy().into_owned();
        let is_file = item.file_type().is_ok_and(|t| t.is_file());
        if is_file && file_name.ends_with(".spv") && !wanted.contains(&file_name) {
            extras.push(file_name);
        }
    }
    extras.sort();
    Ok(extras)
}

fn check_report(
    opts: &Options,
    planned: &[(&Entry, Vec<u8>, State)],
    extras: &[String],
    stale_generated: &[String],
) -> Result<(), ()> {
    let mut problems = stale_generated.to_vec();
    for (entry, _, state) in planned {
        let what = match state {
            State::Current => continue,
            State::Stale => "stale:  ",
            State::Missing => "missing:",
        };
        problems.push(format!("  {what} spirv/{}.spv  ({})", entry.name, describe(entry)));
    }
    for extra in extras {
        problems.push(format!("  extra:   spirv/{extra}  (not in glsl/shaders.toml)"));
    }
    if problems.is_empty() {
        println!("spirv/, the flag headers and {} are current ({} shaders)", render::MODULE_PATH, planned.len());
        return Ok(());
    }
    let mut command = String::from("cargo xtask shaders");
    if opts.explicit_root {
        command.push_str(&format!(" --root {}", opts.root.display()));
    }
    eprintln!("error: generated files are out of date ({} problems):", problems.len());
    for p in &problems {
        eprintln!("{p}");
    }
    eprintln!("regenerate with: {command}");
    Err(())
}

fn write(spirv: &Path, planned: &[(&Entry, Vec<u8>, State)], extras: &[String], millis: u128) -> Result<(), ()> {
    let fail = |e: String| eprintln!("error: {e}");
    fs::create_dir_all(spirv).map_err(|e| fail(format!("spirv/: {e}")))?;
    let mut written = 0;
    for (entry, bytes, state) in planned {
        if *state == State::Current {
            continue;
        }
        let file = format!("{}.spv", entry.name);
        write_atomic(spirv, &file, bytes).map_err(fail)?;
        let verb = if *state == State::Stale { "updated" } else { "created" };
        println!("{verb} spirv/{file}");
        written += 1;
    }
    for extra in extras {
        fs::remove_file(spirv.join(extra)).map_err(|e| fail(format!("spirv/{extra}: {e}")))?;
        println!("removed spirv/{extra} (not in glsl/shaders.toml)");
    }
    println!(
        "spirv/: {} shaders compiled in {millis} ms; {written} written, {} removed, {} unchanged",
        planned.len(),
        extras.len(),
        planned.len() - written
    );
    Ok(())
}

/// Writes `dir/file` via a temporary sibling + rename, so readers never see
/// a half-written module.
fn write_atomic(dir: &Path, file: &str, bytes: &[u8]) -> Result<(), String> {
    let tmp = dir.join(format!(".{file}.tmp{}", std::process::id()));
    let target = dir.join(file);
    let result = fs::write(&tmp, bytes).and_then(|()| fs::rename(&tmp, &target));
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(format!("spirv/{file}: {e}"));
    }
    Ok(())
}
