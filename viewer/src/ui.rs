//! The controls window: speed (frames per second, GPU time per stage), playback, camera choice,
//! expression sliders and the key bindings.

use egui::{Color32, RichText};

use crate::orbit::Orbit;
use crate::scene::{Pose, Scene, EXPRESSION_SLIDERS};
use crate::timings::{Timings, STAGES};

/// What the UI asks the viewer to do beyond editing the state it is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Requests {
    /// Use training camera `k` as the base camera.
    pub camera: Option<usize>,
    /// Save a screenshot.
    pub screenshot: bool,
}

/// Everything the UI shows and edits for one frame.
#[derive(Debug)]
pub struct Panel<'a> {
    pub scene: &'a mut Scene,
    pub orbit: &'a mut Orbit,
    pub camera: usize,
    pub camera_ids: &'a [String],
    pub timings: &'a Timings,
    pub device: &'a str,
    pub size: (u32, u32),
}

/// The key bindings, as the help lists them.
pub const KEYS: [(&str, &str); 9] = [
    ("left drag", "orbit"),
    ("right / middle drag", "pan"),
    ("wheel", "zoom"),
    ("R", "reset the view"),
    ("1 … 9", "training camera"),
    ("space", "play / pause"),
    ("← / →", "step a frame"),
    ("H", "hide / show this window"),
    ("S · Esc", "screenshot · quit"),
];

fn slider(ui: &mut egui::Ui, value: &mut f32, range: std::ops::RangeInclusive<f32>, label: &str) {
    // Never clamped or rounded by egui: a frame's value outside the range, or with more decimals
    // than shown, must not count as an edit (which would pause playback); an edit is seen by
    // comparing the whole pose afterwards.
    ui.add(egui::Slider::new(value, range).text(label).clamping(egui::SliderClamping::Never));
}

/// Draws the controls window and returns what it asks for.
pub fn show(ctx: &egui::Context, p: Panel<'_>) -> Requests {
    let mut requests = Requests::default();
    egui::Window::new("texavatars view").default_pos([8.0, 8.0]).default_width(260.0).resizable(false).show(
        ctx,
        // Taller than a small window: the controls scroll.
        |ui| egui::ScrollArea::vertical().show(ui, |ui| contents(ui, p, &mut requests)),
    );
    requests
}

fn contents(ui: &mut egui::Ui, p: Panel<'_>, requests: &mut Requests) {
    let t = p.timings;
    ui.label(RichText::new(format!("{:.1} fps", t.fps)).size(18.0).color(Color32::LIGHT_GREEN));
    ui.label(format!("{} · {}×{}", p.device, p.size.0, p.size.1));
    egui::Grid::new("gpu").num_columns(2).show(ui, |ui| {
        for (name, ms) in STAGES.iter().zip(t.stage_ms) {
            ui.label(*name);
            ui.label(format!("{ms:.2} ms"));
            ui.end_row();
        }
        ui.label(RichText::new("GPU total").strong());
        ui.label(RichText::new(format!("{:.2} ms", t.stage_ms.iter().sum::<f64>())).strong());
        ui.end_row();
    });
    ui.separator();
    let scene = p.scene;
    if scene.is_empty() {
        ui.label("no driving sequence (--drive)");
    } else {
        ui.horizontal(|ui| {
            if ui.button(if scene.playing { "pause" } else { "play" }).clicked() {
                if scene.playing {
                    scene.playing = false;
                } else {
                    scene.play();
                }
            }
            if ui.button("◀").clicked() {
                scene.playing = false;
                scene.step(-1);
            }
            if ui.button("▶").clicked() {
                scene.playing = false;
                scene.step(1);
            }
            ui.label(format!("t = {}", scene.timestep().unwrap_or(0)));
        });
        let mut frame = scene.frame();
        let last = scene.len() - 1;
        if ui.add(egui::Slider::new(&mut frame, 0..=last).text("frame")).changed() {
            scene.playing = false;
            scene.seek(frame);
        }
    }
    ui.separator();
    ui.horizontal(|ui| {
        let current = p.camera_ids.get(p.camera).map_or("?", String::as_str);
        egui::ComboBox::from_label("camera").selected_text(current).show_ui(ui, |ui| {
            for (k, id) in p.camera_ids.iter().enumerate() {
                if ui.selectable_label(k == p.camera, id).clicked() {
                    requests.camera = Some(k);
                }
            }
        });
        if ui.button("reset view").clicked() {
            *p.orbit = Orbit::default();
        }
    });
    // A row of its own: beside the camera row it would widen the window.
    if ui.button("screenshot").clicked() {
        requests.screenshot = true;
    }
    ui.separator();
    let mut pose = scene.pose();
    let before = pose;
    egui::CollapsingHeader::new("expression").default_open(true).show(ui, |ui| {
        for k in 0..EXPRESSION_SLIDERS {
            slider(ui, &mut pose.expression[k], -3.0..=3.0, &format!("ψ{k}"));
        }
        slider(ui, &mut pose.jaw[0], -0.2..=0.8, "jaw open");
        slider(ui, &mut pose.jaw[1], -0.3..=0.3, "jaw sideways");
        slider(ui, &mut pose.neck[0], -0.8..=0.8, "neck pitch");
        slider(ui, &mut pose.neck[1], -0.8..=0.8, "neck yaw");
        slider(ui, &mut pose.neck[2], -0.8..=0.8, "neck roll");
        if ui.button("reset to neutral").clicked() {
            pose = Pose::default();
            scene.hold(pose);
        }
    });
    if pose != before {
        scene.hold(pose);
    }
    if !scene.sliders_move_geometry() {
        ui.label(RichText::new("the mesh follows the sequence; sliders drive the decoders' codes").small());
    }
    ui.label(RichText::new(&scene.mode).small());
    ui.separator();
    egui::CollapsingHeader::new("keys").show(ui, |ui| {
        egui::Grid::new("keys").num_columns(2).show(ui, |ui| {
            for (key, what) in KEYS {
                ui.label(RichText::new(key).monospace());
                ui.label(what);
                ui.end_row();
            }
        });
    });
}
