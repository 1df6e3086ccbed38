//! The `texavatars` command line.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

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
    Kernel(texavatars::kernel_runner::cli::KernelArgs),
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
    /// `render --run runs/head --drive data/other` (OTHER's expressions and poses on this avatar).
    Render(RenderArgs),
    /// Measure a trained run's image quality on one split of its dataset: PSNR, SSIM and
    /// LPIPS, mean ± std over the split's views.
    ///
    /// Restores RUN/checkpoint.bin, renders every view of the split and compares it with its
    /// ground truth on the GPU (the training loss kernel: PSNR from its MSE, SSIM is 3DGS
    /// ssim(), 11×11 Gaussian window; LPIPS-VGG v0.1 with the weights of
    /// scripts/provision_vgg16.sh). Prints a table and writes RUN/eval_<split>.json with every
    /// view's numbers.
    Eval(EvalArgs),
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
struct ExportArgs {
    /// The run directory written by `train` (its checkpoint.bin is used).
    #[arg(long)]
    run: PathBuf,
    /// The frame to export, by its timestep in the dataset.
    #[arg(long)]
    frame: u32,
    /// The PLY file to write.
    #[arg(long)]
    out: PathBuf,
    /// Camera id whose view direction colours the Gaussians (default: the first training
    /// camera).
    #[arg(long)]
    camera: Option<String>,
    /// The dataset (default: the directory the run was trained on).
    #[arg(long)]
    data: Option<PathBuf>,
}

fn export(a: &ExportArgs) -> Result<(), String> {
    let ctx = engine::Context::headless().map_err(|e| e.to_string())?;
    let opts = texavatars::export::frame::ExportOptions { run: a.run.clone(), data: a.data.clone(), frame: a.frame, camera: a.camera.clone(), out: a.out.clone() };
    let s = texavatars::export::frame::export_frame(&ctx, &opts)?;
    eprintln!(
        "wrote {} Gaussians of frame {} (iteration {}, colours seen from camera {}) to {} ({:.0} ms decoding, {:.0} ms writing)",
        s.gaussians, a.frame, s.iteration, s.camera, a.out.display(), 1e3 * s.compute_seconds, 1e3 * s.write_seconds
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
struct RenderArgs {
    /// The run directory written by `train` (its checkpoint.bin is used).
    #[arg(long)]
    run: PathBuf,
    /// The avatar's dataset (default: the directory the run was trained on).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Timesteps to render: a comma list with inclusive ranges, e.g. `0,3,10-20` (each must be
    /// a frame of the dataset, or of --drive's). Default: every frame.
    #[arg(long, value_name = "SPEC")]
    frames: Option<String>,
    /// Camera ids of the avatar's dataset, comma-separated (default: the novel_view split's
    /// held-out camera(s), or the first training camera when there are none).
    #[arg(long, value_name = "ID[,ID..]", value_delimiter = ',')]
    camera: Vec<String>,
    /// Cross-reenactment: another dataset v1 directory whose tracked meshes and
    /// expression/pose codes drive the avatar. Frames are OTHER's timesteps; cameras stay the
    /// avatar's (OTHER's cameras and images are not used). OTHER's template must have the
    /// avatar's vertex count and faces.
    #[arg(long, value_name = "OTHER")]
    drive: Option<PathBuf>,
    /// Output directory (default: RUN/renders, or RUN/reenact_<OTHER's directory name> with
    /// --drive). Files of the same name are replaced.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write render | ground truth side by side (twice as wide); not with --drive.
    #[arg(long, conflicts_with = "drive")]
    with_truth: bool,
}

fn render(a: RenderArgs) -> Result<(), String> {
    let ctx = engine::Context::headless().map_err(|e| e.to_string())?;
    let opts = texavatars::train::render::RenderOptions { run: a.run, data: a.data, frames: a.frames, cameras: a.camera, drive: a.drive, out: a.out, with_truth: a.with_truth, progress: true };
    let s = texavatars::train::render::render_run(&ctx, &opts)?;
    eprintln!(
        "wrote {} images ({} frames x {} cameras: {}; {}x{}, iteration {}) to {} in {:.1} s ({:.0} ms per render)",
        s.images, s.frames, s.cameras.len(), s.cameras.join(", "), s.size.0, s.size.1, s.iteration, s.out.display(), s.seconds, 1e3 * s.render_seconds / s.images.max(1) as f64
    );
    Ok(())
}

#[derive(Debug, clap::Args)]
struct EvalArgs {
    /// The run directory written by `train` (its checkpoint.bin is used).
    #[arg(long)]
    run: PathBuf,
    /// The dataset (default: the directory the run was trained on).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Which views: `novel_view` (held-out cameras), `novel_expression` (held-out frames,
    /// all their cameras) or `train`.
    #[arg(long, default_value = "novel_view")]
    split: String,
    /// Evaluate at most this many views, spread over the split (0: all).
    #[arg(long, default_value_t = 0)]
    max_views: usize,
    /// Measure LPIPS on at most this many of the evaluated views, spread over them (default:
    /// all; 0: no LPIPS). LPIPS runs VGG16 twice per view: seconds per view on a CPU driver.
    /// Needs the VGG16 weights of scripts/provision_vgg16.sh.
    #[arg(long)]
    lpips_views: Option<usize>,
}

fn eval(a: &EvalArgs) -> Result<(), String> {
    let ctx = engine::Context::headless().map_err(|e| e.to_string())?;
    let opts = texavatars::train::eval::EvalOptions { run: a.run.clone(), data: a.data.clone(), split: a.split.clone(), max_views: a.max_views, progress: true, lpips_views: a.lpips_views };
    let report = texavatars::train::eval::evaluate_run(&ctx, &opts)?;
    print!("{}", report.table());
    eprintln!("wrote {}", texavatars::train::eval::report_path(&a.run, &a.split).display());
    Ok(())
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

fn resolve_config(preset: &str, file: Option<&std::path::Path>) -> Result<texavatars::model::TrainConfig, String> {
    let base = texavatars::model::TrainConfig::preset(preset).ok_or_else(|| format!("unknown preset {preset:?} (paper, small)"))?;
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

#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["run", "data"])))]
struct ProfileArgs {
    /// A run directory written by `train`: profile its trained model (from checkpoint.bin, on
    /// the dataset it was trained on). Only OUT is written.
    #[arg(long, conflicts_with = "data")]
    run: Option<PathBuf>,
    /// A dataset directory: profile a freshly initialized model on it.
    #[arg(long)]
    data: Option<PathBuf>,
    /// With --data: the base configuration, `paper` (the default) or `small` (for lavapipe).
    #[arg(long, conflicts_with = "run")]
    preset: Option<String>,
    /// With --data: a JSON file laid over the preset (as for `train --config`).
    #[arg(long, conflicts_with = "run")]
    config: Option<PathBuf>,
    /// Measured iterations.
    #[arg(long, default_value_t = 20, value_parser = at_least_one)]
    iterations: u32,
    /// Iterations run first and not measured (pipeline warm-up, first-touch costs).
    #[arg(long, default_value_t = 3)]
    warmup: u32,
    /// Where to write profile.txt, profile.json and trace.json (default: RUN/profile with
    /// --run, ./profile with --data).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn at_least_one(s: &str) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err("expected a whole number of at least 1".into()),
    }
}

fn profile(a: ProfileArgs) -> Result<(), String> {
    use texavatars::train::profile::{ProfileOptions, ProfileSource};
    let (source, out) = match (a.run, a.data) {
        (Some(run), None) => (ProfileSource::Run(run.clone()), a.out.unwrap_or_else(|| run.join("profile"))),
        (None, Some(data)) => {
            let config = resolve_config(a.preset.as_deref().unwrap_or("paper"), a.config.as_deref())?;
            (ProfileSource::Data(data, Box::new(config)), a.out.unwrap_or_else(|| PathBuf::from("profile")))
        }
        // clap's argument group already refuses both and neither.
        _ => return Err("give exactly one of --run and --data".into()),
    };
    let ctx = engine::Context::headless().map_err(|e| e.to_string())?;
    let opts = ProfileOptions { source, iterations: a.iterations, warmup: a.warmup, out: out.clone(), progress: true };
    let report = texavatars::train::profile::profile(&ctx, &opts)?;
    print!("{}", report.table());
    eprintln!("wrote {}: profile.txt, profile.json, trace.json (open in ui.perfetto.dev)", out.display());
    Ok(())
}

/// Exit code of a run stopped by Ctrl-C (128 + SIGINT, what shells report for it), so scripts
/// can tell a stopped run (checkpoint written, resumable) from a finished one.
const EXIT_INTERRUPTED: u8 = 130;

fn train(a: TrainArgs) -> Result<std::process::ExitCode, String> {
    use texavatars::train::run::{RunEnd, RunOptions};
    let (mut config, resume) = if a.resume {
        if a.preset.is_some() || a.config.is_some() {
            return Err("--resume uses the run's saved configuration; drop --preset and --config".into());
        }
        let (c, path) = texavatars::train::snapshot::read_run_checkpoint(&a.out)?;
        let config = texavatars::train::snapshot::checkpoint_config(&c, &path)?;
        eprintln!("resuming {} at iteration {}", path.display(), c.iteration);
        (config, Some((c, path)))
    } else {
        (resolve_config(a.preset.as_deref().unwrap_or("paper"), a.config.as_deref())?, None)
    };
    if let Some(n) = a.iterations {
        config.iterations = n;
    }
    let ctx = engine::Context::headless().map_err(|e| e.to_string())?;
    let stop = stop_on_ctrl_c()?;
    let opts = RunOptions { data: a.data, out: a.out.clone(), config, log_every: a.log_every, progress: true, max_eval_views: a.eval_views, checkpoint_every: a.checkpoint_every, resume, stop: Some(stop), profile_every: a.profile_every };
    let s = match texavatars::train::run::train(&ctx, &opts)? {
        RunEnd::Finished(s) => s,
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

fn import(c: ImportCommand) -> Result<(), String> {
    let ImportCommand::Nersemble { src, flame, out, template } = c;
    let s = texavatars::import::import_nersemble(&texavatars::import::NersembleOptions { src, flame, out: out.clone(), template })
        .map_err(|e| e.to_string())?;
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

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or("expected WxH, e.g. 256x256")?;
    let w: u32 = w.trim().parse().map_err(|_| format!("bad width {w:?}"))?;
    let h: u32 = h.trim().parse().map_err(|_| format!("bad height {h:?}"))?;
    if w == 0 || h == 0 || w > 8192 || h > 8192 {
        return Err("width and height must be in 1..=8192".into());
    }
    Ok((w, h))
}

fn sheet(data: &std::path::Path, out: &std::path::Path, opts: &texavatars::contact_sheet::SheetOptions) -> Result<(), String> {
    let ds = texavatars::dataset::load(data).map_err(|e| e.to_string())?;
    texavatars::contact_sheet::write_contact_sheet(&ds, opts, out).map_err(|e| e.to_string())?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn generate(a: &GenerateArgs) -> Result<(), String> {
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
    let summary = texavatars::synth::generate(&config, &a.out).map_err(|e| e.to_string())?;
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

/// Ctrl-C sets the returned flag: the training loop finishes its submission, checkpoints and
/// returns. A second Ctrl-C exits at once (no checkpoint; the last periodic one stays valid).
fn stop_on_ctrl_c() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>, String> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, std::sync::atomic::Ordering::SeqCst) {
            std::process::exit(i32::from(EXIT_INTERRUPTED));
        }
        eprintln!("\nCtrl-C: finishing this iteration and writing a checkpoint (Ctrl-C again to quit without one)");
    })
    .map_err(|e| format!("installing the Ctrl-C handler: {e}"))?;
    Ok(stop)
}

fn demo(a: &DemoArgs) -> Result<std::process::ExitCode, String> {
    use texavatars::demo::{run_demo, DemoOptions, REQUIRED_MARGIN_DB};
    let ctx = engine::Context::headless().map_err(|e| e.to_string())?;
    eprintln!("demo: device {}", ctx.caps().device_name);
    let stop = stop_on_ctrl_c()?;
    let opts = DemoOptions { out: a.out.clone(), iterations: a.iterations, size: a.size, stop: Some(stop), ..DemoOptions::default() };
    let Some(report) = run_demo(&ctx, &opts)? else {
        return Ok(std::process::ExitCode::from(EXIT_INTERRUPTED));
    };
    println!("{}", report.table());
    let run = a.out.join("run");
    println!(
        "wrote {}: comparison.png (ground truth | render | error), demo.json; {}: loss_curve.png, final_render.png, profile.txt, trace.json, summary.json, eval_novel_view.json",
        a.out.display(),
        run.display()
    );
    if report.margin_db() < REQUIRED_MARGIN_DB {
        return Err(format!("the novel-view PSNR is only {:.2} dB above the constant colour (required {REQUIRED_MARGIN_DB} dB)", report.margin_db()));
    }
    Ok(std::process::ExitCode::SUCCESS)
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let mut exit = std::process::ExitCode::SUCCESS;
    let result = match cli.command {
        Command::Selfcheck(a) => texavatars::selfcheck::run_with(&texavatars::selfcheck::SelfcheckOptions {
            iterations: a.iterations.max(1),
            trace: a.trace,
        }),
        Command::Generate(a) => generate(&a),
        Command::Kernel(a) => texavatars::kernel_runner::cli::run(&a),
        Command::ContactSheet(a) => sheet(
            &a.data,
            &a.out,
            &texavatars::contact_sheet::SheetOptions { tile_height: a.tile, frame: a.frame, camera: a.camera, ..Default::default() },
        ),
        Command::Validate { data } => texavatars::dataset::load(&data).map(|ds| {
            eprintln!(
                "{}: ok ({} cameras, {} frames, {} train views)",
                data.display(),
                ds.cameras.len(),
                ds.frames.len(),
                ds.views(&ds.splits.train).len()
            );
        }).map_err(|e| e.to_string()),
        Command::Import(c) => import(c),
        Command::Demo(a) => demo(&a).map(|code| exit = code),
        Command::Train(a) => train(a).map(|code| exit = code),
        Command::Export(a) => export(&a),
        Command::Render(a) => render(a),
        Command::Eval(a) => eval(&a),
        Command::Profile(a) => profile(a),
        Command::Config(a) => resolve_config(&a.preset, a.config.as_deref()).map(|c| println!("{}", c.to_json())),
    };
    match result {
        Ok(()) => exit,
        Err(message) => {
            eprintln!("error: {message}");
            std::process::ExitCode::FAILURE
        }
    }
}
