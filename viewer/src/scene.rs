//! What the viewer renders: an avatar, where its pose comes from, the playback position and the
//! slider pose, and the runtime renderer at the window's size.
//!
//! Sources: a driving sequence (a dataset's tracked meshes and codes, or FLAME parameters
//! skinned on the GPU in the avatar's own shape — [`avatar::play::driving_sequence`]);
//! without one, the neutral FLAME pose when a FLAME model is given, else the avatar's template
//! mesh with zero codes.
//!
//! Sliders: the leading [`EXPRESSION_SLIDERS`] expression components, the jaw and the neck
//! (axis-angle, radians; θ = `[rotation, neck, jaw, eyes]`). While playing they follow the
//! sequence; moving one pauses and holds the slider pose over the current frame until play
//! resumes. With FLAME the pose moves the mesh; with tracked meshes it moves only the decoders'
//! codes (the geometry is the frame's mesh) — [`Scene::sliders_move_geometry`].

use std::path::Path;

use avatar::play::Sequence;
use avatar::{Avatar, DrivenInput, FlameDrive, FrameInput, Renderer};
use data::camera::Camera;
use data::flame::FlameFrame;
use engine::{Context, Recorder};
use glam::Vec3;

use crate::error::{Result, ViewError};

/// Expression components with a slider.
pub const EXPRESSION_SLIDERS: usize = 10;

/// The slider pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// ψ₀..ψ₉.
    pub expression: [f32; EXPRESSION_SLIDERS],
    /// Jaw rotation (axis-angle, radians).
    pub jaw: [f32; 3],
    /// Neck rotation (axis-angle, radians).
    pub neck: [f32; 3],
}

/// The slider names [`Pose::parse`] takes besides `psi0`..`psi9`, with the component each sets.
const NAMED: [(&str, usize); 5] =
    [("jaw_open", 0), ("jaw_sideways", 1), ("neck_pitch", 0), ("neck_yaw", 1), ("neck_roll", 2)];

fn named_sliders() -> String {
    NAMED.map(|(n, _)| n).join(", ")
}

/// Why a slider pose (`--pose`) was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PoseError {
    /// An item without `=`.
    #[error("{0:?}: expected NAME=VALUE")]
    NotNameValue(String),
    /// A value that is not a finite number.
    #[error("{name}={value}: the value must be a finite number")]
    NotFinite {
        /// The slider.
        name: String,
        /// What was given.
        value: String,
    },
    /// `psiK` past the expression sliders.
    #[error("{0}: the sliders are psi0..psi{last}", last = EXPRESSION_SLIDERS - 1)]
    NoSuchExpression(String),
    /// A name that is no slider.
    #[error("{0}: not a slider (psi0..psi{last}, {names})", last = EXPRESSION_SLIDERS - 1, names = named_sliders())]
    NotASlider(String),
}

impl Pose {
    /// A pose from `neutral` or a comma list of `NAME=VALUE` (`psi0`..`psi9`, `jaw_open`,
    /// `jaw_sideways`, `neck_pitch`, `neck_yaw`, `neck_roll`; radians for the rotations), every
    /// slider not named at 0.
    pub fn parse(spec: &str) -> std::result::Result<Pose, PoseError> {
        let mut pose = Pose::default();
        if spec.trim() == "neutral" {
            return Ok(pose);
        }
        for item in spec.split(',') {
            let (name, value) = item.split_once('=').ok_or_else(|| PoseError::NotNameValue(item.to_string()))?;
            let (name, value) = (name.trim(), value.trim());
            let v: f32 = value
                .parse()
                .ok()
                .filter(|v: &f32| v.is_finite())
                .ok_or_else(|| PoseError::NotFinite { name: name.to_string(), value: value.to_string() })?;
            if let Some(k) = name.strip_prefix("psi").and_then(|k| k.parse::<usize>().ok()) {
                let slot = pose.expression.get_mut(k).ok_or_else(|| PoseError::NoSuchExpression(name.to_string()))?;
                *slot = v;
                continue;
            }
            let (_, axis) =
                NAMED.iter().find(|(n, _)| *n == name).ok_or_else(|| PoseError::NotASlider(name.to_string()))?;
            if name.starts_with("jaw") {
                pose.jaw[*axis] = v;
            } else {
                pose.neck[*axis] = v;
            }
        }
        Ok(pose)
    }
}

enum Source {
    Template,
    Neutral(Box<FlameDrive>),
    Sequence(Sequence),
}

/// The avatar, its pose source, playback and renderer (module docs).
pub struct Scene {
    avatar: Avatar,
    renderer: Option<Renderer>,
    source: Source,
    frame: usize,
    /// Playback runs.
    pub playing: bool,
    held: Option<Pose>,
    target: Vec3,
    /// How the pose is driven, in words.
    pub mode: String,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene").field("frame", &self.frame).field("mode", &self.mode).finish_non_exhaustive()
    }
}

fn centroid(vertices: &[[f32; 3]]) -> Vec3 {
    let sum: Vec3 = vertices.iter().map(|&v| Vec3::from(v)).sum();
    sum / vertices.len().max(1) as f32
}

fn pose_of(expression: &[f32], theta: &[f32]) -> Pose {
    let mut p = Pose::default();
    for (dst, src) in p.expression.iter_mut().zip(expression) {
        *dst = *src;
    }
    let at = |k: usize| theta.get(k).copied().unwrap_or(0.0);
    p.neck = [at(3), at(4), at(5)];
    p.jaw = [at(6), at(7), at(8)];
    p
}

fn hold_codes(pose: &Pose, expression: &mut Vec<f32>, theta: &mut Vec<f32>) {
    if expression.len() < EXPRESSION_SLIDERS {
        expression.resize(EXPRESSION_SLIDERS, 0.0);
    }
    expression[..EXPRESSION_SLIDERS].copy_from_slice(&pose.expression);
    if theta.len() < 9 {
        theta.resize(9, 0.0);
    }
    theta[3..6].copy_from_slice(&pose.neck);
    theta[6..9].copy_from_slice(&pose.jaw);
}

fn hold_flame(pose: &Pose, f: &mut FlameFrame) {
    if f.expr.len() < EXPRESSION_SLIDERS {
        f.expr.resize(EXPRESSION_SLIDERS, 0.0);
    }
    for (dst, &src) in f.expr.iter_mut().zip(&pose.expression) {
        *dst = f64::from(src);
    }
    f.jaw = pose.jaw.map(f64::from);
    f.neck = pose.neck.map(f64::from);
}

impl Scene {
    /// The scene of `avatar` driven by `drive` (a dataset or FLAME `.npz`) or by nothing,
    /// through the FLAME model file `flame` when given, starting at sequence index `start`.
    pub fn new(
        ctx: &Context,
        avatar: Avatar,
        drive: Option<&Path>,
        flame: Option<&Path>,
        start: usize,
    ) -> Result<Self> {
        let (source, mode) = match (drive, flame) {
            (Some(path), flame) => {
                let (sequence, mode) = avatar::play::driving_sequence(ctx, &avatar, path, flame)?;
                if sequence.is_empty() {
                    return Err(ViewError::Input(format!("the driving sequence {} has no frames", path.display())));
                }
                if start >= sequence.len() {
                    return Err(ViewError::Input(format!(
                        "--frame {start}: the driving sequence {} has frames 0..{}",
                        path.display(),
                        sequence.len()
                    )));
                }
                (Source::Sequence(sequence), mode.to_string())
            }
            (None, Some(flame)) => (
                Source::Neutral(avatar::play::flame_drive(ctx, &avatar, flame)?),
                "FLAME, neutral pose (no driving sequence): the sliders move the mesh".to_string(),
            ),
            (None, None) => (
                Source::Template,
                "the template mesh (no driving sequence, no FLAME model): the sliders move the decoders' codes only"
                    .to_string(),
            ),
        };
        let mut scene =
            Self { avatar, renderer: None, source, frame: start, playing: true, held: None, target: Vec3::ZERO, mode };
        scene.target = scene.centre(ctx)?;
        Ok(scene)
    }

    fn centre(&self, ctx: &Context) -> Result<Vec3> {
        Ok(match &self.source {
            Source::Template => centroid(&self.avatar.file().template.positions),
            Source::Neutral(drive) => centroid(&drive.skin(ctx, &Self::neutral_frame(drive))?),
            Source::Sequence(Sequence::Meshes(d)) => centroid(&d.frames[self.frame].vertices),
            Source::Sequence(Sequence::Flame { drive, frames }) => centroid(&drive.skin(ctx, &frames[self.frame].1)?),
        })
    }

    fn neutral_frame(drive: &FlameDrive) -> FlameFrame {
        FlameFrame { expr: vec![0.0; drive.expression_components().min(EXPRESSION_SLIDERS)], ..FlameFrame::default() }
    }

    /// The point the camera orbits: the centroid of the first posed mesh.
    pub fn target(&self) -> Vec3 {
        self.target
    }

    /// Frames in the driving sequence (0 without one).
    pub fn len(&self) -> usize {
        match &self.source {
            Source::Sequence(s) => s.len(),
            _ => 0,
        }
    }

    /// True without a driving sequence.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The playback position (an index into the sequence).
    pub fn frame(&self) -> usize {
        self.frame
    }

    /// The timestep of the playback position.
    pub fn timestep(&self) -> Option<u32> {
        match &self.source {
            Source::Sequence(s) => Some(s.timestep(self.frame)),
            _ => None,
        }
    }

    /// Moves the playback position by `delta` frames, wrapping around.
    pub fn step(&mut self, delta: i64) {
        let n = self.len() as i64;
        if n > 0 {
            self.frame = (self.frame as i64 + delta).rem_euclid(n) as usize;
        }
    }

    /// Jumps to sequence index `frame` (clamped).
    pub fn seek(&mut self, frame: usize) {
        self.frame = frame.min(self.len().saturating_sub(1));
    }

    /// Starts playback: the sliders follow the sequence again.
    pub fn play(&mut self) {
        self.playing = true;
        self.held = None;
    }

    /// True when the slider pose moves the mesh (FLAME), not only the codes.
    pub fn sliders_move_geometry(&self) -> bool {
        matches!(self.source, Source::Neutral(_) | Source::Sequence(Sequence::Flame { .. }))
    }

    /// The pose the sliders show: the held one, else the current frame's.
    pub fn pose(&self) -> Pose {
        if let Some(p) = self.held {
            return p;
        }
        match &self.source {
            Source::Template | Source::Neutral(_) => Pose::default(),
            Source::Sequence(Sequence::Meshes(d)) => {
                let fr = &d.frames[self.frame];
                pose_of(&fr.expression, &fr.pose)
            }
            Source::Sequence(Sequence::Flame { frames, .. }) => {
                let f = &frames[self.frame].1;
                let expression: Vec<f32> = f.expr.iter().map(|&x| x as f32).collect();
                pose_of(&expression, &f.pose_code())
            }
        }
    }

    /// Holds `pose` (a slider moved, or "reset to neutral"): playback pauses.
    pub fn hold(&mut self, pose: Pose) {
        self.held = Some(pose);
        self.playing = false;
    }

    /// Records the frame seen by `camera` (whose size the renderer takes: it is remade when the
    /// size changed). Call [`Scene::finish`] after the submission completed.
    pub fn record(&mut self, ctx: &Context, rec: &mut Recorder, camera: &Camera) -> Result<()> {
        if self.renderer.as_ref().map(Renderer::size) != Some((camera.width, camera.height)) {
            self.renderer = None;
            ctx.wait_idle()?;
            self.renderer = Some(Renderer::new(ctx, &self.avatar, camera.width, camera.height)?);
        }
        let renderer = self.renderer.as_mut().expect("made above");
        let avatar = &self.avatar;
        match &self.source {
            Source::Template => {
                let (mut expression, mut theta) = (Vec::new(), Vec::new());
                hold_codes(&self.held.unwrap_or_default(), &mut expression, &mut theta);
                let vertices = &avatar.file().template.positions;
                let input = FrameInput { vertices, expression: &expression, pose: &theta, emotion: &[], camera };
                renderer.record(rec, avatar, &input)?;
            }
            Source::Sequence(Sequence::Meshes(d)) => {
                let fr = &d.frames[self.frame];
                let (mut expression, mut theta) = (fr.expression.clone(), fr.pose.clone());
                if let Some(p) = &self.held {
                    hold_codes(p, &mut expression, &mut theta);
                }
                let input = FrameInput {
                    vertices: &fr.vertices,
                    expression: &expression,
                    pose: &theta,
                    emotion: &fr.emotion,
                    camera,
                };
                renderer.record(rec, avatar, &input)?;
            }
            Source::Neutral(drive) => {
                let mut flame = Self::neutral_frame(drive);
                hold_flame(&self.held.unwrap_or_default(), &mut flame);
                renderer.record_driven(rec, avatar, drive, &DrivenInput { flame: &flame, emotion: &[], camera })?;
            }
            Source::Sequence(Sequence::Flame { drive, frames }) => {
                let (_, frame, emotion) = &frames[self.frame];
                let mut flame = frame.clone();
                if let Some(p) = &self.held {
                    hold_flame(p, &mut flame);
                }
                renderer.record_driven(rec, avatar, drive, &DrivenInput { flame: &flame, emotion, camera })?;
            }
        }
        Ok(())
    }

    /// The rendered image `[3][H][W]` (valid once the recorded submission completed).
    pub fn image(&self) -> &engine::Buffer<f32> {
        self.renderer.as_ref().expect("a frame was recorded").image()
    }

    /// After the recorded submission completed: false when the tile bins overflowed and grew
    /// (record the frame again).
    pub fn finish(&mut self, ctx: &Context) -> Result<bool> {
        Ok(self.renderer.as_mut().expect("a frame was recorded").finish(ctx)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse_by_slider_name_and_refuse_the_rest() {
        assert_eq!(Pose::parse("neutral").unwrap(), Pose::default());
        let p = Pose::parse("psi0=1.5, psi9=-2,jaw_open=0.4,neck_roll=0.1").unwrap();
        assert_eq!((p.expression[0], p.expression[9], p.jaw, p.neck), (1.5, -2.0, [0.4, 0.0, 0.0], [0.0, 0.0, 0.1]));
        for (bad, why) in [
            ("psi10=1", "the sliders are psi0..psi9"),
            ("eyes=1", "eyes: not a slider"),
            ("jaw_open", "expected NAME=VALUE"),
            ("psi0=nan", "must be a finite number"),
        ] {
            let e = Pose::parse(bad).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn slider_poses_round_trip_through_codes_and_flame_frames() {
        let mut pose = Pose::default();
        pose.expression[0] = 1.5;
        pose.expression[9] = -0.5;
        pose.jaw = [0.3, 0.0, 0.1];
        pose.neck = [0.0, -0.2, 0.0];
        let (mut e, mut t) = (vec![0.25; 4], vec![0.5; 15]);
        hold_codes(&pose, &mut e, &mut t);
        assert_eq!(pose_of(&e, &t), pose);
        assert_eq!(t[0..3], [0.5; 3], "the global rotation is not a slider");
        assert_eq!(t[9..], [0.5; 6], "nor are the eyes");
        let mut f = FlameFrame { expr: vec![0.0; 20], ..FlameFrame::default() };
        hold_flame(&pose, &mut f);
        let expression: Vec<f32> = f.expr.iter().map(|&x| x as f32).collect();
        assert_eq!(pose_of(&expression, &f.pose_code()), pose);
        assert_eq!(f.expr.len(), 20, "components past the sliders stay");
    }
}
