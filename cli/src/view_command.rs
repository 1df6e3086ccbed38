//! `texavatars view`: the argument parsing and the summary of [`viewer::run`].

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The avatar file (`texavatars export --avatar`).
    #[arg(long)]
    avatar: PathBuf,
    /// A driving sequence: a dataset directory (its tracked meshes and codes) or a
    /// FLAME-parameter `.npz` (with --flame).
    #[arg(long, value_name = "SEQ")]
    drive: Option<PathBuf>,
    /// A FLAME model file: pose the avatar by FLAME parameters in its own shape (the sliders
    /// then move the mesh; without it they move the decoders' codes only).
    #[arg(long, value_name = "MODEL")]
    flame: Option<PathBuf>,
    /// The window's size, e.g. `1280x720` (default: the camera's training size).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// The training camera to start from (default: the avatar's first).
    #[arg(long, value_name = "ID")]
    camera: Option<String>,
    /// The sequence index to start at.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// Start paused.
    #[arg(long)]
    paused: bool,
    /// Hold a slider pose from the start (paused): `neutral`, or NAME=VALUE pairs such as
    /// `psi0=1.5,jaw_open=0.3,neck_yaw=-0.2` (psi0..psi9, jaw_open, jaw_sideways, neck_pitch,
    /// neck_yaw, neck_roll; radians), sliders not named at 0.
    #[arg(long, value_name = "SPEC", value_parser = viewer::scene::Pose::parse)]
    pose: Option<viewer::scene::Pose>,
    /// Render N frames, then exit (playback steps one sequence frame per rendered frame).
    #[arg(long, value_name = "N")]
    frames: Option<u64>,
    /// Save the presented image here: after the last of --frames, on S, and when the window
    /// closes (without --frames). Default for S: texavatars-view-NNN.png.
    #[arg(long, value_name = "OUT.png")]
    screenshot: Option<PathBuf>,
    /// Start orbited by YAW,PITCH degrees about the head (as a mouse drag would).
    #[arg(long, value_name = "YAW,PITCH", value_parser = parse_orbit, default_value = "0,0")]
    orbit: [f32; 2],
    /// Start with the controls hidden (H shows them).
    #[arg(long)]
    hide_ui: bool,
    /// Wait for vertical blank (default: present as fast as frames are made).
    #[arg(long)]
    vsync: bool,
    /// Playback rate, sequence frames per second.
    #[arg(long, default_value_t = 25.0)]
    playback_fps: f64,
    /// Write the session's numbers (frames, fps, GPU ms per stage, device) here as JSON.
    #[arg(long, value_name = "OUT.json")]
    stats: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("{s:?}: expected WxH, e.g. 1280x720"))?;
    let side = |v: &str| v.trim().parse::<u32>().map_err(|e| format!("{s:?}: {v:?} is not a size ({e})"));
    Ok((side(w)?, side(h)?))
}

fn parse_orbit(s: &str) -> Result<[f32; 2], String> {
    let (y, p) = s.split_once(',').ok_or_else(|| format!("{s:?}: expected YAW,PITCH in degrees"))?;
    let angle = |v: &str| match v.trim().parse::<f32>() {
        Ok(a) if a.is_finite() => Ok(a),
        _ => Err(format!("{s:?}: {v:?} is not a finite angle")),
    };
    Ok([angle(y)?, angle(p)?])
}

pub fn view(a: ViewArgs) -> ExitCode {
    // Refused before the window opens, not after the session it would describe.
    if let Some(stats) = &a.stats {
        let dir = stats.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
        if !dir.is_dir() {
            eprintln!("error: --stats {}: the directory {} does not exist", stats.display(), dir.display());
            return ExitCode::FAILURE;
        }
    }
    let opts = viewer::ViewOptions {
        avatar: a.avatar,
        drive: a.drive,
        flame: a.flame,
        size: a.size,
        camera: a.camera,
        frame: a.frame,
        paused: a.paused,
        pose: a.pose,
        frames: a.frames,
        screenshot: a.screenshot,
        orbit: a.orbit,
        hide_ui: a.hide_ui,
        vsync: a.vsync,
        playback_fps: a.playback_fps,
    };
    let summary = match viewer::run(opts) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(e.exit_code());
        }
    };
    eprintln!(
        "view: {} frames in {:.1} s ({:.1} fps at the end, {:.1} mean after the first frame; {}×{} on {}, {}, {}); GPU ms per frame: decoders {:.2}, lift + sample {:.2}, splatting {:.2}, present pack {:.2}",
        summary.frames,
        summary.seconds,
        summary.fps,
        summary.mean_fps,
        summary.size.0,
        summary.size.1,
        summary.device,
        summary.present_mode,
        summary.format,
        summary.stage_ms[0],
        summary.stage_ms[1],
        summary.stage_ms[2],
        summary.stage_ms[3],
    );
    for path in &summary.screenshots {
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = &a.stats {
        let mut json = serde_json::to_value(&summary).unwrap_or_default();
        json["orbit_degrees"] = serde_json::json!([summary.orbit.yaw.to_degrees(), summary.orbit.pitch.to_degrees()]);
        json["zoom"] = serde_json::json!(summary.orbit.zoom);
        let text = serde_json::to_string_pretty(&json).unwrap_or_default() + "\n";
        if let Err(e) = texavatars::write_atomic(path, text.as_bytes()) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}
