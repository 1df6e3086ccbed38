//! The `texavatars kernel` command line.

use std::path::PathBuf;

use engine::Context;

/// `texavatars kernel list` or `texavatars kernel NAME --in IN --out OUT [--backward] [--repeat N]`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Tensor names, dtypes and shapes follow tests/reference/*.safetensors; `texavatars kernel list` prints them per kernel.\nExample: texavatars kernel projection --in tests/reference/projection.safetensors --out out.safetensors --backward --repeat 20"
)]
pub struct KernelArgs {
    /// A kernel name, or `list` to print every kernel with its tensors and parameters.
    pub name: String,
    /// Input safetensors file: the inputs (and with --backward the upstream d_* tensors) by
    /// name, scalar parameters in the metadata.
    #[arg(long = "in", value_name = "IN.safetensors")]
    pub input: Option<PathBuf>,
    /// Output safetensors file (written atomically: nothing is left behind on failure).
    #[arg(long, value_name = "OUT.safetensors")]
    pub out: Option<PathBuf>,
    /// Also run the adjoint and write the gradients.
    #[arg(long)]
    pub backward: bool,
    /// Time each phase over N runs (GPU timestamps) and print median, min, max, throughput.
    #[arg(long, value_name = "N")]
    pub repeat: Option<usize>,
}

/// Runs the command; `Err` is the message to print.
pub fn run(args: &KernelArgs) -> texavatars::Result<()> {
    if args.name == "list" {
        print!("{}", super::list_text());
        return Ok(());
    }
    let kernel = super::find(&args.name).map_err(|e| texavatars::Error::Input(e.to_string()))?;
    let input = args
        .input
        .as_ref()
        .ok_or_else(|| texavatars::Error::Input(format!("kernel {}: --in IN.safetensors is required", kernel.name)))?;
    let out = args.out.as_ref().ok_or_else(|| {
        texavatars::Error::Input(format!("kernel {}: --out OUT.safetensors is required", kernel.name))
    })?;
    let ctx = Context::headless()?;
    let repeat = args.repeat.unwrap_or(0);
    let report = super::run_files(&ctx, kernel.name, input, out, args.backward, repeat).map_err(|e| match e {
        // The engine's failure keeps its type (exit code 3 for a failing GPU).
        super::RunnerError::Engine(e) => texavatars::Error::from(e).context(format!("kernel {}: ", kernel.name), ""),
        other => texavatars::Error::Input(format!("kernel {}: {other}", kernel.name)),
    })?;
    eprintln!("{}: wrote {} to {}", kernel.name, report.written.join(", "), out.display());
    for t in &report.timings {
        let rate = t.elements as f64 / (t.median_ms * 1e-3);
        let on = if t.phase == "cpu" { "the host CPU".to_string() } else { ctx.caps().device_name.clone() };
        eprintln!(
            "  {:<8} median {:>9.4} ms  min {:>9.4}  max {:>9.4}  ({repeat} runs on {on})  {rate:.3e} {}/s",
            t.phase, t.median_ms, t.min_ms, t.max_ms, report.kernel.unit
        );
    }
    Ok(())
}
