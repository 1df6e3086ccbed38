//! The `texavatars` subcommands that work on a trained run directory (or, for `profile`, on a
//! dataset too): `export`, `render`, `eval`, `profile`, and the study of several (`ablate`) —
//! their arguments and the glue to the libraries (`texavatars::export`,
//! `texavatars::train::{render, eval, profile}`, `texavatars::ablate`). Part of the binary
//! only; `main.rs` holds the command list and the other subcommands.

use std::path::PathBuf;

use clap::Args;
use texavatars_cli::bar::Bar;

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("what").required(true).args(["avatar", "out"])))]
pub struct ExportArgs {
    /// The run directory written by `train` (its checkpoint.bin is used).
    #[arg(long)]
    run: PathBuf,
    /// Write the whole avatar as one safetensors file (decoders, template, configuration,
    /// cameras) for `texavatars play` and the runtime, instead of one frame's PLY.
    #[arg(long, value_name = "OUT.safetensors", conflicts_with_all = ["frame", "out", "camera"])]
    avatar: Option<PathBuf>,
    /// The frame to export as PLY, by its timestep in the dataset.
    #[arg(long, requires = "out")]
    frame: Option<u32>,
    /// The PLY file to write (with --frame).
    #[arg(long, requires = "frame")]
    out: Option<PathBuf>,
    /// Camera id whose view direction colours the Gaussians (default: the first training
    /// camera).
    #[arg(long)]
    camera: Option<String>,
    /// The dataset (default: the directory the run was trained on).
    #[arg(long)]
    data: Option<PathBuf>,
}

pub fn export(a: &ExportArgs) -> texavatars::Result<()> {
    if let Some(out) = &a.avatar {
        let s = texavatars::export::avatar::export_avatar(&a.run, a.data.as_deref(), out, &mut Bar::new(true))?;
        eprintln!(
            "wrote the avatar of iteration {} ({} decoder parameters, {:.1} MiB) to {}",
            s.iteration,
            s.parameters,
            s.bytes as f64 / (1u64 << 20) as f64,
            out.display()
        );
        return Ok(());
    }
    // clap's argument group and `requires` guarantee both.
    let (Some(frame), Some(out)) = (a.frame, a.out.clone()) else {
        return Err(texavatars::Error::input("give --avatar OUT.safetensors, or --frame T with --out FILE.ply"));
    };
    let ctx = engine::Context::headless()?;
    let opts = texavatars::export::frame::ExportOptions {
        run: a.run.clone(),
        data: a.data.clone(),
        frame,
        camera: a.camera.clone(),
        out: out.clone(),
    };
    let s = texavatars::export::frame::export_frame(&ctx, &opts, &mut Bar::new(true))?;
    eprintln!(
        "wrote {} Gaussians of frame {} (iteration {}, colours seen from camera {}) to {} ({:.0} ms decoding, {:.0} ms writing)",
        s.gaussians, frame, s.iteration, s.camera, out.display(), 1e3 * s.compute_seconds, 1e3 * s.write_seconds
    );
    Ok(())
}

#[derive(Debug, Args)]
pub struct RenderArgs {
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
    /// A FLAME model file (docs/flame.md): with --drive, transfer OTHER's FLAME expression and
    /// pose onto the avatar's own shape when both datasets carry FLAME parameters (else its
    /// tracked meshes drive, and the command says why).
    #[arg(long, value_name = "MODEL", requires = "drive")]
    flame: Option<PathBuf>,
    /// Output directory (default: RUN/renders, or RUN/reenact_<OTHER's directory name> with
    /// --drive). Files of the same name are replaced.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write render | ground truth side by side (twice as wide); not with --drive.
    #[arg(long, conflicts_with = "drive")]
    with_truth: bool,
}

pub fn render(a: RenderArgs) -> texavatars::Result<()> {
    let ctx = engine::Context::headless()?;
    let opts = texavatars::train::render::RenderOptions {
        run: a.run,
        data: a.data,
        frames: a.frames,
        cameras: a.camera,
        drive: a.drive,
        flame: a.flame,
        out: a.out,
        with_truth: a.with_truth,
    };
    let s = texavatars::train::render::render_run(&ctx, &opts, &mut Bar::new(true))?;
    if let Some(mode) = &s.mode {
        eprintln!("driving mode: {mode}");
    }
    eprintln!(
        "{}; {}x{}, iteration {}) to {} in {:.1} s ({:.0} ms per render)",
        wrote(s.images, s.frames, &s.cameras),
        s.size.0,
        s.size.1,
        s.iteration,
        s.out.display(),
        s.seconds,
        1e3 * s.render_seconds / s.images.max(1) as f64
    );
    Ok(())
}

/// How `render` and `play` open their summary line: what they wrote, of which frames and cameras.
fn wrote(images: usize, frames: usize, cameras: &[String]) -> String {
    format!("wrote {images} images ({frames} frames x {} cameras: {}", cameras.len(), cameras.join(", "))
}

#[derive(Debug, Args)]
pub struct PlayArgs {
    /// The avatar file (`texavatars export --run RUN --avatar FILE`).
    #[arg(long)]
    avatar: PathBuf,
    /// The driving sequence: a dataset v1 directory whose tracked meshes and expression/pose
    /// codes drive the avatar (its template must have the avatar's vertices and faces), or a
    /// FLAME-parameter sequence (.npz: expr, rotation, neck_pose, jaw_pose, eyes_pose,
    /// translation, one row per timestep) with --flame.
    #[arg(long, value_name = "SEQ")]
    drive: PathBuf,
    /// A FLAME model file (docs/flame.md): pose the avatar by SEQ's FLAME parameters in its own
    /// shape (a dataset SEQ without them drives by its tracked meshes; the command says which).
    #[arg(long, value_name = "MODEL")]
    flame: Option<PathBuf>,
    /// Training-camera ids of the avatar, comma-separated (default: the first).
    #[arg(long, value_name = "ID[,ID..]", value_delimiter = ',')]
    camera: Vec<String>,
    /// Timesteps of SEQ: a comma list with inclusive ranges, e.g. `0,3,10-20` (default: all).
    #[arg(long, value_name = "SPEC")]
    frames: Option<String>,
    /// Output directory (files of the same name are replaced).
    #[arg(long)]
    out: PathBuf,
}

pub fn play(a: PlayArgs) -> texavatars::Result<()> {
    let ctx = engine::Context::headless()?;
    let opts = texavatars::play::PlayOptions {
        avatar: a.avatar,
        drive: a.drive,
        flame: a.flame,
        frames: a.frames,
        cameras: a.camera,
        out: a.out.clone(),
    };
    let mut bar = Bar::new(true);
    let s = texavatars::play::play(&ctx, &opts, &mut bar)?;
    drop(bar);
    eprintln!("driving mode: {}", s.mode);
    eprintln!(
        "{}) to {} in {:.1} s ({:.0} ms per frame in the runtime, {:.1} MiB of GPU memory)",
        wrote(s.images, s.frames, &s.cameras),
        a.out.display(),
        s.seconds,
        1e3 * s.render_seconds / s.images.max(1) as f64,
        s.gpu_bytes as f64 / (1u64 << 20) as f64
    );
    Ok(())
}

#[derive(Debug, Args)]
pub struct EvalArgs {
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
    /// Instead: PSNR and SSIM at these multiples of the training resolution, comma-separated
    /// (e.g. `0.5,1,2`), against the dataset's images box-filtered to each size; a scale past
    /// the dataset's resolution, or one no whole box filter makes, is refused. Writes
    /// RUN/eval_<split>_scales.json.
    #[arg(long, value_delimiter = ',', conflicts_with = "lpips_views")]
    scales: Vec<f64>,
}

pub fn eval(a: &EvalArgs) -> texavatars::Result<()> {
    let ctx = engine::Context::headless()?;
    if !a.scales.is_empty() {
        use texavatars::train::eval_scales::{evaluate_scales, report_path, ScalesOptions};
        let opts = ScalesOptions {
            run: a.run.clone(),
            data: a.data.clone(),
            split: a.split.clone(),
            max_views: a.max_views,
            scales: a.scales.clone(),
        };
        let report = evaluate_scales(&ctx, &opts, &mut Bar::new(true))?;
        print!("{}", report.table());
        eprintln!("wrote {}", report_path(&a.run, &a.split).display());
        return Ok(());
    }
    let opts = texavatars::train::eval::EvalOptions {
        run: a.run.clone(),
        data: a.data.clone(),
        split: a.split.clone(),
        max_views: a.max_views,
        lpips_views: a.lpips_views,
    };
    let report = texavatars::train::eval::evaluate_run(&ctx, &opts, &mut Bar::new(true))?;
    print!("{}", report.table());
    eprintln!("wrote {}", texavatars::train::eval::report_path(&a.run, &a.split).display());
    Ok(())
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["run", "data"])))]
pub struct ProfileArgs {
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

fn at_least_one(s: &str) -> texavatars::Result<u32> {
    match s.parse::<u32>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(texavatars::Error::input("expected a whole number of at least 1")),
    }
}

pub fn profile(a: ProfileArgs) -> texavatars::Result<()> {
    use texavatars::train::profile::{ProfileOptions, ProfileSource};
    let (source, out) = match (a.run, a.data) {
        (Some(run), None) => (ProfileSource::Run(run.clone()), a.out.unwrap_or_else(|| run.join("profile"))),
        (None, Some(data)) => {
            let config = crate::resolve_config(a.preset.as_deref().unwrap_or("paper"), a.config.as_deref())?;
            (ProfileSource::Data(data, Box::new(config)), a.out.unwrap_or_else(|| PathBuf::from("profile")))
        }
        // clap's argument group already refuses both and neither.
        _ => return Err(texavatars::Error::input("give exactly one of --run and --data")),
    };
    let ctx = engine::Context::headless()?;
    let opts = ProfileOptions { source, iterations: a.iterations, warmup: a.warmup, out: out.clone() };
    let report = texavatars::train::profile::profile(&ctx, &opts, &mut Bar::new(true))?;
    print!("{}", report.table());
    eprintln!("wrote {}: profile.txt, profile.json, trace.json (open in ui.perfetto.dev)", out.display());
    Ok(())
}

#[derive(Debug, Args)]
pub struct AblateArgs {
    /// The dataset directory (format v1).
    #[arg(long)]
    data: PathBuf,
    /// The study's directory (created; an existing one is resumed).
    #[arg(long)]
    out: PathBuf,
    /// The method's base configuration: `paper` (the default) or `small` (for lavapipe).
    #[arg(long, default_value = "paper")]
    preset: String,
    /// A JSON file laid over the preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Iterations of every variant (default: the configuration's).
    #[arg(long)]
    iterations: Option<u32>,
    /// The variants, comma-separated (default: the paper's table, method, no_vgg, no_global_uv,
    /// no_jacobian, no_emotion); also mip2d and mip (the antialiasing filters added). The method
    /// is always trained.
    #[arg(long, value_delimiter = ',')]
    variants: Vec<String>,
    /// Evaluate at most this many views per split (0: all).
    #[arg(long, default_value_t = 0)]
    eval_views: usize,
    /// LPIPS on at most this many of the evaluated views (default: all; 0: none, and no VGG16
    /// weights needed).
    #[arg(long)]
    lpips_views: Option<usize>,
    /// Checkpoint every this many iterations (for resuming a stopped study).
    #[arg(long, default_value_t = 500)]
    checkpoint_every: u32,
    /// Also evaluate every variant's held-out camera at these multiples of the training size,
    /// comma-separated (e.g. `0.5,1,2`), as `eval --scales` does: a second table. Each is checked
    /// against the dataset's resolution before anything trains.
    #[arg(long, value_delimiter = ',')]
    scales: Vec<f64>,
}

pub fn ablate(a: AblateArgs) -> texavatars::Result<std::process::ExitCode> {
    use texavatars::ablate::{ablate, markdown, AblateOptions, Ablation, StudyEnd, PAPER};
    let mut method = crate::resolve_config(&a.preset, a.config.as_deref())?;
    if let Some(n) = a.iterations {
        method.iterations = n;
    }
    let variants = if a.variants.is_empty() {
        PAPER.to_vec()
    } else {
        a.variants.iter().map(|v| Ablation::parse(v.trim())).collect::<texavatars::Result<_>>()?
    };
    let ctx = engine::Context::headless()?;
    let opts = AblateOptions {
        data: a.data,
        out: a.out.clone(),
        method,
        variants,
        eval_views: a.eval_views,
        lpips_views: a.lpips_views,
        scales: a.scales,
        checkpoint_every: a.checkpoint_every,
        stop: Some(crate::stop_on_signal()?),
    };
    let ended = ablate(&ctx, &opts, &mut Bar::new(true))?;
    match ended {
        StudyEnd::Finished(study) => {
            print!("{}", markdown(&study));
            let dir = texavatars::run::StudyDir::new(&a.out);
            let files = [dir.table(), dir.results(), dir.sheet()].map(|f| f.display().to_string());
            eprintln!("wrote {}", files.join(", "));
            Ok(std::process::ExitCode::SUCCESS)
        }
        StudyEnd::Stopped => {
            eprintln!("stopped; run the same command again to resume the study in {}", a.out.display());
            Ok(std::process::ExitCode::from(crate::EXIT_INTERRUPTED))
        }
    }
}
