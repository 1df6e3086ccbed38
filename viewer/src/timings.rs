//! What the viewer shows of its speed: frames per second over the last second, and the GPU
//! time of each stage of the frame from the engine's timestamp scopes, smoothed.
//!
//! Stages group scope labels: `decoders`; `texel` and `sample` (the lift of the Jacobian field
//! and the grid sample); `splat.*` (project, bin, sort, rasterize); `present.pack`. Scopes nested
//! inside a matching scope are not counted again.

use std::time::{Duration, Instant};

use engine::TimedScope;

/// The stages, in the order they are shown.
pub const STAGES: [&str; 4] = ["decoders", "lift + sample", "splatting", "present pack"];

fn stage_of(label: &str) -> Option<usize> {
    match label {
        "decoders" => Some(0),
        "texel" | "sample" => Some(1),
        l if l.starts_with("splat.") => Some(2),
        "present.pack" => Some(3),
        _ => None,
    }
}

/// Milliseconds per stage in one submission's scopes (module docs).
pub fn stage_ms(scopes: &[TimedScope]) -> [f64; 4] {
    let mut out = [0.0; 4];
    // A scope counts unless an enclosing scope of the same stage already did.
    let mut open: Vec<(f64, Option<usize>)> = Vec::new();
    let mut sorted: Vec<&TimedScope> = scopes.iter().collect();
    sorted.sort_by(|a, b| a.start_ns.total_cmp(&b.start_ns).then(a.depth.cmp(&b.depth)));
    for s in sorted {
        open.retain(|&(end, _)| end > s.start_ns);
        let stage = stage_of(&s.label);
        if let Some(k) = stage {
            if !open.iter().any(|&(_, o)| o == Some(k)) {
                out[k] += (s.end_ns - s.start_ns).max(0.0) * 1e-6;
            }
        }
        open.push((s.end_ns, stage));
    }
    out
}

/// Frame rate and smoothed stage times.
#[derive(Debug, Clone)]
pub struct Timings {
    window_start: Instant,
    window_frames: u32,
    /// Frames per second, from the smoothed interval between presented frames (0 before the
    /// second frame).
    pub fps: f64,
    /// Frames per second over the last full second (0 until one has passed).
    pub fps_last_second: f64,
    last_frame: Option<Instant>,
    first_frame: Option<Instant>,
    interval_s: f64,
    /// Smoothed GPU milliseconds per stage ([`STAGES`]).
    pub stage_ms: [f64; 4],
    /// Frames presented in all.
    pub frames: u64,
    started: Instant,
}

impl Default for Timings {
    fn default() -> Self {
        let now = Instant::now();
        Self {
            window_start: now,
            window_frames: 0,
            fps: 0.0,
            fps_last_second: 0.0,
            last_frame: None,
            first_frame: None,
            interval_s: 0.0,
            stage_ms: [0.0; 4],
            frames: 0,
            started: now,
        }
    }
}

impl Timings {
    /// Counts a presented frame whose render submission measured `scopes`.
    pub fn frame(&mut self, scopes: &[TimedScope]) {
        let ms = stage_ms(scopes);
        // An exponential average over about 10 frames: steady digits, still live.
        let k = if self.frames > 0 { 0.1 } else { 1.0 };
        for (avg, x) in self.stage_ms.iter_mut().zip(ms) {
            *avg += k * (x - *avg);
        }
        let now = Instant::now();
        if let Some(last) = self.last_frame {
            let dt = now.duration_since(last).as_secs_f64();
            self.interval_s = if self.fps == 0.0 { dt } else { self.interval_s + 0.1 * (dt - self.interval_s) };
            self.fps = if self.interval_s > 0.0 { 1.0 / self.interval_s } else { 0.0 };
        }
        self.last_frame = Some(now);
        self.first_frame.get_or_insert(now);
        self.frames += 1;
        self.window_frames += 1;
        let elapsed = self.window_start.elapsed();
        if elapsed >= Duration::from_secs(1) {
            self.fps_last_second = f64::from(self.window_frames) / elapsed.as_secs_f64();
            self.window_start = Instant::now();
            self.window_frames = 0;
        }
    }

    /// Mean frames per second from the first presented frame to the last (the first frame's
    /// pipeline creation and uploads left out); 0 before the second frame.
    pub fn mean_fps(&self) -> f64 {
        match (self.first_frame, self.last_frame) {
            (Some(a), Some(b)) if b > a => (self.frames - 1) as f64 / b.duration_since(a).as_secs_f64(),
            _ => 0.0,
        }
    }

    /// Seconds since the viewer started counting.
    pub fn seconds(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_sum_their_scopes_without_counting_nested_ones_twice() {
        let s = |l: &str, a: f64, b: f64, d: u32| TimedScope::new(l, a, b, d);
        let scopes = [
            s("inputs", 0.0, 1e6, 0),
            s("decoders", 1e6, 4e6, 0),
            s("texel", 4e6, 5e6, 0),
            s("sample", 5e6, 5.5e6, 0),
            s("splat.bin", 5.5e6, 8e6, 0),
            s("splat.bin.sort", 6e6, 7e6, 1),
            s("splat.rasterize", 8e6, 9e6, 0),
            s("present.pack", 9e6, 9.25e6, 0),
        ];
        let ms = stage_ms(&scopes);
        assert_eq!(ms, [3.0, 1.5, 3.5, 0.25]);
    }
}
