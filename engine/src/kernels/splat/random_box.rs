//! The `random-box` benchmark scene of `bench-scenes.md`, generated exactly as written there
//! (SplitMix64 seed 42, draws in the stated order), so numbers line up with other engines.
//! Also the scene of the render example.

use crate::kernels::texel::lift::{lift_cpu, LocalGaussian};
use crate::rng::SplitMix64;

use super::ProjectCamera;

/// Gaussians in the layouts the splatting kernels take.
#[derive(Debug, Clone, Default)]
pub struct RandomBox {
    /// Planar `[3][N]`, camera space (the camera is the identity).
    pub means: Vec<f32>,
    /// Planar `[6][N]`, `R·S·Sᵀ·Rᵀ` from the drawn quaternion and log-scales.
    pub covariances: Vec<f32>,
    /// Planar `[3][N]` RGB.
    pub colors: Vec<f32>,
    /// `[N]`.
    pub opacities: Vec<f32>,
}

impl RandomBox {
    /// The first `n` Gaussians of the scene.
    pub fn new(n: usize) -> Self {
        let mut rng = SplitMix64::new(42);
        let mut rows = Vec::with_capacity(n);
        for _ in 0..n {
            let mean = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(3.0, 7.0)];
            let (u1, u2, u3) = (rng.f32(), rng.f32(), rng.f32());
            let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
            let tau = std::f32::consts::TAU;
            let quat = [a * (tau * u2).sin(), a * (tau * u2).cos(), b * (tau * u3).sin(), b * (tau * u3).cos()];
            let (lo, hi) = (0.01f32.ln(), 0.1f32.ln());
            let log_scale = [rng.range(lo, hi), rng.range(lo, hi), rng.range(lo, hi)];
            let color = [rng.f32(), rng.f32(), rng.f32()];
            let opacity = rng.range(0.1, 0.9);
            let local = LocalGaussian { mu: [0.0; 3], quat: quat.map(f64::from), log_scale: log_scale.map(f64::from) };
            let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            let (cov, _) = lift_cpu(&local, &identity, [0.0; 3]);
            rows.push((mean, cov.map(|c| c as f32), color, opacity));
        }
        let planar = |k: usize, get: &dyn Fn(&(usize, usize)) -> f32| {
            (0..k).flat_map(|c| (0..n).map(move |i| (c, i))).map(|(c, i)| get(&(c, i))).collect::<Vec<f32>>()
        };
        Self {
            means: planar(3, &|&(c, i)| rows[i].0[c]),
            covariances: planar(6, &|&(c, i)| rows[i].1[c]),
            colors: planar(3, &|&(c, i)| rows[i].2[c]),
            opacities: rows.iter().map(|r| r.3).collect(),
        }
    }

    /// Gaussians in the scene.
    pub fn len(&self) -> usize {
        self.opacities.len()
    }

    /// Whether the scene is empty.
    pub fn is_empty(&self) -> bool {
        self.opacities.is_empty()
    }

    /// The scene's camera: at the origin, identity rotation, 60° field of view on both axes,
    /// principal point at the image centre.
    pub fn camera(width: u32, height: u32) -> ProjectCamera {
        let tan = (30.0f32).to_radians().tan();
        let mut view = [[0.0f32; 4]; 4];
        for (i, row) in view.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        ProjectCamera::new(
            view,
            0.5 * width as f32 / tan,
            0.5 * height as f32 / tan,
            0.5 * width as f32,
            0.5 * height as f32,
            width,
            height,
        )
    }
}
