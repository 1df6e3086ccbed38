//! Scripted performances: the codes (ψ, θ) of every frame.
//!
//! * Training: each expression component in turn (and a jaw-pose opening), each a smooth
//!   rise and fall to a moderate peak (≤ 0.8), over continuous head, neck and gaze motion.
//! * Free (held out): combinations never shown in training (smile with an open jaw, a wink
//!   with raised brows, a sneer with a frown, …), stronger peaks (up to 1.0) and larger poses
//!   (head yaw up to ±0.38 rad, gaze ±0.3 rad): an extrapolation test. From the ninth free frame
//!   on, three high-stretch ones, as the paper's FREE set tests: a wide-open mouth (ψ_jaw_open
//!   1.6 and a 0.45 rad jaw, twice training's widest), a cheek stretch (smile 1.7 with puffed
//!   cheeks) and brow compression (furrow 1.8 with both sneers: deep frown lines and nose
//!   wrinkles, the texture's layers at nearly twice their trained strength).
//!
//! Pose layout (15, axis-angle, radians): global, neck, jaw, left eye, right eye.

use super::blend::N_EXPR;

#[derive(Clone, Debug, PartialEq)]
pub struct Code {
    pub expression: Vec<f32>,
    pub pose: [f32; 15],
}

/// One scripted event: expression components with peak values, plus jaw pose (radians).
struct Event(&'static [(usize, f32)], f32);

const TRAIN: [Event; 12] = [
    Event(&[(0, 0.7)], 0.0),
    Event(&[(1, 0.8)], 0.0),
    Event(&[(2, 0.8)], 0.0),
    Event(&[(3, 0.9), (4, 0.9)], 0.0),
    Event(&[(5, 0.7)], 0.0),
    Event(&[(6, 0.7)], 0.0),
    Event(&[(7, 0.8)], 0.0),
    Event(&[(8, 0.7)], 0.0),
    Event(&[(9, 0.7)], 0.0),
    Event(&[(10, 0.6)], 0.0),
    Event(&[(10, -0.6)], 0.0),
    Event(&[], 0.22),
];

const FREE: [Event; 11] = [
    Event(&[(1, 1.0), (0, 0.6)], 0.0),
    Event(&[(2, 1.0), (3, 1.0)], 0.0),
    Event(&[(5, 1.0), (7, 1.0)], 0.0),
    Event(&[(8, 1.0), (2, 0.7)], 0.0),
    Event(&[(1, 0.6)], 0.32),
    Event(&[(9, 1.0), (4, 1.0)], 0.0),
    Event(&[(10, -0.9), (6, 0.9)], 0.0),
    Event(&[(0, 1.0), (2, 1.0)], 0.0),
    // High stretch, past anything trained (module docs).
    Event(&[(0, 1.6)], 0.45),
    Event(&[(1, 1.7), (9, 1.2)], 0.0),
    Event(&[(7, 1.8), (5, 1.2), (6, 1.2)], 0.0),
];

fn wave(t: f32, freq: f32, phase: f32) -> f32 {
    (std::f32::consts::TAU * freq * t + phase).sin()
}

fn pose(t: f32, scale: f32, gaze: f32, jaw: f32) -> [f32; 15] {
    let mut p = [0.0; 15];
    p[0] = scale * 0.10 * wave(t, 2.1, 0.5);
    p[1] = scale * 0.22 * wave(t, 1.3, 0.0);
    p[2] = scale * 0.05 * wave(t, 0.9, 1.1);
    p[3] = scale * 0.06 * wave(t, 1.7, 0.3);
    p[4] = scale * 0.05 * wave(t, 2.3, 1.0);
    p[6] = jaw;
    let (ex, ey) = (gaze * 0.5 * wave(t, 2.7, 0.2), gaze * wave(t, 3.1, 0.7));
    p[9] = ex;
    p[10] = ey;
    p[12] = ex;
    p[13] = ey;
    p
}

/// Training codes for `n` frames.
pub fn training(n: usize) -> Vec<Code> {
    (0..n)
        .map(|f| {
            let t = (f as f32 + 0.5) / n as f32;
            let pos = t * TRAIN.len() as f32;
            let ev = &TRAIN[(pos as usize).min(TRAIN.len() - 1)];
            let bump = (std::f32::consts::PI * pos.fract()).sin().powi(2);
            let mut expression = vec![0.0; N_EXPR];
            for &(k, a) in ev.0 {
                expression[k] = a * bump;
            }
            Code { expression, pose: pose(t, 1.0, 0.15, ev.1 * bump) }
        })
        .collect()
}

/// Held-out "free" codes for `n` frames.
pub fn free(n: usize) -> Vec<Code> {
    (0..n)
        .map(|f| {
            let t = (f as f32 + 0.5) / n as f32;
            let ev = &FREE[f % FREE.len()];
            let strength = if (f / FREE.len()).is_multiple_of(2) { 1.0 } else { 0.85 };
            let mut expression = vec![0.0; N_EXPR];
            for &(k, a) in ev.0 {
                expression[k] = a * strength;
            }
            // Phases differ from training so poses are new too.
            Code { expression, pose: pose(t + 0.37, 1.7, 0.3, ev.1 * strength) }
        })
        .collect()
}
