//! The model's trainable state, allocated once: the decoder [`Stack`] (Exp2Code, `D_g`, `D_a`
//! with the view embedding; its flat parameter and gradient buffers), and Adam's two moment
//! buffers of the same length. Initialization: the stack's seeded weight-norm init, then the
//! two output layers (`geometry.up*` last, `appearance.top*` last) get their gains scaled by
//! `init.output_gain` and constant biases — quaternion `w`, log-scale, opacity logit, RGB — so
//! training starts from small, unrotated, half-opaque, grey Gaussians on the surface (μˡ ≈ 0).

use avatar::presets::TexAvatarsStacks;
use engine::kernels::model::{GEOMETRY_LOG_SCALE, GEOMETRY_OPACITY, GEOMETRY_QUATERNION};
use engine::kernels::nn::stack::{Stack, StackSpec};
use engine::kernels::optim::adam::AdamGroup;
use engine::{Buffer, Context, MemoryKind};

use super::config::TrainConfig;

/// See the module docs.
#[derive(Debug)]
pub struct ModelParams {
    /// The decoders (tensors `code`, `view` in; `geometry [11][R][R]`, `appearance [3][R][R]` out).
    pub stack: Stack,
    /// Adam first moments.
    pub m: Buffer<f32>,
    /// Adam second moments.
    pub v: Buffer<f32>,
    /// One Adam group per stack group.
    pub groups: Vec<AdamGroup>,
}

/// The index of the layer writing tensor `name`.
fn layer_writing(spec: &StackSpec, name: &str) -> usize {
    let t = spec.find(name);
    spec.layers.iter().position(|l| l.output.0 == t).unwrap_or_else(|| panic!("no layer writes \"{name}\""))
}

/// The initial flat parameter vector (see the module docs); `log_scale` is the resolved
/// log-scale bias.
pub fn initial_params(spec: &StackSpec, cfg: &TrainConfig, log_scale: f32) -> Vec<f32> {
    let mut p = spec.initial_params(cfg.init.seed);
    let (offsets, _, _) = spec.param_layout();
    let r2 = cfg.model.r * cfg.model.r;
    for (tensor, biases) in [
        (
            "geometry",
            vec![
                (GEOMETRY_QUATERNION..GEOMETRY_QUATERNION + 1, cfg.init.quaternion_w),
                (GEOMETRY_LOG_SCALE..GEOMETRY_LOG_SCALE + 3, log_scale),
                (GEOMETRY_OPACITY..GEOMETRY_OPACITY + 1, cfg.init.opacity_logit),
            ],
        ),
        ("appearance", vec![(0..3, cfg.init.color)]),
    ] {
        let l = layer_writing(spec, tensor);
        let shape = spec.layers[l].shape;
        let base = offsets[l];
        for g in &mut p[base + shape.gain_offset()..base + shape.gain_offset() + shape.out_channels] {
            *g *= cfg.init.output_gain;
        }
        assert!(
            shape.untied_bias() && shape.bias_len() == shape.out_channels * r2,
            "the output layers are transposed convs with untied [C][R][R] biases"
        );
        for (channels, value) in biases {
            for c in channels {
                let at = base + shape.bias_offset() + c * r2;
                p[at..at + r2].iter_mut().for_each(|b| *b += value);
            }
        }
    }
    p
}

impl ModelParams {
    /// Builds the stack of `cfg`, uploads the initial parameters, zeroes the moments.
    pub fn new(ctx: &Context, cfg: &TrainConfig, log_scale: f32) -> engine::Result<Self> {
        let spec = StackSpec::texavatars(&cfg.model_config());
        let params = initial_params(&spec, cfg, log_scale);
        let stack = Stack::new(ctx, spec)?;
        stack.upload_params(ctx, &params)?;
        let zeros = vec![0.0f32; params.len()];
        let m = Buffer::from_slice(ctx, &zeros, MemoryKind::DeviceLocal, "adam m")?;
        let v = Buffer::from_slice(ctx, &zeros, MemoryKind::DeviceLocal, "adam v")?;
        let groups = stack.adam_groups();
        Ok(Self { stack, m, v, groups })
    }

    /// Trainable parameters.
    pub fn len(&self) -> usize {
        self.stack.param_len()
    }

    /// Whether there are none (never for a checked config).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
