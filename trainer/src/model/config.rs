//! The training configuration: model sizes (DESIGN §7), sample grid, image size, loss and
//! regularizer weights, learning rates, initialization and run length — one JSON file
//! (`--config FILE`), every field optional (missing fields take the `paper` preset's value,
//! unknown fields are refused).
//!
//! Presets: [`TrainConfig::paper`] (R = G = 512, the paper's widths) and
//! [`TrainConfig::small`] (R = G = 64, narrow decoders: trainable in minutes on lavapipe with
//! two CPU cores). The image size comes from the dataset, divided by `downscale`.
//!
//! The VGG perceptual term (`vgg_weight`, `vgg_start`; issue 9): off until the kick-in
//! iteration, then `vgg_weight ·` the pyramid perceptual loss
//! (`engine::kernels::perceptual::pyramid`) joins the photometric loss. The paper preset turns
//! it on at half the run (λ = 0.01); the small preset leaves it off, because on lavapipe one
//! VGG16 forward and backward over the 4-level pyramid costs far more than the rest of an
//! iteration (docs/benchmarks.md).

use avatar::presets::ModelConfig;
use engine::kernels::loss::LossWeights;
use engine::kernels::model::regularizer::RegularizerWeights;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use avatar::model::{
    Antialias, Deformation, ModelSizes, Sampling, CODE_LEN, EMOTION_LEN, EXPRESSION_LEN, POSE_LEN,
};

/// Initialization of the decoders' output layers (on top of the seeded weight-norm init).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitConfig {
    /// Seed of the parameter init.
    pub seed: u64,
    /// Factor on the output layers' gains, so that the first predictions sit near the biases
    /// below rather than at unit-variance noise.
    pub output_gain: f32,
    /// Log-scale bias; `None`: `ln(min(0.6, spacing/2))` with `spacing` the sample-grid spacing
    /// in the face frames' units (edge lengths), measured on the template.
    pub log_scale: Option<f32>,
    /// Bias of the quaternion's `w` (1: identity rotation, so `‖q‖ ≈ 1` and the normalization
    /// is well conditioned; with 0 the first quaternions are small noise vectors).
    pub quaternion_w: f32,
    /// Opacity logit bias (0: opacity ½).
    pub opacity_logit: f32,
    /// RGB bias.
    pub color: f32,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self { seed: 0, output_gain: 0.1, log_scale: None, quaternion_w: 1.0, opacity_logit: 0.0, color: 0.5 }
    }
}

/// Everything one training run is configured by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Decoder sizes.
    pub model: ModelSizes,
    /// Sample grid side `G`.
    pub g: usize,
    /// Samples whose sampled coverage is below this are dropped (DESIGN §5 step 4).
    pub min_coverage: f32,
    /// Integer downscale of the dataset's images (box filter; intrinsics scaled).
    pub downscale: u32,
    /// Iterations of a run.
    pub iterations: u32,
    /// Seed of the training-view sequence.
    pub seed: u64,
    /// Photometric weights (0.8 L1, 0.2 D-SSIM).
    pub l1_weight: f32,
    /// See `l1_weight`.
    pub ssim_weight: f32,
    /// `λ_μ` of `mean relu(‖μˡ‖ − t_μ)` (1e-2).
    pub reg_mu: f32,
    /// `t_μ` (1).
    pub reg_mu_threshold: f32,
    /// `λ_s` of `mean relu(exp(sˡ) − t_s)` (1).
    pub reg_scale: f32,
    /// `t_s` (0.6).
    pub reg_scale_threshold: f32,
    /// `λ_vgg` of the pyramid perceptual loss (0.01 in the paper; 0 turns the term off and
    /// loads no VGG weights).
    pub vgg_weight: f32,
    /// First iteration (1-based) with the perceptual term; `null`: half the run
    /// (`iterations / 2 + 1`).
    pub vgg_start: Option<u32>,
    /// Adam learning rate of Exp2Code (4e-4).
    pub lr_code: f32,
    /// Adam learning rate of the decoders (6e-4).
    pub lr_decoders: f32,
    /// Initial tile-intersection capacity per kept Gaussian (at least 1 in all; grown between
    /// iterations on overflow).
    pub intersections_per_gaussian: f32,
    /// Iterations recorded into one command buffer (one host wait each submission).
    pub iterations_per_submit: u32,
    /// MiB of GPU memory the training targets may take resident (packed RGB8, 3 bytes a
    /// pixel: 1.26 MiB a view at 550×802); more than this, or 0, streams them instead
    /// (`model::targets`: decoded ahead on a background thread into `iterations_per_submit`
    /// host-visible slots; the same bytes, so the same training). 4096 in both presets: 5 % of
    /// an 80 GB training GPU, room for about 3250 full-size views (550×802, a short
    /// 16-camera capture) and for any dataset this project generates; a long capture, whose
    /// images would not fit in host memory either, streams.
    pub resident_targets_mib: u32,
    /// Output-layer initialization.
    pub init: InitConfig,
    /// The paper's §5.4 ablations, each default the paper's method. `"global_uv"`: lift every
    /// texel to global space with its face's frame, then resample; `"local_uv"`: resample the
    /// local attributes, then lift each sample with the frame of the face it lies in.
    pub sampling: Sampling,
    /// `"jacobian"`: the face Jacobian; `"scaled_rotation"`: GaussianAvatars' orthonormal face
    /// frame times one isotropic scale (the mean of an edge and the height over it).
    pub deformation: Deformation,
    /// `true`: the decoders see the emotion code η; `false`: η is left out of their input.
    pub emotion_code: bool,
    /// `"none"` (both presets): 3DGS's screen-space dilation alone; `"mip2d"`: gsplat's
    /// antialiased mode, the dilation with each Gaussian's opacity times the compensation
    /// `sqrt(det Σ2D / det(Σ2D + 0.3·I))` (`avatar::model::Antialias`). Left out of the written
    /// configuration when `"none"`, so a run without it writes the files it always wrote.
    #[serde(skip_serializing_if = "Antialias::is_none")]
    pub antialias: Antialias,
    /// `"mip"`'s 3D filter variance scale `s` (Mip-Splatting's 0.2, both presets; left out of the
    /// written configuration when it is that): finite and ≥ 0.
    #[serde(skip_serializing_if = "avatar::model::is_default_filter3d_scale")]
    pub filter3d_scale: f32,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl TrainConfig {
    /// The paper's model: R = G = 512, DESIGN §7 widths, 600k iterations' worth of defaults
    /// for the weights and rates (the run length here is the caller's).
    pub fn paper() -> Self {
        let p = ModelConfig::paper(512);
        Self {
            model: ModelSizes {
                r: p.r,
                feature_channels: p.feature_channels,
                feature_size: p.feature_size,
                geometry_widths: p.geometry_widths,
                appearance_up: p.appearance_up,
                view_widths: p.view_widths,
                appearance_convs: p.appearance_convs,
                appearance_top: p.appearance_top,
            },
            g: 512,
            min_coverage: 0.99,
            downscale: 1,
            iterations: 100_000,
            seed: 0,
            l1_weight: 0.8,
            ssim_weight: 0.2,
            reg_mu: 1e-2,
            reg_mu_threshold: 1.0,
            reg_scale: 1.0,
            reg_scale_threshold: 0.6,
            vgg_weight: 0.01,
            vgg_start: None,
            lr_code: p.lr_code,
            lr_decoders: p.lr_decoders,
            intersections_per_gaussian: 8.0,
            iterations_per_submit: 1,
            resident_targets_mib: 4096,
            init: InitConfig::default(),
            sampling: Sampling::GlobalUv,
            deformation: Deformation::Jacobian,
            emotion_code: true,
            antialias: Antialias::None,
            filter3d_scale: avatar::model::default_filter3d_scale(),
        }
    }

    /// The lavapipe preset: R = G = 64, narrow decoders (concat at 32², view map 128²).
    pub fn small() -> Self {
        Self {
            model: ModelSizes {
                r: 64,
                feature_channels: 32,
                feature_size: 8,
                geometry_widths: vec![32, 16],
                appearance_up: vec![32, 16],
                view_widths: [8, 8],
                appearance_convs: vec![16, 16],
                appearance_top: vec![],
            },
            g: 64,
            iterations: 2000,
            // Few iterations: faster rates than the paper's long schedule.
            lr_code: 2e-3,
            lr_decoders: 3e-3,
            vgg_weight: 0.0,
            ..Self::paper()
        }
    }

    /// A preset by name (`paper`, `small`).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "small" => Some(Self::small()),
            _ => None,
        }
    }

    /// Reads a JSON file holding a full or partial config and lays it over `base` (objects
    /// merged field by field, so `{"model": {"r": 128}}` changes R alone); checked
    /// ([`TrainConfig::check`]).
    pub fn load_over(base: &Self, path: &Path) -> crate::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| crate::Error::io(path, e))?;
        Self::from_json_over(base, &text).map_err(|e| e.at(path.display()))
    }

    /// [`TrainConfig::load_over`] on a string.
    pub fn from_json_over(base: &Self, text: &str) -> crate::Result<Self> {
        let patch: serde_json::Value = serde_json::from_str(text).map_err(|e| crate::Error::Input(e.to_string()))?;
        let mut value = serde_json::to_value(base).map_err(|e| crate::Error::json("the base configuration", e))?;
        merge(&mut value, patch);
        let cfg: Self = serde_json::from_value(value).map_err(|e| crate::Error::Input(e.to_string()))?;
        cfg.check()?;
        Ok(cfg)
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a config always serializes")
    }

    /// Refuses sizes the decoders cannot be built with, with the reason.
    pub fn check(&self) -> crate::Result<()> {
        self.forward_config().check()?;
        if self.downscale == 0 || self.iterations_per_submit == 0 {
            return Err(crate::Error::input("downscale and iterations_per_submit must be ≥ 1"));
        }
        // A non-finite weight or rate makes every loss or update non-finite from the first
        // iteration: refuse it here, by name, rather than as a numerical-health stop.
        let weights = [
            ("l1_weight", self.l1_weight),
            ("ssim_weight", self.ssim_weight),
            ("reg_mu", self.reg_mu),
            ("reg_mu_threshold", self.reg_mu_threshold),
            ("reg_scale", self.reg_scale),
            ("reg_scale_threshold", self.reg_scale_threshold),
            ("vgg_weight", self.vgg_weight),
        ];
        if let Some((name, v)) = weights.iter().find(|(_, v)| !v.is_finite() || *v < 0.0) {
            return Err(crate::Error::Input(format!("{name} = {v} must be finite and ≥ 0")));
        }
        if let Some((name, v)) = [("lr_code", self.lr_code), ("lr_decoders", self.lr_decoders)]
            .iter()
            .find(|(_, v)| !v.is_finite() || *v <= 0.0)
        {
            return Err(crate::Error::Input(format!("{name} = {v} must be finite and > 0")));
        }
        if self.vgg_start == Some(0) {
            return Err(crate::Error::input("vgg_start = 0: iterations count from 1 (null: half the run)"));
        }
        Ok(())
    }

    /// The first iteration (1-based) with the perceptual term, `None` when it is off.
    pub fn perceptual_from(&self) -> Option<u32> {
        (self.vgg_weight > 0.0).then(|| self.vgg_start.unwrap_or(self.iterations / 2 + 1))
    }

    /// The engine's model description.
    pub fn model_config(&self) -> ModelConfig {
        self.forward_config().model_config(self.lr_code, self.lr_decoders)
    }

    /// What the forward pass of the trained avatar depends on (its avatar file carries it).
    pub fn forward_config(&self) -> avatar::model::ForwardConfig {
        avatar::model::ForwardConfig {
            model: self.model.clone(),
            g: self.g,
            min_coverage: self.min_coverage,
            intersections_per_gaussian: self.intersections_per_gaussian,
            sampling: self.sampling,
            deformation: self.deformation,
            emotion_code: self.emotion_code,
            antialias: self.antialias,
            filter3d_scale: self.filter3d_scale,
        }
    }

    /// Photometric weights.
    pub fn loss_weights(&self) -> LossWeights {
        LossWeights { l1: self.l1_weight, ssim: self.ssim_weight }
    }

    /// Regularizer weights.
    pub fn regularizer_weights(&self) -> RegularizerWeights {
        RegularizerWeights {
            mu: self.reg_mu,
            mu_threshold: self.reg_mu_threshold,
            scale: self.reg_scale,
            scale_threshold: self.reg_scale_threshold,
        }
    }
}

fn merge(base: &mut serde_json::Value, patch: serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_check_and_round_trip_through_json() {
        for cfg in [TrainConfig::paper(), TrainConfig::small()] {
            cfg.check().unwrap();
            let back: TrainConfig = serde_json::from_str(&cfg.to_json()).unwrap();
            assert_eq!(back, cfg);
        }
        let small = TrainConfig::small();
        let partial = TrainConfig::from_json_over(&small, r#"{"g": 32, "init": {"color": 0.25}}"#).unwrap();
        assert_eq!(
            (partial.g, partial.init.color, partial.init.output_gain, &partial.model),
            (32, 0.25, small.init.output_gain, &small.model)
        );
        assert!(TrainConfig::from_json_over(&small, r#"{"gg": 32}"#).is_err(), "unknown fields are refused");
        for (field, bad, allowed) in [
            ("sampling", "\"uv\"", ["global_uv", "local_uv"]),
            ("deformation", "\"rigid\"", ["jacobian", "scaled_rotation"]),
        ] {
            let e = TrainConfig::from_json_over(&small, &format!("{{\"{field}\": {bad}}}")).unwrap_err().to_string();
            assert!(allowed.iter().all(|a| e.contains(a)), "{field}: {e}");
        }
        let e = TrainConfig::from_json_over(&small, r#"{"antialias": "mip3"}"#).unwrap_err().to_string();
        assert!(["none", "mip2d", "mip"].iter().all(|a| e.contains(a)), "antialias: {e}");
        let e = TrainConfig::from_json_over(&small, r#"{"emotion_code": "no"}"#).unwrap_err().to_string();
        assert!(e.contains("emotion_code") || e.contains("boolean"), "{e}");
        let c = TrainConfig::from_json_over(
            &small,
            r#"{"sampling": "local_uv", "deformation": "scaled_rotation", "emotion_code": false}"#,
        )
        .unwrap();
        assert_eq!(
            (c.sampling, c.deformation, c.emotion_code),
            (Sampling::LocalUv, Deformation::ScaledRotation, false)
        );
        assert_eq!(c.model_config().code_len, EXPRESSION_LEN + POSE_LEN, "η left out of the decoders' input");
        let p = TrainConfig::paper();
        assert_eq!((p.sampling, p.deformation, p.emotion_code), (Sampling::GlobalUv, Deformation::Jacobian, true));
        // `none` is not written (the files of a run without it stay as they were); `mip2d` is,
        // and reads back.
        assert_eq!((p.antialias, small.antialias), (Antialias::None, Antialias::None));
        assert!(!p.to_json().contains("antialias"), "{}", p.to_json());
        let aa = TrainConfig::from_json_over(&small, r#"{"antialias": "mip2d"}"#).unwrap();
        assert_eq!(aa.antialias, Antialias::Mip2d);
        assert!(aa.to_json().contains(r#""antialias": "mip2d""#), "{}", aa.to_json());
        assert_eq!(TrainConfig::from_json_over(&small, &aa.to_json()).unwrap(), aa);
        assert_eq!(aa.forward_config().variant().antialias, Antialias::Mip2d);
        let mip = TrainConfig::from_json_over(&small, r#"{"antialias": "mip", "filter3d_scale": 0.3}"#).unwrap();
        assert_eq!((mip.antialias, mip.forward_config().filter3d_scale), (Antialias::Mip, 0.3));
        assert!(mip.check().is_ok() && !small.to_json().contains("filter3d_scale"));
        for bad in ["-0.1", "-1e30"] {
            let c = TrainConfig::from_json_over(&small, &format!(r#"{{"antialias": "mip", "filter3d_scale": {bad}}}"#));
            let e = c.and_then(|c| c.check()).unwrap_err().to_string();
            assert!(e.contains("filter3d_scale") && e.contains("finite and ≥ 0"), "{bad}: {e}");
        }
        assert_eq!(
            (
                small.resident_targets_mib,
                TrainConfig::from_json_over(&small, r#"{"resident_targets_mib": 0}"#).unwrap().resident_targets_mib
            ),
            (4096, 0)
        );
        assert!(TrainConfig::from_json_over(&small, r#"{"model": {"r": 128}}"#).is_err(), "bad sizes are refused");
        let mut bad = TrainConfig::small();
        bad.model.r = 48;
        assert!(bad.check().is_err());
        for patch in [r#"{"l1_weight": 1e39}"#, r#"{"vgg_weight": -1}"#, r#"{"lr_code": 0}"#, r#"{"vgg_start": 0}"#] {
            let e = TrainConfig::from_json_over(&small, patch).unwrap_err();
            let field = patch.split('"').nth(1).unwrap();
            assert!(e.to_string().contains(field), "{patch}: {e}");
        }
    }

    #[test]
    fn the_perceptual_term_starts_at_half_the_run_unless_told() {
        let mut cfg = TrainConfig { iterations: 1000, ..TrainConfig::paper() };
        assert_eq!(cfg.perceptual_from(), Some(501));
        cfg.vgg_start = Some(7);
        assert_eq!(cfg.perceptual_from(), Some(7));
        cfg.vgg_weight = 0.0;
        assert_eq!(cfg.perceptual_from(), None);
        assert_eq!(TrainConfig::small().perceptual_from(), None);
    }
}
