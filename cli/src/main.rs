//! The `texavatars` command line.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

mod batch_commands;
mod run_commands;
mod view_command;
use run_commands::{EvalArgs, ExportArgs, PlayArgs, ProfileArgs, RenderArgs};

#[derive(Debug, Parser)]
#[command(name = "texavatars", version, about = "Train and render TexAvatars Gaussian head avatars on Vulkan")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The whole pipeline on built-in data: generate the synthetic head dataset, train the
    /// small preset, evaluate the held-out camera and expressions, and write renders, a loss
    /// curve, a ground truth | render | error sheet and the GPU profile. Ends with a metrics
    /// table; fails unless the novel-view PSNR is 8 dB above the best constant colour.
    ///
    /// About 10 minutes on lavapipe with 2 CPU cores (the dataset is generated once and reused
    /// by later demos in the same --out). Ctrl-C stops training with a checkpoint.
    Demo(DemoArgs),
    /// List the Vulkan device, run every engine kernel against its CPU reference and print
    /// the GPU profile table.
    Selfcheck(SelfcheckArgs),
    /// Generate the built-in synthetic head dataset (format v1).
    Generate(GenerateArgs),
    /// Write a PNG contact sheet of a dataset.
    ContactSheet(SheetArgs),
    /// Run and time one engine kernel on tensors from a safetensors file (`kernel list` shows
    /// every kernel with its tensor names and shapes).
    Kernel(texavatars_cli::kernel_runner::cli::KernelArgs),
    /// Load and validate a dataset, listing every problem found.
    Validate {
        #[arg(long)]
        data: PathBuf,
    },
    /// Convert data from other layouts into dataset v1.
    #[command(subcommand)]
    Import(ImportCommand),
    /// Train an avatar on a dataset; writes the loss curve, a render vs ground truth, the GPU
    /// profile (every --profile-every iterations, or once at the end) and a summary into the
    /// run directory.
    Train(TrainArgs),
    /// Write one frame of a trained run as a standard 3DGS PLY (opens in common splat
    /// viewers), without rendering.
    ///
    /// Restores RUN/checkpoint.bin, runs the decoders, the lift to world space and the grid
    /// sample for frame --frame (a timestep of the dataset), reads back the kept Gaussians
    /// (means, covariances, colours, opacities after the sigmoid) and writes them to --out.
    /// Colours are view-dependent: the appearance decoder is fed the view of --camera, or of
    /// the first training camera when it is not given.
    Export(ExportArgs),
    /// Render a trained run: one PNG per (frame, camera), or with --drive the frames of another
    /// dataset driving the avatar (cross-reenactment).
    ///
    /// Restores RUN/checkpoint.bin and renders each chosen frame from each chosen camera at
    /// training resolution, writing OUT/t{timestep:04}_{camera}.png. Everything asked for is
    /// checked before the first file is written.
    ///
    /// Examples: `render --run runs/head --frames 0-9 --camera cam03,cam08`;
    /// `render --run runs/head --drive data/other` (OTHER's expressions and poses on this avatar);
    /// `render --run runs/head --drive data/other --flame flame2023.safetensors` (FLAME transfer:
    /// OTHER's FLAME parameters on this avatar's own shape).
    Render(RenderArgs),
    /// Play an avatar file: render a driving sequence with the forward-only runtime (no
    /// checkpoint, no training data), one PNG per (frame, camera).
    ///
    /// Loads the avatar file (`export --avatar`), takes each chosen frame's tracked mesh and
    /// codes from SEQ — or, with --flame, its FLAME parameters, skinned on the GPU in the
    /// avatar's own shape — and renders it from the avatar's training camera(s) at training
    /// resolution, writing OUT/t{timestep:04}_{camera}.png. Prints which mode ran.
    ///
    /// Examples: `play --avatar head.safetensors --drive data/other --camera cam03 --out play`;
    /// `play --avatar head.safetensors --drive flame_param.npz --flame flame2023.safetensors --out play`.
    Play(PlayArgs),
    /// Measure a trained run's image quality on one split of its dataset: PSNR, SSIM and
    /// LPIPS, mean ± std over the split's views.
    ///
    /// Restores RUN/checkpoint.bin, renders every view of the split and compares it with its
    /// ground truth on the GPU (the training loss kernel: PSNR from its MSE, SSIM is 3DGS
    /// ssim(), 11×11 Gaussian window; LPIPS-VGG v0.1 with the weights of
    /// scripts/provision_vgg16.sh). Prints a table and writes RUN/eval_<split>.json with every
    /// view's numbers.
    Eval(EvalArgs),
    /// Look at an avatar in a window: the forward-only runtime renders every frame on the
    /// engine's device and presents it through a swapchain of that device.
    ///
    /// Mouse: left drag orbits about the head, right or middle drag pans, the wheel zooms; R
    /// resets the view, 1–9 pick the avatar's training cameras. Space plays or pauses the
    /// driving sequence (--drive), ←/→ step it; the controls window has the frame slider,
    /// sliders for the leading expression components, the jaw and the neck, "reset to
    /// neutral", and shows the frame rate and the GPU time of decoders, lift + sample,
    /// splatting and the present pack. H hides the controls, S saves a screenshot, Esc quits.
    ///
    /// Scripted (what the tests do under Xvfb): `view --avatar A --frames 3 --hide-ui
    /// --screenshot out.png --orbit 30,0`.
    ///
    /// Exit codes: 0 done; 1 bad input (a damaged avatar is refused before any window opens);
    /// 3 the GPU or driver failed; 4 no display (neither DISPLAY nor WAYLAND_DISPLAY, or the
    /// window system cannot be reached); 5 the engine's device cannot present to the window (no
    /// queue family that computes and presents, no VK_KHR_swapchain, no surface format it can
    /// write).
    View(view_command::ViewArgs),
    /// Measure where the GPU time of a training iteration goes, kernel by kernel.
    ///
    /// Builds a trainer (restored from RUN/checkpoint.bin with --run, which is not changed; or
    /// freshly initialized on --data with --preset/--config), runs --warmup iterations that are
    /// not measured, then --iterations measured ones, and prints a table: every labelled GPU
    /// scope (top-level stages such as `decoders`, `splat.rasterize`, `backward.splat`, `adam`,
    /// with their nested kernels and decoder layers indented below them), its count, GPU ms
    /// per iteration, mean and min ms per occurrence, total and share of the iteration's GPU
    /// time (top-level stages sum to 100 %; nested rows are part of their parent's share), then
    /// wall ms/it, it/s and the share of it spent waiting on the GPU. Writes the table to
    /// OUT/profile.txt, the numbers to OUT/profile.json and the GPU timeline to OUT/trace.json
    /// (open it in ui.perfetto.dev).
    Profile(ProfileArgs),
    /// Reproduce the paper's ablation study (Table 2) on a dataset: train the method and each
    /// single removal — no VGG loss, local-UV instead of global-UV resampling, GaussianAvatars'
    /// scaled rotation instead of the Jacobian, no emotion code — with the same seed and
    /// schedule, evaluate novel_expression and novel_view (LPIPS, SSIM, PSNR), and write
    /// OUT/ablation.md, OUT/ablation.json and a comparison sheet OUT/ablation.png.
    ///
    /// Resumable: each variant is its own run directory OUT/<variant>; a finished one is kept, a
    /// stopped one (Ctrl-C, SIGTERM) resumes. A removal the method does not have (no VGG term at
    /// the small preset) is not trained and the table says so.
    Ablate(run_commands::AblateArgs),
    /// Many trainings (one avatar per subject, a sweep) as one Slurm job array: plan it from a
    /// manifest, run its tasks (preemption-safe), show how its jobs stand, collect their results.
    #[command(subcommand)]
    Batch(batch_commands::BatchCommand),
    /// Print the resolved training configuration as JSON (a preset, optionally with a file laid
    /// over it): a starting point for `train --config`.
    Config(ConfigArgs),
}

#[derive(Debug, clap::Args)]
struct DemoArgs {
    /// Output directory: data/ (the generated dataset), run/ (checkpoint, loss_curve.png,
    /// final_render.png, profile.txt, trace.json, summary.json, eval_*.json),
    /// comparison.png and demo.json.
    #[arg(long, default_value = "demo")]
    out: PathBuf,
    /// Training iterations.
    #[arg(long, default_value_t = 1000)]
    iterations: u32,
    /// Side of the generated images (trained at half of it).
    #[arg(long, default_value_t = 256)]
    size: u32,
}

#[derive(Debug, clap::Args)]
struct ConfigArgs {
    /// `paper` or `small`.
    #[arg(long, default_value = "paper")]
    preset: String,
    /// A JSON file laid over the preset.
    #[arg(long)]
    config: Option<PathBuf>,
}

fn resolve_config(preset: &str, file: Option<&std::path::Path>) -> texavatars::Result<texavatars::model::TrainConfig> {
    let base = texavatars::model::TrainConfig::preset(preset)
        .ok_or_else(|| texavatars::Error::Input(format!("unknown preset {preset:?} (paper, small)")))?;
    match file {
        Some(path) => texavatars::model::TrainConfig::load_over(&base, path),
        None => Ok(base),
    }
}

#[derive(Debug, clap::Args)]
struct TrainArgs {
    /// The dataset directory (format v1).
    #[arg(long)]
    data: PathBuf,
    /// The run directory to write (created).
    #[arg(long)]
    out: PathBuf,
    /// The base configuration: `paper` (R = G = 512, the default) or `small` (R = G = 64, for
    /// lavapipe).
    #[arg(long)]
    preset: Option<String>,
    /// A JSON file laid over the preset (any subset of the fields of `config.json`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Iterations (overrides the configuration's).
    #[arg(long)]
    iterations: Option<u32>,
    /// Read the loss back every this many iterations.
    #[arg(long, default_value_t = 10)]
    log_every: u32,
    /// Evaluate at most this many held-out views at the end.
    #[arg(long, default_value_t = 16)]
    eval_views: usize,
    /// Write OUT/checkpoint.bin every this many iterations (the one before is kept as
    /// checkpoint.bin.prev); one is always written at the end and on Ctrl-C. 0: only those.
    #[arg(long, default_value_t = 500)]
    checkpoint_every: u32,
    /// Continue the run in OUT from its checkpoint (falling back to checkpoint.bin.prev when
    /// the newest is damaged) up to --iterations (default: the run's own), appending to
    /// loss.csv. The run's saved configuration is used; --preset and --config are refused.
    #[arg(long)]
    resume: bool,
    /// Every this many iterations, rewrite OUT/profile.txt, profile.json and trace.json with
    /// the GPU profile of just those iterations (as `texavatars profile` prints it), so you can
    /// watch where the time goes while training runs. 0: one profile of the whole run
    /// (training and evaluation) in profile.txt and trace.json at the end.
    #[arg(long, default_value_t = 0)]
    profile_every: u32,
}

/// Exit code of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, what shells report for
/// Ctrl-C), so scripts can tell a stopped run (checkpoint written, resumable) from a finished one.
pub(crate) const EXIT_INTERRUPTED: u8 = 130;

fn train(a: TrainArgs) -> texavatars::Result<std::process::ExitCode> {
    use texavatars::run::{ResumePolicy, RunDir, RunEnd, RunOptions};
    // --resume: the checkpoint's configuration (the library's policy); a new one is refused here
    // already, before the device is opened.
    let (config, policy) = if a.resume {
        if a.preset.is_some() || a.config.is_some() {
            return Err(texavatars::Error::input(
                "--resume uses the run's saved configuration; drop --preset and --config",
            ));
        }
        (None, ResumePolicy::REQUIRE)
    } else {
        (Some(resolve_config(a.preset.as_deref().unwrap_or("paper"), a.config.as_deref())?), ResumePolicy::RESTART)
    };
    let ctx = engine::Context::headless()?;
    let stop = stop_on_signal()?;
    let opts = RunOptions {
        data: a.data,
        dir: RunDir::new(&a.out),
        config,
        iterations: a.iterations,
        policy,
        log_every: a.log_every,
        max_eval_views: a.eval_views,
        checkpoint_every: a.checkpoint_every,
        stop: Some(stop),
        profile_every: a.profile_every,
    };
    let ended = texavatars::run::run(&ctx, &opts, &mut texavatars_cli::bar::Bar::new(true))?;
    let s = match ended {
        RunEnd::Finished(s) | RunEnd::Kept(s) => s,
        RunEnd::Interrupted { iteration, checkpoint } => {
            eprintln!("stopped after iteration {iteration}; wrote {} (continue with --resume)", checkpoint.display());
            return Ok(std::process::ExitCode::from(EXIT_INTERRUPTED));
        }
    };
    let expression = s.novel_expression_psnr.map_or(String::new(), |p| format!("; novel_expression PSNR {p:.2} dB"));
    eprintln!(
        "{} iterations in {:.1} s ({:.1} ms/it, {:.0} % waiting on the GPU, {:.2} ms recording); loss {:.4} -> {:.4}; {} PSNR {:.2} dB over {} views (best constant colour {:.2} dB){expression}; wrote {}",
        s.iterations, s.train_seconds, s.ms_per_iteration, 100.0 * s.host_wait_share, s.record_ms_per_iteration, s.loss_start, s.loss_end, s.eval_split, s.eval_psnr, s.eval_views, s.constant_psnr, a.out.display()
    );
    Ok(std::process::ExitCode::SUCCESS)
}

#[derive(Debug, Subcommand)]
enum ImportCommand {
    /// A GaussianAvatars/VHAP NeRSemble export (transforms_*.json, flame_param/*.npz, images).
    Nersemble {
        /// The export directory.
        #[arg(long)]
        src: PathBuf,
        /// Your FLAME model file, made by scripts/convert_flame.py (docs/flame.md).
        #[arg(long)]
        flame: PathBuf,
        /// The dataset directory to create (must not exist or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Template OBJ with UVs (e.g. FLAME's head_template_mesh.obj), if the model file has none.
        #[arg(long)]
        template: Option<PathBuf>,
    },
}

fn import(c: ImportCommand) -> texavatars::Result<()> {
    let ImportCommand::Nersemble { src, flame, out, template } = c;
    let s = texavatars::import::import_nersemble(&texavatars::import::NersembleOptions {
        src,
        flame,
        out: out.clone(),
        template,
    })?;
    let [t, v, e] = s.splits;
    eprintln!(
        "wrote {}: {} cameras, {} timesteps, {} images in {:.1} s; splits (timesteps x cameras): train {}x{}, novel_view {}x{}, novel_expression {}x{}",
        out.display(), s.cameras, s.timesteps, s.images, s.seconds, t.0, t.1, v.0, v.1, e.0, e.1
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
struct SelfcheckArgs {
    /// Runs per kernel and size; the profile table aggregates them.
    #[arg(long, default_value_t = 5)]
    iterations: u32,
    /// Also write the GPU timeline as Chrome/Perfetto trace JSON (open in ui.perfetto.dev).
    #[arg(long)]
    trace: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct GenerateArgs {
    #[arg(long)]
    out: PathBuf,
    /// Image size WxH.
    #[arg(long, default_value = "256x256", value_parser = parse_size)]
    size: (u32, u32),
    /// Training frames.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// Held-out free frames (default: 30 % of the training frames, at least 4).
    #[arg(long)]
    free_frames: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Supersampling per axis.
    #[arg(long, default_value_t = 3)]
    ssaa: u32,
    #[arg(long, default_value_t = 1024)]
    texture_size: usize,
    /// Also write a contact sheet to this PNG.
    #[arg(long)]
    contact_sheet: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct SheetArgs {
    #[arg(long)]
    data: PathBuf,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 128)]
    tile: u32,
    /// Timestep for the all-cameras block.
    #[arg(long)]
    frame: Option<u32>,
    /// Camera for the across-expressions block.
    #[arg(long)]
    camera: Option<String>,
}

fn parse_size(s: &str) -> texavatars::Result<(u32, u32)> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| texavatars::Error::input("expected WxH, e.g. 256x256"))?;
    let w: u32 = w.trim().parse().map_err(|_| texavatars::Error::Input(format!("bad width {w:?}")))?;
    let h: u32 = h.trim().parse().map_err(|_| texavatars::Error::Input(format!("bad height {h:?}")))?;
    if w == 0 || h == 0 || w > 8192 || h > 8192 {
        return Err(texavatars::Error::input("width and height must be in 1..=8192"));
    }
    Ok((w, h))
}

fn sheet(
    data: &std::path::Path,
    out: &std::path::Path,
    opts: &texavatars::contact_sheet::SheetOptions,
) -> texavatars::Result<()> {
    let ds = texavatars::dataset::load(data)?;
    texavatars::contact_sheet::write_contact_sheet(&ds, opts, out)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn generate(a: &GenerateArgs) -> texavatars::Result<()> {
    let config = texavatars::synth::SynthConfig {
        width: a.size.0,
        height: a.size.1,
        train_frames: a.frames.max(1),
        free_frames: a.free_frames.unwrap_or((a.frames * 3 / 10).max(4)),
        seed: a.seed,
        ssaa: a.ssaa.max(1),
        texture_size: a.texture_size.max(16),
        ..Default::default()
    };
    let summary = texavatars::synth::generate(&config, &a.out)?;
    eprintln!(
        "wrote {} frames, {} images to {} in {:.1} s",
        summary.frames,
        summary.images,
        a.out.display(),
        summary.seconds
    );
    if let Some(path) = &a.contact_sheet {
        sheet(&a.out, path, &Default::default())?;
    }
    Ok(())
}

/// Ctrl-C (SIGINT), SIGTERM (what Slurm, systemd and `kill` send before they kill) or SIGHUP
/// sets the returned flag: the training loop finishes its submission, checkpoints and returns.
/// A second signal exits at once (no checkpoint; the last periodic one stays valid).
pub(crate) fn stop_on_signal() -> texavatars::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, std::sync::atomic::Ordering::SeqCst) {
            std::process::exit(i32::from(EXIT_INTERRUPTED));
        }
        eprintln!("\nstop signal: finishing this submission and writing a checkpoint (a second one quits without)");
    })
    .map_err(|e| texavatars::Error::Input(format!("installing the stop-signal handler: {e}")))?;
    Ok(stop)
}

fn demo(a: &DemoArgs) -> texavatars::Result<std::process::ExitCode> {
    use texavatars_cli::demo::{run_demo, DemoOptions, REQUIRED_MARGIN_DB};
    let ctx = engine::Context::headless()?;
    eprintln!("demo: device {}", ctx.caps().device_name);
    let stop = stop_on_signal()?;
    let opts = DemoOptions {
        out: a.out.clone(),
        iterations: a.iterations,
        size: a.size,
        stop: Some(stop),
        ..DemoOptions::default()
    };
    let Some(report) = run_demo(&ctx, &opts)? else {
        return Ok(std::process::ExitCode::from(EXIT_INTERRUPTED));
    };
    println!("{}", report.table());
    let run = texavatars::run::RunDir::new(a.out.join("run"));
    let mut files = vec![
        run.loss_curve(),
        run.final_render(),
        run.profile_table(),
        run.trace(),
        run.summary(),
        run.eval_report("novel_view"),
    ];
    if report.novel_view_scales.is_some() {
        files.push(run.scales_report("novel_view"));
    }
    let names: Vec<String> =
        files.iter().filter_map(|f| f.file_name()).map(|n| n.to_string_lossy().into_owned()).collect();
    println!(
        "wrote {}: comparison.png (ground truth | render | error), demo.json; {}: {}",
        a.out.display(),
        run.root().display(),
        names.join(", ")
    );
    if report.margin_db() < REQUIRED_MARGIN_DB {
        return Err(texavatars::Error::Input(format!(
            "the novel-view PSNR is only {:.2} dB above the constant colour (required {REQUIRED_MARGIN_DB} dB)",
            report.margin_db()
        )));
    }
    Ok(std::process::ExitCode::SUCCESS)
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let mut exit = std::process::ExitCode::SUCCESS;
    let result = match cli.command {
        Command::Selfcheck(a) => texavatars_cli::selfcheck::run_with(&texavatars_cli::selfcheck::SelfcheckOptions {
            iterations: a.iterations.max(1),
            trace: a.trace,
        }),
        Command::Generate(a) => generate(&a),
        Command::Kernel(a) => texavatars_cli::kernel_runner::cli::run(&a),
        Command::ContactSheet(a) => sheet(
            &a.data,
            &a.out,
            &texavatars::contact_sheet::SheetOptions {
                tile_height: a.tile,
                frame: a.frame,
                camera: a.camera,
                ..Default::default()
            },
        ),
        Command::Validate { data } => texavatars::dataset::load(&data)
            .map(|ds| {
                eprintln!(
                    "{}: ok ({} cameras, {} frames, {} train views)",
                    data.display(),
                    ds.cameras.len(),
                    ds.frames.len(),
                    ds.views(&ds.splits.train).len()
                );
            })
            .map_err(texavatars::Error::from),
        Command::Import(c) => import(c),
        Command::Demo(a) => demo(&a).map(|code| exit = code),
        Command::Train(a) => train(a).map(|code| exit = code),
        Command::Export(a) => run_commands::export(&a),
        Command::Render(a) => run_commands::render(a),
        Command::Play(a) => run_commands::play(a),
        Command::Eval(a) => run_commands::eval(&a),
        Command::Profile(a) => run_commands::profile(a),
        Command::Ablate(a) => run_commands::ablate(a).map(|code| exit = code),
        Command::Batch(c) => batch_commands::batch(c).map(|code| exit = code),
        Command::View(a) => {
            exit = view_command::view(a);
            Ok(())
        }
        Command::Config(a) => resolve_config(&a.preset, a.config.as_deref()).map(|c| println!("{}", c.to_json())),
    };
    match result {
        Ok(()) => exit,
        // A failing GPU or driver is not the input's fault: its own exit code lets scripts
        // retry on another device instead of reporting bad data.
        Err(e) if e.is_device() => {
            eprintln!("error (GPU): {e}");
            std::process::ExitCode::from(3)
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
