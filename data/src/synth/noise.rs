//! Deterministic randomness for the procedural head: a seeded integer hash, a SplitMix64
//! generator for per-identity parameters, and 3-D value noise / fBm for texture detail.
//!
//! Everything is a pure function of its inputs (no global state, no platform RNG), so the
//! same seed gives the same head, texture and images on every machine.

use glam::Vec3;

/// SplitMix64: small, fast, and good enough to draw a few dozen shape parameters. The
/// stream is `engine::SplitMix64`'s (seeded with `seed ^ φ·2^64`); the engine and this crate
/// must not depend on each other (no Vulkan here, no datasets there), so the few lines are
/// repeated and `tests/tests/engine.rs` checks that the two streams agree.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 24 bits, as the bench scenes define.
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }
}

/// Integer hash of a lattice point and a seed (a murmur-style finalizer).
#[inline]
pub fn hash3(seed: u32, x: i32, y: i32, z: i32) -> u32 {
    let mut h = seed
        ^ (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ (z as u32).wrapping_mul(0xCB1A_B31F);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^= h >> 16;
    h
}

#[inline]
fn unit_hash(seed: u32, x: i32, y: i32, z: i32) -> f32 {
    (hash3(seed, x, y, z) >> 8) as f32 / (1u32 << 24) as f32
}

#[inline]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Value noise in [0, 1] on the unit lattice, quintic-interpolated (C2, no grid creases).
pub fn value3(seed: u32, p: Vec3) -> f32 {
    let f = p.floor();
    let (xi, yi, zi) = (f.x as i32, f.y as i32, f.z as i32);
    let t = p - f;
    let (u, v, w) = (fade(t.x), fade(t.y), fade(t.z));
    let c = |dx: i32, dy: i32, dz: i32| unit_hash(seed, xi + dx, yi + dy, zi + dz);
    let x00 = c(0, 0, 0) + (c(1, 0, 0) - c(0, 0, 0)) * u;
    let x10 = c(0, 1, 0) + (c(1, 1, 0) - c(0, 1, 0)) * u;
    let x01 = c(0, 0, 1) + (c(1, 0, 1) - c(0, 0, 1)) * u;
    let x11 = c(0, 1, 1) + (c(1, 1, 1) - c(0, 1, 1)) * u;
    let y0 = x00 + (x10 - x00) * v;
    let y1 = x01 + (x11 - x01) * v;
    y0 + (y1 - y0) * w
}

/// Fractal sum of `octaves` value-noise layers, centred on 0 (roughly in [-0.5, 0.5]).
pub fn fbm(seed: u32, p: Vec3, octaves: u32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    let mut q = p;
    for o in 0..octaves {
        sum += amp * (value3(seed.wrapping_add(o * 1013), q) - 0.5);
        norm += amp;
        amp *= 0.5;
        // The irrational-ish offset keeps octave lattices from lining up.
        q = q * 2.03 + Vec3::new(17.1, -3.7, 9.3);
    }
    sum / norm
}

/// Sparse spots: returns in [0, 1] how much `p` lies inside one of the randomly placed discs
/// of radius `radius` (in lattice units, < 0.5) that occupy a fraction `density` of cells.
pub fn spots(seed: u32, p: Vec3, density: f32, radius: f32) -> f32 {
    let f = p.floor();
    let (xi, yi, zi) = (f.x as i32, f.y as i32, f.z as i32);
    let mut best: f32 = 0.0;
    for dz in -1..=1 {
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (cx, cy, cz) = (xi + dx, yi + dy, zi + dz);
                if unit_hash(seed, cx, cy, cz) >= density {
                    continue;
                }
                let jitter = Vec3::new(
                    unit_hash(seed ^ 0x51, cx, cy, cz),
                    unit_hash(seed ^ 0xA3, cx, cy, cz),
                    unit_hash(seed ^ 0x7C, cx, cy, cz),
                );
                let centre = Vec3::new(cx as f32, cy as f32, cz as f32) + jitter;
                let d = (p - centre).length() / radius;
                best = best.max(1.0 - smoothstep(0.6, 1.0, d));
            }
        }
    }
    best
}

/// Hermite smoothstep from `e0` to `e1` (works for e0 > e1 as a falling step).
#[inline]
pub fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Unnormalized Gaussian bump exp(-x²/2s²).
#[inline]
pub fn gauss(x: f32, s: f32) -> f32 {
    (-(x * x) / (2.0 * s * s)).exp()
}
