//! `texavatars view`: an avatar file in a window, rendered every frame by the forward-only
//! runtime on the engine's own device and presented through a swapchain of that device.
//!
//! - Input: an avatar file (`texavatars export --avatar`), checked before any window opens; an
//!   optional driving sequence (a dataset directory or a FLAME `.npz`, with `flame` a FLAME
//!   model file) — [`scene`].
//! - Window: winit (X11 or Wayland); the render is the runtime's planar RGB image at the
//!   window's size, packed and copied into the swapchain image, with the egui controls drawn
//!   over it in the engine's render pass ([`engine::present`], [`overlay`]).
//! - Controls: orbit / pan / zoom with the mouse, R to reset, 1–9 for the training cameras
//!   ([`orbit`]); play / pause / step; expression, jaw and neck sliders and "reset to neutral"
//!   ([`ui`]); on screen the frame rate and the GPU time of decoders, lift + sample, splatting
//!   and the present pack ([`timings`]).
//! - Scripted use: `frames` renders that many frames and exits, `screenshot` saves the
//!   presented image (after the last counted frame, on S, or when the window closes),
//!   `orbit` starts orbited — what the tests drive under Xvfb.
//!
//! Errors carry the exit code of the command ([`ViewError::exit_code`]): no display, no way to
//! present, bad input and GPU failures each have their own, and none of them hangs.

mod app;
pub mod error;
pub mod orbit;
pub mod overlay;
pub mod scene;
pub mod timings;
pub mod ui;

use std::path::PathBuf;

pub use error::{Result, ViewError};
pub use orbit::Orbit;

/// What to view and how.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// The avatar file.
    pub avatar: PathBuf,
    /// A driving sequence: a dataset directory or a FLAME-parameter `.npz`.
    pub drive: Option<PathBuf>,
    /// A FLAME model file: pose by FLAME parameters in the avatar's own shape.
    pub flame: Option<PathBuf>,
    /// The window's size in pixels (default: the camera's training size).
    pub size: Option<(u32, u32)>,
    /// The training camera to start from (default: the first).
    pub camera: Option<String>,
    /// The sequence index to start at.
    pub frame: usize,
    /// Start paused.
    pub paused: bool,
    /// Hold this slider pose from the start (playback paused).
    pub pose: Option<scene::Pose>,
    /// Render this many frames, then exit (playback then steps one frame per rendered frame).
    pub frames: Option<u64>,
    /// Where screenshots go.
    pub screenshot: Option<PathBuf>,
    /// The starting orbit `[yaw, pitch]` in degrees.
    pub orbit: [f32; 2],
    /// Start with the controls hidden.
    pub hide_ui: bool,
    /// Wait for vertical blank.
    pub vsync: bool,
    /// Playback rate in sequence frames per second.
    pub playback_fps: f64,
}

/// What a viewing session did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ViewSummary {
    /// Frames presented.
    pub frames: u64,
    /// Seconds the window was open.
    pub seconds: f64,
    /// Frames per second over the whole session.
    pub mean_fps: f64,
    /// Frames per second over the last full second (0 if shorter).
    pub last_fps: f64,
    /// Frames per second at the end, from the smoothed frame interval.
    pub fps: f64,
    /// Smoothed GPU milliseconds per stage ([`timings::STAGES`]).
    pub stage_ms: [f64; 4],
    /// The engine's device.
    pub device: String,
    /// The swapchain's present mode.
    pub present_mode: String,
    /// The swapchain's format.
    pub format: String,
    /// The last frame's size in pixels.
    pub size: (u32, u32),
    /// The camera's orbit at the end.
    #[serde(skip)]
    pub orbit: Orbit,
    /// The base camera at the end.
    pub camera: String,
    /// The sequence timestep shown at the end.
    pub timestep: Option<u32>,
    /// Screenshots written.
    pub screenshots: Vec<PathBuf>,
    /// Redraws skipped because the window was fully covered, minimized or had no area.
    pub idle_redraws: u64,
}

fn display_available() -> bool {
    let set = |k: &str| std::env::var_os(k).is_some_and(|v| !v.is_empty());
    set("DISPLAY") || set("WAYLAND_DISPLAY")
}

/// Opens the window and runs until it is closed (or `frames` were rendered).
pub fn run(opts: ViewOptions) -> Result<ViewSummary> {
    // Refuse damaged input before any window opens.
    let file = avatar::AvatarFile::read(&opts.avatar)?;
    for (what, path) in [("driving sequence", &opts.drive), ("FLAME model", &opts.flame)] {
        if let Some(p) = path.as_ref().filter(|p| !p.exists()) {
            return Err(ViewError::Input(format!("the {what} {} does not exist", p.display())));
        }
    }
    if let Some((w, h)) = opts.size {
        if w == 0 || h == 0 || w > avatar::MAX_IMAGE_SIDE || h > avatar::MAX_IMAGE_SIDE {
            return Err(ViewError::Input(format!(
                "--size {w}x{h}: each side must lie in 1..={}",
                avatar::MAX_IMAGE_SIDE
            )));
        }
    }
    if !(opts.playback_fps.is_finite() && opts.playback_fps > 0.0) {
        return Err(ViewError::Input(format!(
            "--playback-fps {}: the rate must be a positive number of frames per second",
            opts.playback_fps
        )));
    }
    if opts.frames == Some(0) {
        return Err(ViewError::Input("--frames 0: render at least one frame".into()));
    }
    if !display_available() {
        return Err(ViewError::NoDisplay(
            "neither DISPLAY nor WAYLAND_DISPLAY is set; run it in a desktop session, or under a virtual X server \
             (`xvfb-run -a texavatars view …`, Debian/Ubuntu package xvfb)"
                .into(),
        ));
    }
    let event_loop = winit::event_loop::EventLoop::new()
        .map_err(|e| ViewError::NoDisplay(format!("the window system could not be reached: {e}")))?;
    let mut app = app::App::new(opts, file);
    event_loop.run_app(&mut app).map_err(|e| ViewError::Window(e.to_string()))?;
    if let Some(e) = app.error.take() {
        return Err(e);
    }
    app.summary.take().ok_or_else(|| ViewError::Window("the window closed before it opened".into()))
}
