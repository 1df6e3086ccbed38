//! Developer commands for the workspace; run as `cargo xtask <command>`.

mod compile;
mod flags;
mod kernels;
mod manifest;
mod render;
mod shaders;
mod spirv;

use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "\
usage: cargo xtask <command>

commands:
  shaders [--check] [--root DIR]
      Compile every shader in glsl/shaders.toml to spirv/<name>.spv
      (Vulkan 1.1 / SPIR-V 1.3 compute; unoptimized, so OpName and unused
      bindings survive). Only files whose bytes change are rewritten;
      .spv files in spirv/ that are not in the manifest are removed.
      Also writes the flag headers glsl/include/flags_<family>.glsl from
      glsl/flags.toml and the kernel declarations (bindings, push- and
      spec-constant structs, flags) engine/src/kernels/generated.rs.
      --check     compile in memory only; exit 1 listing stale, missing and
                  extra files in spirv/ and what differs in the generated
                  files, exit 0 if all are current
      --root DIR  use DIR/glsl, DIR/spirv and DIR/engine/src/kernels
                  instead of the workspace's
  help
      Print this message.
";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        None | Some("help" | "-h" | "--help") => {
            print!("{USAGE}");
            ExitCode::SUCCESS
        }
        Some("shaders") if args.iter().any(|a| a == "-h" || a == "--help") => {
            print!("{USAGE}");
            ExitCode::SUCCESS
        }
        Some("shaders") => match parse_shaders(&args[1..]) {
            Ok(opts) => match shaders::run(&opts) {
                Ok(()) => ExitCode::SUCCESS,
                Err(()) => ExitCode::from(1),
            },
            Err(msg) => usage_error(&msg),
        },
        Some(other) => usage_error(&format!("unknown command `{other}`")),
    }
}

fn usage_error(msg: &str) -> ExitCode {
    eprintln!("error: {msg}\n\n{USAGE}");
    ExitCode::from(2)
}

fn parse_shaders(args: &[String]) -> Result<shaders::Options, String> {
    let mut opts = shaders::Options { check: false, root: workspace_root(), explicit_root: false };
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--check" => opts.check = true,
            "--root" => {
                let dir = it.next().ok_or("--root needs a directory")?;
                opts.root = PathBuf::from(dir);
                opts.explicit_root = true;
            }
            other => return Err(format!("unknown argument `{other}` for `shaders`")),
        }
    }
    Ok(opts)
}

/// xtask/.. — independent of the current directory. `cargo run` sets `CARGO_MANIFEST_DIR` at run
/// time too; that one wins, because a target directory shared between checkouts (CI caches it)
/// may hold an xtask binary compiled in another checkout, whose compile-time path points there.
fn workspace_root() -> PathBuf {
    let manifest_dir =
        std::env::var_os("CARGO_MANIFEST_DIR").map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    manifest_dir.parent().expect("xtask lives one level below the workspace root").to_path_buf()
}
