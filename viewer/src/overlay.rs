//! The UI layer: egui fed by the window's events (egui-winit) and drawn with ash
//! (egui-ash-renderer) inside the presenter's render pass, over the compute render.
//!
//! Per frame: [`Overlay::run`] builds the UI and tessellates it, uploading texture changes (the
//! font atlas) first; [`Overlay::draw`] records it into the presenter's pass;
//! [`Overlay::after_frame`] frees the textures egui let go of, once the frame completed. Hidden,
//! nothing is drawn and the render is presented alone.

use egui::epaint::ClippedPrimitive;
use egui::TextureId;
use engine::ash::vk;
use engine::{Context, Presenter};
use winit::window::Window;

use crate::error::{Result, ViewError};

/// egui, its input state and its Vulkan renderer.
pub struct Overlay {
    egui: egui::Context,
    input: egui_winit::State,
    renderer: egui_ash_renderer::Renderer,
    primitives: Vec<ClippedPrimitive>,
    pixels_per_point: f32,
    to_free: Vec<TextureId>,
    /// Draw the UI (toggled with H).
    pub visible: bool,
    /// Where the controls were drawn last frame, physical pixels (empty while hidden).
    covered: Vec<egui::Rect>,
}

impl std::fmt::Debug for Overlay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Overlay").field("visible", &self.visible).finish_non_exhaustive()
    }
}

fn overlay_error(e: impl std::fmt::Display) -> ViewError {
    ViewError::Overlay(e.to_string())
}

impl Overlay {
    /// The UI for `window`, drawing in `presenter`'s render pass on `ctx`'s device.
    pub fn new(window: &Window, ctx: &Context, presenter: &Presenter) -> Result<Self> {
        let egui = egui::Context::default();
        let input = egui_winit::State::new(
            egui.clone(),
            egui::ViewportId::ROOT,
            window,
            Some(window.scale_factor() as f32),
            None,
            None,
        );
        let options = egui_ash_renderer::Options {
            in_flight_frames: 1,
            srgb_framebuffer: presenter.is_srgb(),
            ..Default::default()
        };
        let renderer = egui_ash_renderer::Renderer::with_default_allocator(
            ctx.raw_instance(),
            ctx.raw_physical_device(),
            ctx.raw_device().clone(),
            presenter.render_pass(),
            options,
        )
        .map_err(overlay_error)?;
        Ok(Self {
            egui,
            input,
            renderer,
            primitives: Vec::new(),
            pixels_per_point: 1.0,
            to_free: Vec::new(),
            visible: true,
            covered: Vec::new(),
        })
    }

    /// Feeds a window event to egui (its widgets react at the next [`Overlay::run`]).
    pub fn on_event(&mut self, window: &Window, event: &winit::event::WindowEvent) {
        // Whether the camera reacts too is `covers`' decision: egui's own answer between frames
        // (`wants_pointer_input`) counts the whole window as its own before the first layout.
        let _ = self.input.on_window_event(window, event);
    }

    /// True when the pointer at `(x, y)` (physical pixels) is over the controls or one of their
    /// open popups, so a click or the wheel there is the UI's, not the camera's.
    pub fn covers(&self, x: f64, y: f64) -> bool {
        let p = egui::pos2(x as f32, y as f32);
        self.covered.iter().any(|r| r.contains(p))
    }

    /// True when egui wants the keyboard (a number is being typed into a slider's field).
    pub fn wants_keyboard(&self) -> bool {
        self.visible && self.egui.wants_keyboard_input()
    }

    /// Builds this frame's UI with `ui` (not called while hidden: a hidden UI edits nothing) and
    /// prepares it for [`Overlay::draw`].
    pub fn run(&mut self, window: &Window, presenter: &Presenter, mut ui: impl FnMut(&egui::Context)) -> Result<()> {
        let raw = self.input.take_egui_input(window);
        let visible = self.visible;
        let output = self.egui.run(raw, |ctx| {
            if visible {
                ui(ctx);
            }
        });
        self.input.handle_platform_output(window, output.platform_output);
        if !output.textures_delta.set.is_empty() {
            presenter
                .with_upload_queue(|queue, pool| self.renderer.set_textures(queue, pool, &output.textures_delta.set))
                .map_err(overlay_error)?;
        }
        self.to_free.extend(output.textures_delta.free);
        // Every area egui drew this frame (the controls window, an open combo box's list), in
        // physical pixels; the background layer is where the render shows.
        let ppp = output.pixels_per_point;
        self.covered = if visible {
            self.egui.memory(|m| {
                m.layer_ids()
                    .filter(|l| l.order != egui::Order::Background)
                    .filter_map(|l| m.area_rect(l.id))
                    .map(|r| {
                        egui::Rect::from_min_max((r.min.to_vec2() * ppp).to_pos2(), (r.max.to_vec2() * ppp).to_pos2())
                    })
                    .collect()
            })
        } else {
            Vec::new()
        };
        self.pixels_per_point = output.pixels_per_point;
        self.primitives =
            if self.visible { self.egui.tessellate(output.shapes, output.pixels_per_point) } else { Vec::new() };
        Ok(())
    }

    /// Records the prepared UI into `cmd` (inside the presenter's render pass).
    pub fn draw(&mut self, cmd: vk::CommandBuffer, extent: vk::Extent2D) -> Result<()> {
        if self.primitives.is_empty() {
            return Ok(());
        }
        self.renderer.cmd_draw(cmd, extent, self.pixels_per_point, &self.primitives).map_err(overlay_error)
    }

    /// Frees the textures egui released; call once the frame that last used them completed.
    pub fn after_frame(&mut self) -> Result<()> {
        if self.to_free.is_empty() {
            return Ok(());
        }
        let ids = std::mem::take(&mut self.to_free);
        self.renderer.free_textures(&ids).map_err(overlay_error)
    }
}
