//! The fused iteration's gradient against central finite differences of its own loss
//! (photometric + regularizers), through every stage: decoders, lift, grid sample, sigmoid,
//! projection, rasterization, loss — for the paper's method, its ablations and the
//! antialiasing filters. On the tiny non-square dataset (40×48: tiles cut by the
//! image border).
//!
//! - Per Adam group: the directional derivative along the group's gradient must equal the
//!   group's gradient norm (a group whose gradient were missing would have norm 0 but a
//!   non-zero finite difference). Tolerance 10 %: rendering has thresholds (alpha ≥ 1/255,
//!   integer radii, the transmittance cut-off) whose jumps the analytic gradient ignores by
//!   design; moving 16k parameters at once crosses some, measured 1–5 % off.
//! - Per channel of each output layer's untied bias (geometry: μˡ ×3, quaternion ×4, log-scale
//!   ×3, opacity logit; appearance: RGB ×3): 12 single elements spread over the top decile by
//!   gradient magnitude, each perturbed alone by ±2e-3, at least two thirds within 5 % (most
//!   agree to 4 digits). The loss is evaluated in float64 on the CPU from the GPU's render
//!   and geometry maps. A wrong channel mapping, sign or scale fails every probe; the
//!   allowance is for probes whose step makes some pixel's alpha cross the 1/255 cut-off: one
//!   such jump (~0.8·(1/255)/(3·W·H) ≈ 5e-7 in the loss) moves the finite difference by ~1e-4,
//!   the size of the outliers measured.

mod common;

use engine::kernels::loss::photometric::photometric_cpu;
use engine::kernels::model::regularizer::regularizer_cpu;
use engine::kernels::model::{GEOMETRY_CHANNELS, GEOMETRY_QUATERNION};
use texavatars::model::TrainConfig;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

/// Single-element probes per output channel.
const PROBES: usize = 12;

#[test]
fn the_iteration_gradient_matches_finite_differences_of_the_loss() {
    check_gradient(TrainConfig::small());
}

/// The paper's ablations at once (local-UV sampling: lift after the sample and its adjoint in
/// that order; GaussianAvatars' scaled-rotation frames; no emotion code in the decoders'
/// input): every path they change is on the way from the parameters to the loss.
#[test]
fn the_ablations_gradient_matches_finite_differences_of_the_loss() {
    use texavatars::model::config::{Deformation, Sampling};
    let cfg = TrainConfig {
        sampling: Sampling::LocalUv,
        deformation: Deformation::ScaledRotation,
        emotion_code: false,
        ..TrainConfig::small()
    };
    check_gradient(cfg);
}

/// Mip-Splatting's filters (`antialias = "mip"`): the compensated opacities of the projection and
/// the 3D filter's covariances and opacities are on the way from the parameters to the loss.
#[test]
fn the_antialiased_gradient_matches_finite_differences_of_the_loss() {
    use texavatars::model::config::Antialias;
    check_gradient(TrainConfig { antialias: Antialias::Mip, ..TrainConfig::small() });
}

fn check_gradient(mut cfg: TrainConfig) {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    // Start the Gaussians past the regularizer threshold too, so its terms are active.
    cfg.init.log_scale = Some(-0.3);
    let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    for _ in 0..5 {
        t.step(&gpu, false).unwrap();
    }
    let view = 1;
    let stats = t.loss_and_gradient(&gpu, view, false).unwrap();
    assert!(stats.regularizer.scale > 0.0, "the scale regularizer should be active: {stats:?}");
    let params = gpu.download(&t.model.stack.params).unwrap();
    let grads = gpu.download(t.model.stack.grads()).unwrap();
    assert!(grads.iter().all(|g| g.is_finite()));
    let spec = t.model.stack.spec().clone();
    let (offsets, group_ranges, _) = spec.param_layout();
    // The loss in float64 on the CPU from the GPU's render and geometry maps: the GPU's own
    // float32 reduction is too coarse (one ulp of the loss over 2h is 7e-6 at h = 1e-3).
    let (f, c) = t.data.train_views[view];
    let target: Vec<f64> = texavatars::model::resident::ResidentData::target_image(&ds, f, c, cfg.downscale)
        .unwrap()
        .iter()
        .map(|&v| f64::from(v))
        .collect();
    let shape = t.pipeline.image_shape();
    let (weights, reg) = (cfg.loss_weights(), cfg.regularizer_weights());
    let n = t.pipeline.n_texels();
    let mut loss_at = |p: &[f32]| -> f64 {
        t.model.stack.upload_params(&gpu, p).unwrap();
        let image: Vec<f64> = t.render(&gpu, f, c).unwrap().iter().map(|&v| f64::from(v)).collect();
        let geometry: Vec<f64> =
            gpu.download(t.model.stack.tensor("geometry")).unwrap().iter().map(|&v| f64::from(v)).collect();
        photometric_cpu(&image, &target, shape, weights).loss
            + regularizer_cpu(&geometry[..GEOMETRY_CHANNELS * n], n, reg).0.total()
    };

    for (group, range) in spec.groups.iter().zip(group_ranges) {
        let norm = grads[range.clone()].iter().map(|&g| f64::from(g).powi(2)).sum::<f64>().sqrt();
        assert!(norm > 1e-6, "group {}: the gradient is {norm}", group.name);
        let h = 1e-3;
        let shifted = |sign: f64| -> Vec<f32> {
            let mut p = params.clone();
            for i in range.clone() {
                p[i] = (f64::from(p[i]) + sign * h * f64::from(grads[i]) / norm) as f32;
            }
            p
        };
        let fd = (loss_at(&shifted(1.0)) - loss_at(&shifted(-1.0))) / (2.0 * h);
        eprintln!("group {}: |g| = {norm:.6e}, directional finite difference {fd:.6e}", group.name);
        assert!(
            (fd - norm).abs() <= 0.1 * norm,
            "group {}: directional derivative {fd} vs gradient norm {norm}",
            group.name
        );
    }

    let r2 = cfg.model.r * cfg.model.r;
    let mut failures = Vec::new();
    for (tensor, channels) in [("geometry", 11), ("appearance", 3)] {
        let ti = spec.find(tensor);
        let l = spec.layers.iter().position(|l| l.output.0 == ti).unwrap();
        let bias = offsets[l] + spec.layers[l].shape.bias_offset();
        for c in 0..channels {
            let mut block: Vec<usize> = (bias + c * r2..bias + (c + 1) * r2).collect();
            block.sort_by(|&a, &b| grads[b].abs().total_cmp(&grads[a].abs()));
            let top = (block.len() / 10).max(PROBES);
            let mut good = 0;
            let mut report = Vec::new();
            for k in 0..PROBES {
                let i = block[k * top / PROBES];
                let g = f64::from(grads[i]);
                // At q ≈ (1, 0, 0, 0) the loss is flat along w (the lift normalizes q), so
                // that channel's probes check a zero gradient against a zero difference.
                let flat = tensor == "geometry" && c == GEOMETRY_QUATERNION;
                assert!(
                    flat || g.abs() > 1e-7,
                    "{tensor} channel {c}: gradient {g} at a top-decile texel; the probe would be vacuous"
                );
                let h = 2e-3;
                let (mut plus, mut minus) = (params.clone(), params.clone());
                plus[i] += h;
                minus[i] -= h;
                let fd = (loss_at(&plus) - loss_at(&minus)) / (f64::from(plus[i]) - f64::from(minus[i]));
                good += usize::from((fd - g).abs() <= 0.05 * g.abs() + 1e-6);
                report.push(format!("{g:.4e}/{fd:.4e}"));
            }
            eprintln!(
                "{tensor} bias channel {c}: {good}/{PROBES} within 5 % (gradient/finite difference: {})",
                report.join(" ")
            );
            if 3 * good < 2 * PROBES {
                failures.push(format!(
                    "{tensor} bias channel {c}: only {good} of {PROBES} probes match: {}",
                    report.join(" ")
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
