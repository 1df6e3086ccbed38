//! The TexAvatars model as a renderer needs it (DESIGN §5, §7): the code layout
//! `z = [ψ (100), θ (15), η (128)]`, the decoder sizes, and what the forward pass takes from a
//! training configuration — the sample grid `G`, its coverage threshold, the tile-bin
//! capacity per Gaussian and the paper's ablations ([`Sampling`], [`Deformation`], the emotion
//! code). The trainer's configuration embeds these; an avatar file carries them
//! ([`crate::file`]).

use crate::presets::ModelConfig;
use serde::{Deserialize, Serialize};

/// The largest initial tile-bin capacity per Gaussian [`ForwardConfig::check`] accepts (the
/// presets use 8).
pub const MAX_INTERSECTIONS_PER_GAUSSIAN: f32 = 1024.0;

/// Code length: ψ (100) + θ (15) + η (128), DESIGN §5 step 2.
pub const EXPRESSION_LEN: usize = 100;
/// Pose parameters θ.
pub const POSE_LEN: usize = 15;
/// Emotion code η.
pub const EMOTION_LEN: usize = 128;
/// `z = [ψ, θ, η]`.
pub const CODE_LEN: usize = EXPRESSION_LEN + POSE_LEN + EMOTION_LEN;

/// Decoder sizes (the free fields of [`ModelConfig`]; the code length and output channels are
/// fixed by the model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSizes {
    /// Texel map side `R` (a power-of-two multiple ≥ 2× of `feature_size`).
    pub r: usize,
    /// Exp2Code output channels.
    pub feature_channels: usize,
    /// Exp2Code output side.
    pub feature_size: usize,
    /// `D_g` widths (top ones dropped at smaller R).
    pub geometry_widths: Vec<usize>,
    /// `D_a` transposed convs before the view concat.
    pub appearance_up: Vec<usize>,
    /// View-embedding widths (two stride-2 3×3 convs).
    pub view_widths: [usize; 2],
    /// `D_a` 3×3 convs after the concat.
    pub appearance_convs: Vec<usize>,
    /// `D_a` transposed convs before the output layer (top ones dropped at smaller R).
    pub appearance_top: Vec<usize>,
}

/// Sizes or settings the decoders cannot be built from; the message names the field.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

impl From<ConfigError> for String {
    fn from(e: ConfigError) -> String {
        e.0
    }
}

impl ModelSizes {
    /// Refuses sizes the decoders cannot be built from, naming the field.
    pub fn check(&self) -> Result<(), ConfigError> {
        let m = self;
        let pow2_multiple =
            |r: usize, of: usize| of > 0 && r >= 2 * of && r.is_multiple_of(of) && (r / of).is_power_of_two();
        if !pow2_multiple(m.r, m.feature_size) {
            return Err(ConfigError(format!(
                "model.r = {} must be a power-of-two multiple (≥ 2×) of model.feature_size = {}",
                m.r, m.feature_size
            )));
        }
        let levels = (m.r / m.feature_size).trailing_zeros() as usize;
        if m.geometry_widths.len() + 1 < levels {
            return Err(ConfigError(format!("model.geometry_widths needs {} entries at R = {}", levels - 1, m.r)));
        }
        if m.appearance_up.is_empty() {
            return Err(ConfigError("model.appearance_up needs at least one width".into()));
        }
        let concat = m.feature_size << m.appearance_up.len();
        if !pow2_multiple(m.r, concat) {
            return Err(ConfigError(format!(
                "the view concat side {concat} (feature_size·2^len(appearance_up)) must be at most R/2 = {}",
                m.r / 2
            )));
        }
        let top = (m.r / concat).trailing_zeros() as usize;
        if m.appearance_top.len() + 1 < top {
            return Err(ConfigError(format!("model.appearance_top needs {} entries at R = {}", top - 1, m.r)));
        }
        let widths = m
            .geometry_widths
            .iter()
            .chain(&m.appearance_up)
            .chain(&m.view_widths)
            .chain(&m.appearance_convs)
            .chain(&m.appearance_top);
        if m.feature_channels == 0 || widths.clone().any(|&w| w == 0) {
            return Err(ConfigError("every channel width must be positive".into()));
        }
        Ok(())
    }

    /// The engine's model description for codes of `code_len` floats; `lr_code` and
    /// `lr_decoders` only reach the stack's parameter groups (a forward-only stack never reads
    /// them).
    pub fn model_config(&self, code_len: usize, lr_code: f32, lr_decoders: f32) -> ModelConfig {
        ModelConfig {
            r: self.r,
            code_len,
            feature_channels: self.feature_channels,
            feature_size: self.feature_size,
            geometry_widths: self.geometry_widths.clone(),
            geometry_out: engine::kernels::model::GEOMETRY_CHANNELS,
            appearance_up: self.appearance_up.clone(),
            view_widths: self.view_widths,
            appearance_convs: self.appearance_convs.clone(),
            appearance_top: self.appearance_top.clone(),
            appearance_out: 3,
            lr_code,
            lr_decoders,
        }
    }
}

/// How the texel maps reach the sample points (the paper's §5.4 "global UV" ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// The paper's: lift every texel to global space with its face's frame, then resample the
    /// global attributes bilinearly (the Quasi-Phong Jacobian field).
    #[default]
    GlobalUv,
    /// Resample the local attributes (offset, rotation, scale, colour, opacity) at the sample
    /// points, then lift each sample with the frame of the face it lies in.
    LocalUv,
}

/// The per-face frame local attributes are lifted with (the paper's Jacobian ablation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Deformation {
    /// The paper's: the face Jacobian `[e1, e2, n/√‖n‖]` (stretch and shear with the face).
    #[default]
    Jacobian,
    /// GaussianAvatars': the face's orthonormal frame times one isotropic scale
    /// (`engine::kernels::texel::face_jacobian::FaceFrame::ScaledRotation`).
    ScaledRotation,
}

/// How the splatting filters Gaussians against the pixel grid (issue 34; DESIGN §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Antialias {
    /// 3DGS's: the screen-space dilation `Σ2D + 0.3·I` alone (gsplat's `classic`).
    #[default]
    None,
    /// gsplat's `antialiased` (Mip-Splatting's 2D filter): the dilation, with each Gaussian's
    /// opacity times `sqrt(det Σ2D / det(Σ2D + 0.3·I))`, so that a Gaussian much smaller than
    /// a pixel is dimmed instead of thickened (a head seen small keeps its thin structures).
    Mip2d,
    /// Mip-Splatting: the 3D smoothing filter, `Σ + s/ν²·I` with the opacity times
    /// `sqrt(det Σ / det(Σ + s/ν²·I))`, `ν` the highest sampling rate at which a training camera
    /// sees the Gaussian (`engine::kernels::splat::filter3d`): no Gaussian gets smaller than the
    /// finest training pixel, so rendering finer shows no gaps; and its 2D Mip filter, the
    /// compensated dilation of `mip2d` at `0.1·I` (`EPS_2D_MIP`) instead of `0.3·I`.
    Mip,
}

impl Antialias {
    /// The configuration's word for it.
    pub fn word(self) -> &'static str {
        match self {
            Antialias::None => "none",
            Antialias::Mip2d => "mip2d",
            Antialias::Mip => "mip",
        }
    }

    /// Whether it has the 3D smoothing filter.
    pub fn filter3d(self) -> bool {
        self == Antialias::Mip
    }

    /// Whether it is the default (left out of written configurations, so that a `none` run's
    /// files are byte for byte what they were before the switch existed).
    pub fn is_none(&self) -> bool {
        *self == Antialias::None
    }

    /// The screen-space dilation `ε` of `Σ2D + ε·I`.
    pub fn eps2d(self) -> f32 {
        use engine::kernels::splat::{EPS_2D, EPS_2D_MIP};
        match self {
            Antialias::None | Antialias::Mip2d => EPS_2D,
            Antialias::Mip => EPS_2D_MIP,
        }
    }

    /// `splatter` (made classic) set up for this filter.
    pub fn splatter(
        self,
        ctx: &engine::Context,
        splatter: engine::kernels::splat::render::Splatter,
    ) -> engine::Result<engine::kernels::splat::render::Splatter> {
        match self {
            Antialias::None => Ok(splatter),
            Antialias::Mip2d | Antialias::Mip => splatter.antialiased(ctx)?.with_eps2d(self.eps2d()),
        }
    }
}

impl Sampling {
    /// The configuration's word for it.
    pub fn word(self) -> &'static str {
        match self {
            Sampling::GlobalUv => "global_uv",
            Sampling::LocalUv => "local_uv",
        }
    }
}

impl Deformation {
    /// The configuration's word for it.
    pub fn word(self) -> &'static str {
        match self {
            Deformation::Jacobian => "jacobian",
            Deformation::ScaledRotation => "scaled_rotation",
        }
    }

    /// The engine's face-frame kernel for it.
    pub fn face_frame(self) -> engine::kernels::texel::face_jacobian::FaceFrame {
        use engine::kernels::texel::face_jacobian::FaceFrame;
        match self {
            Deformation::Jacobian => FaceFrame::Jacobian,
            Deformation::ScaledRotation => FaceFrame::ScaledRotation,
        }
    }
}

/// The forward pass's ablation switches (each default is the paper's method).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Variant {
    /// See [`Sampling`].
    pub sampling: Sampling,
    /// See [`Deformation`].
    pub deformation: Deformation,
    /// See [`Antialias`].
    pub antialias: Antialias,
}

fn yes() -> bool {
    true
}

/// Everything the forward pass of a trained avatar depends on besides its parameters and
/// template. The ablation switches default to the paper's method, so files written before they
/// existed read as what they are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForwardConfig {
    /// Decoder sizes.
    pub model: ModelSizes,
    /// Sample grid side `G`.
    pub g: usize,
    /// Kept samples have UV coverage at least this.
    pub min_coverage: f32,
    /// Initial tile-bin capacity per Gaussian (grown on overflow).
    pub intersections_per_gaussian: f32,
    /// See [`Sampling`].
    #[serde(default)]
    pub sampling: Sampling,
    /// See [`Deformation`].
    #[serde(default)]
    pub deformation: Deformation,
    /// Whether the decoders see the emotion code η (`false`: the code is `[ψ, θ]`, the
    /// emotion-code ablation).
    #[serde(default = "yes")]
    pub emotion_code: bool,
    /// See [`Antialias`]; absent from files written before it existed, and from `none`'s.
    #[serde(default, skip_serializing_if = "Antialias::is_none")]
    pub antialias: Antialias,
    /// The 3D filter's variance scale `s` (`antialias = "mip"`; Mip-Splatting's 0.2, absent
    /// from files when it is that).
    #[serde(default = "default_filter3d_scale", skip_serializing_if = "is_default_filter3d_scale")]
    pub filter3d_scale: f32,
}

/// Mip-Splatting's variance scale (`engine::kernels::splat::filter3d::FILTER3D_VARIANCE_SCALE`).
pub fn default_filter3d_scale() -> f32 {
    engine::kernels::splat::filter3d::FILTER3D_VARIANCE_SCALE
}

/// Whether `s` is [`default_filter3d_scale`] (left out of written configurations).
pub fn is_default_filter3d_scale(s: &f32) -> bool {
    s.to_bits() == default_filter3d_scale().to_bits()
}

impl ForwardConfig {
    /// The decoders' code length: `[ψ, θ, η]`, or `[ψ, θ]` without the emotion code (the
    /// prefix of [`frame_code`]'s layout, so one copy takes it).
    pub fn code_len(&self) -> usize {
        if self.emotion_code {
            CODE_LEN
        } else {
            EXPRESSION_LEN + POSE_LEN
        }
    }

    /// The sampling and deformation switches.
    pub fn variant(&self) -> Variant {
        Variant { sampling: self.sampling, deformation: self.deformation, antialias: self.antialias }
    }

    /// The engine's model description ([`ModelSizes::model_config`] at [`Self::code_len`]).
    pub fn model_config(&self, lr_code: f32, lr_decoders: f32) -> ModelConfig {
        self.model.model_config(self.code_len(), lr_code, lr_decoders)
    }

    /// The switches in words, as the refusals of another variant's files quote them (the
    /// antialiasing only when it is not `none`).
    pub fn switches(&self) -> String {
        let antialias =
            if self.antialias.is_none() { String::new() } else { format!(", antialias = {}", self.antialias.word()) };
        format!(
            "sampling = {}, deformation = {}, emotion_code = {}{antialias}",
            self.sampling.word(),
            self.deformation.word(),
            self.emotion_code
        )
    }

    /// Refuses a configuration the forward pass cannot be built from, naming the field.
    pub fn check(&self) -> Result<(), ConfigError> {
        self.model.check()?;
        if self.g < 2 {
            return Err(ConfigError(format!("g = {} must be ≥ 2", self.g)));
        }
        // An infinite or huge capacity would size the tile bins past any device (the renderer
        // grows them on overflow, so a small start is never wrong).
        if !(self.intersections_per_gaussian > 0.0 && self.intersections_per_gaussian <= MAX_INTERSECTIONS_PER_GAUSSIAN)
        {
            return Err(ConfigError(format!(
                "intersections_per_gaussian = {} must lie in (0, {MAX_INTERSECTIONS_PER_GAUSSIAN}]",
                self.intersections_per_gaussian
            )));
        }
        if !(self.filter3d_scale.is_finite() && self.filter3d_scale >= 0.0) {
            return Err(ConfigError(format!(
                "filter3d_scale = {} must be finite and ≥ 0 (the 3D filter's variance scale)",
                self.filter3d_scale
            )));
        }
        if !(0.0..=1.0).contains(&self.min_coverage) {
            return Err(ConfigError(format!("min_coverage = {} must lie in [0, 1]", self.min_coverage)));
        }
        Ok(())
    }
}

/// The code of a frame: `[ψ (100), θ (15), η (128)]`, each part zero-padded or truncated.
pub fn frame_code(expression: &[f32], pose: &[f32], emotion: &[f32]) -> Vec<f32> {
    let mut z = vec![0.0; CODE_LEN];
    for (part, at, len) in [
        (expression, 0, EXPRESSION_LEN),
        (pose, EXPRESSION_LEN, POSE_LEN),
        (emotion, EXPRESSION_LEN + POSE_LEN, EMOTION_LEN),
    ] {
        let k = part.len().min(len);
        z[at..at + k].copy_from_slice(&part[..k]);
    }
    z
}
