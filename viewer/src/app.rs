//! The window and its frame loop (winit's application handler): input to camera, playback and
//! UI; per frame acquire → render + pack → UI → present; screenshots; a clean shutdown.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use avatar::{Avatar, AvatarFile};
use data::camera::Camera;
use engine::{Context, ContextOptions, Presenter, PresenterOptions, Screenshot};
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use crate::error::{Result, ViewError};
use crate::orbit::{fit_camera, Orbit};
use crate::overlay::Overlay;
use crate::scene::Scene;
use crate::timings::Timings;
use crate::{ui, ViewOptions, ViewSummary};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Drag {
    Orbit,
    Pan,
}

/// Everything that lives while the window is open. Field order is drop order: the UI renderer
/// and the presenter go before the scene's buffers, the context and the window.
struct Running {
    overlay: Overlay,
    presenter: Presenter,
    scene: Scene,
    ctx: Context,
    window: Arc<Window>,
    cameras: Vec<Camera>,
    camera_ids: Vec<String>,
    camera: usize,
    orbit: Orbit,
    timings: Timings,
    cursor: Option<(f64, f64)>,
    drag: Option<Drag>,
    playback_clock: Instant,
    playback_debt: f64,
    screenshots: Vec<PathBuf>,
    screenshot_wanted: bool,
    last_extent: (u32, u32),
    /// The window is fully covered (or minimized, where the window system says so).
    occluded: bool,
    /// Redraws skipped because the window was occluded or had no area.
    idle_redraws: u64,
}

impl Drop for Running {
    fn drop(&mut self) {
        // The UI renderer frees its Vulkan objects without waiting: the device must be idle.
        let _ = self.presenter.wait_idle();
    }
}

/// The winit application (see the module docs).
pub(crate) struct App {
    opts: ViewOptions,
    file: Option<AvatarFile>,
    running: Option<Running>,
    pub error: Option<ViewError>,
    pub summary: Option<ViewSummary>,
}

impl App {
    pub(crate) fn new(opts: ViewOptions, file: AvatarFile) -> Self {
        Self { opts, file: Some(file), running: None, error: None, summary: None }
    }

    fn fail(&mut self, el: &ActiveEventLoop, e: ViewError) {
        if self.error.is_none() {
            self.error = Some(e);
        }
        el.exit();
    }

    fn open(&mut self, el: &ActiveEventLoop) -> Result<Running> {
        let file = self.file.take().ok_or_else(|| ViewError::Window("the window was opened twice".into()))?;
        let opts = &self.opts;
        let camera_ids: Vec<String> = file.cameras.iter().map(|c| c.id.clone()).collect();
        let camera = match &opts.camera {
            None => 0,
            Some(id) => camera_ids.iter().position(|c| c == id).ok_or_else(|| {
                ViewError::Input(format!("the avatar has no camera {id:?} (its cameras: {})", camera_ids.join(", ")))
            })?,
        };
        let cameras: Vec<Camera> = camera_ids.iter().filter_map(|id| file.training_camera(id)).collect();
        let first = cameras.get(camera).ok_or_else(|| ViewError::Input("the avatar file has no cameras".into()))?;
        let size = opts.size.unwrap_or((first.width, first.height));
        let attributes = Window::default_attributes()
            .with_title("texavatars view")
            .with_inner_size(winit::dpi::PhysicalSize::new(size.0, size.1))
            .with_visible(false);
        let window = Arc::new(el.create_window(attributes).map_err(|e| ViewError::Window(e.to_string()))?);
        let ctx = Context::for_window(ContextOptions::from_env()?, window.clone())?;
        let avatar = Avatar::from_file(&ctx, file)?;
        let mut scene = Scene::new(&ctx, avatar, opts.drive.as_deref(), opts.flame.as_deref(), opts.frame)?;
        scene.playing = !opts.paused && !scene.is_empty();
        if let Some(pose) = opts.pose {
            scene.hold(pose);
        }
        let inner = window.inner_size();
        let presenter = Presenter::new(&ctx, (inner.width, inner.height), PresenterOptions { vsync: opts.vsync })?;
        let overlay = {
            let mut o = Overlay::new(&window, &ctx, &presenter)?;
            o.visible = !opts.hide_ui;
            o
        };
        let orbit = Orbit { yaw: opts.orbit[0].to_radians(), pitch: opts.orbit[1].to_radians(), ..Orbit::default() };
        window.set_visible(true);
        Ok(Running {
            overlay,
            presenter,
            scene,
            ctx,
            window,
            cameras,
            camera_ids,
            camera,
            orbit,
            timings: Timings::default(),
            cursor: None,
            drag: None,
            playback_clock: Instant::now(),
            playback_debt: 0.0,
            screenshots: Vec::new(),
            screenshot_wanted: false,
            last_extent: size,
            occluded: false,
            idle_redraws: 0,
        })
    }
}

impl Running {
    fn advance_playback(&mut self, fixed_steps: bool, fps: f64) {
        let now = Instant::now();
        let dt = now.duration_since(self.playback_clock).as_secs_f64();
        self.playback_clock = now;
        // The first frame shows the starting frame; the time spent opening is not played.
        if !self.scene.playing || self.timings.frames == 0 {
            self.playback_debt = 0.0;
            return;
        }
        if fixed_steps {
            // Counted frames (`--frames`): one sequence frame per rendered frame, reproducibly.
            self.scene.step(1);
            return;
        }
        self.playback_debt += dt * fps;
        let steps = self.playback_debt.floor();
        self.playback_debt -= steps;
        self.scene.step(steps as i64);
    }

    /// Renders and presents one frame; returns its screenshot when `capture` is set. `None`
    /// when the window has no area.
    fn frame(&mut self, capture: bool) -> Result<Option<Option<Screenshot>>> {
        let Some(frame) = self.presenter.acquire()? else { return Ok(None) };
        self.overlay.after_frame()?;
        let (w, h) = frame.extent();
        self.last_extent = (w, h);
        let base = fit_camera(&self.cameras[self.camera], w, h);
        let camera = self.orbit.apply(&base, self.scene.target());
        let mut scopes = Vec::new();
        for _ in 0..2 {
            let mut rec = self.ctx.recorder()?;
            self.scene.record(&self.ctx, &mut rec, &camera)?;
            self.presenter.record_pack(&mut rec, &frame, self.scene.image());
            scopes = self.ctx.submit(rec)?.wait()?;
            // The bins grew for a frame that overflowed them: render it again, complete.
            if self.scene.finish(&self.ctx)? {
                break;
            }
        }
        self.timings.frame(&scopes);
        let mut requests = ui::Requests::default();
        {
            let (scene, orbit, timings) = (&mut self.scene, &mut self.orbit, &self.timings);
            let (camera, camera_ids, device) = (self.camera, &self.camera_ids[..], &self.ctx.caps().device_name[..]);
            self.overlay.run(&self.window, &self.presenter, |egui| {
                let panel = ui::Panel { scene, orbit, camera, camera_ids, timings, device, size: (w, h) };
                requests = ui::show(egui, panel);
            })?;
        }
        if let Some(k) = requests.camera {
            self.select_camera(k);
        }
        self.screenshot_wanted |= requests.screenshot;
        let mut overlay_error = None;
        let overlay = &mut self.overlay;
        let shot = self.presenter.present(
            frame,
            |cmd, extent| {
                if let Err(e) = overlay.draw(cmd, extent) {
                    overlay_error = Some(e);
                }
            },
            capture,
        )?;
        if let Some(e) = overlay_error {
            return Err(e);
        }
        Ok(Some(shot))
    }

    /// A redraw with nothing to show: counted, and a frame's time given back to the machine.
    fn idle(&mut self) {
        self.idle_redraws += 1;
        std::thread::sleep(std::time::Duration::from_millis(16));
    }

    fn select_camera(&mut self, k: usize) {
        if k < self.cameras.len() {
            self.camera = k;
            self.orbit = Orbit::default();
        }
    }

    fn save(&mut self, shot: &Screenshot, path: PathBuf) -> Result<()> {
        let png = data::dataset::encode_png(&shot.rgb, shot.width, shot.height)
            .map_err(|e| ViewError::Input(format!("{}: encoding the screenshot: {e}", path.display())))?;
        data::write_atomic(&path, &png).map_err(|source| ViewError::Io { path: path.clone(), source })?;
        self.screenshots.push(path);
        Ok(())
    }

    fn screenshot_path(&self, opts: &ViewOptions) -> PathBuf {
        opts.screenshot
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("texavatars-view-{:03}.png", self.screenshots.len())))
    }

    /// Renders one more frame and saves it (a closing window with `--screenshot`).
    fn final_screenshot(&mut self, opts: &ViewOptions) -> Result<()> {
        if let Some(Some(shot)) = self.frame(true)? {
            let path = self.screenshot_path(opts);
            self.save(&shot, path)?;
        }
        Ok(())
    }

    /// Acts on a pressed key; true when it asks to quit.
    fn key(&mut self, key: &Key) -> bool {
        match key {
            Key::Named(NamedKey::Escape) => return true,
            Key::Named(NamedKey::Space) if !self.scene.is_empty() => {
                if self.scene.playing {
                    self.scene.playing = false;
                } else {
                    self.scene.play();
                }
            }
            Key::Named(NamedKey::ArrowRight) => {
                self.scene.playing = false;
                self.scene.step(1);
            }
            Key::Named(NamedKey::ArrowLeft) => {
                self.scene.playing = false;
                self.scene.step(-1);
            }
            Key::Named(NamedKey::F12) => self.screenshot_wanted = true,
            Key::Character(c) => match c.as_str() {
                "r" | "R" => self.orbit = Orbit::default(),
                "h" | "H" => self.overlay.visible = !self.overlay.visible,
                "s" | "S" => self.screenshot_wanted = true,
                d if d.len() == 1 && ("1"..="9").contains(&d) => {
                    self.select_camera(d.parse::<usize>().unwrap_or(1) - 1);
                }
                _ => {}
            },
            _ => {}
        }
        false
    }

    fn pointer(&mut self, event: &WindowEvent, over_ui: bool) {
        match *event {
            WindowEvent::MouseInput { state: ElementState::Released, .. } => self.drag = None,
            WindowEvent::MouseInput { state: ElementState::Pressed, button, .. } if !over_ui => {
                self.drag = match button {
                    MouseButton::Left => Some(Drag::Orbit),
                    MouseButton::Right | MouseButton::Middle => Some(Drag::Pan),
                    _ => None,
                };
            }
            WindowEvent::CursorMoved { position, .. } => {
                if let (Some((x0, y0)), Some(drag)) = (self.cursor, self.drag) {
                    let (dx, dy) = ((position.x - x0) as f32, (position.y - y0) as f32);
                    match drag {
                        Drag::Orbit => self.orbit.drag(dx, dy),
                        Drag::Pan => self.orbit.pan_by(dx, dy, self.last_extent.1),
                    }
                }
                self.cursor = Some((position.x, position.y));
            }
            WindowEvent::CursorLeft { .. } => self.cursor = None,
            WindowEvent::MouseWheel { delta, .. } if !over_ui => match delta {
                MouseScrollDelta::LineDelta(_, y) => self.orbit.zoom_by(y),
                MouseScrollDelta::PixelDelta(p) => self.orbit.zoom_by(p.y as f32 / 50.0),
            },
            _ => {}
        }
    }
}

impl App {
    fn redraw(&mut self, el: &ActiveEventLoop) -> Result<()> {
        let opts = &self.opts;
        let Some(run) = self.running.as_mut() else { return Ok(()) };
        // Nothing to see: no rendering (counted frames still render, so a script always ends).
        if run.occluded && opts.frames.is_none() && !run.screenshot_wanted {
            run.idle();
            return Ok(());
        }
        run.advance_playback(opts.frames.is_some(), opts.playback_fps);
        let last = opts.frames.is_some_and(|n| run.timings.frames + 1 >= n);
        let capture = (last && opts.screenshot.is_some()) || run.screenshot_wanted;
        match run.frame(capture)? {
            None => run.idle(),
            Some(shot) => {
                if let Some(shot) = shot {
                    run.screenshot_wanted = false;
                    let path = run.screenshot_path(opts);
                    run.save(&shot, path)?;
                }
                if last {
                    el.exit();
                }
            }
        }
        Ok(())
    }

    fn close(&mut self, el: &ActiveEventLoop) -> Result<()> {
        if let (Some(run), None) = (self.running.as_mut(), self.opts.frames) {
            if self.opts.screenshot.is_some() {
                run.final_screenshot(&self.opts)?;
            }
        }
        el.exit();
        Ok(())
    }

    fn take_summary(&mut self) {
        let Some(run) = &self.running else { return };
        self.summary = Some(ViewSummary {
            frames: run.timings.frames,
            seconds: run.timings.seconds(),
            mean_fps: run.timings.mean_fps(),
            last_fps: run.timings.fps_last_second,
            fps: run.timings.fps,
            stage_ms: run.timings.stage_ms,
            device: run.ctx.caps().device_name.clone(),
            present_mode: format!("{:?}", run.presenter.present_mode()),
            format: format!("{:?}", run.presenter.format()),
            size: run.last_extent,
            orbit: run.orbit,
            camera: run.camera_ids[run.camera].clone(),
            timestep: run.scene.timestep(),
            screenshots: run.screenshots.clone(),
            idle_redraws: run.idle_redraws,
        });
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.running.is_some() || self.error.is_some() {
            return;
        }
        el.set_control_flow(ControlFlow::Poll);
        match self.open(el) {
            Ok(run) => self.running = Some(run),
            Err(e) => self.fail(el, e),
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        if self.error.is_some() {
            return;
        }
        let result = match &event {
            WindowEvent::CloseRequested => self.close(el),
            WindowEvent::RedrawRequested => self.redraw(el),
            WindowEvent::Occluded(occluded) => {
                if let Some(run) = self.running.as_mut() {
                    run.occluded = *occluded;
                }
                Ok(())
            }
            WindowEvent::Resized(size) => {
                if let Some(run) = self.running.as_mut() {
                    run.presenter.resize((size.width, size.height));
                    run.overlay.on_event(&run.window, &event);
                }
                Ok(())
            }
            _ => {
                let mut quit = false;
                if let Some(run) = self.running.as_mut() {
                    run.overlay.on_event(&run.window, &event);
                    let over_ui = run.cursor.is_some_and(|(x, y)| run.overlay.covers(x, y));
                    run.pointer(&event, over_ui);
                    if let WindowEvent::KeyboardInput { event: key, .. } = &event {
                        if key.state == ElementState::Pressed && !run.overlay.wants_keyboard() {
                            quit = run.key(&key.logical_key);
                        }
                    }
                }
                if quit {
                    self.close(el)
                } else {
                    Ok(())
                }
            }
        };
        if let Err(e) = result {
            self.fail(el, e);
        }
    }

    fn about_to_wait(&mut self, _el: &ActiveEventLoop) {
        if let Some(run) = &self.running {
            run.window.request_redraw();
        }
    }

    fn exiting(&mut self, _el: &ActiveEventLoop) {
        self.take_summary();
        // Vulkan objects and the window go while the event loop still runs.
        self.running = None;
    }
}
