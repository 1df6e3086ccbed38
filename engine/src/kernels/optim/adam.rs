//! Adam with PyTorch semantics (`torch.optim.Adam`, no weight decay, no AMSGrad) over runs of
//! flat float32 parameter, gradient and moment buffers — one dispatch per parameter group:
//!
//! `m ← β₁m + (1 − β₁)g`, `v ← β₂v + (1 − β₂)g²`,
//! `p ← p − (lr/(1 − β₁ᵗ))·m/(√v/√(1 − β₂ᵗ) + ε)`, step `t` counted from 1 and passed as a push
//! constant (the bias corrections are computed on the GPU, so a recorded step differs from the
//! next only in `t`). Defaults `β = (0.9, 0.999)`, `ε = 1e-15` (DESIGN §6).
//!
//! Groups are `[offset, offset + len)` element runs with their own learning rate; they must lie
//! inside all four buffers (panic otherwise). Moments start at zero (the caller fills them).

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for, ELEMENTWISE_WORKGROUP};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

pub use crate::kernels::generated::{AdamParams, ADAM};

/// Hyper-parameters shared by all groups.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// β₁.
    pub beta1: f32,
    /// β₂.
    pub beta2: f32,
    /// ε (added after the square root).
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-15 }
    }
}

/// One parameter group: a run of elements with its learning rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamGroup {
    /// First element.
    pub offset: usize,
    /// Elements.
    pub len: usize,
    /// Learning rate.
    pub lr: f32,
}

/// The flat state Adam updates.
#[derive(Debug, Clone, Copy)]
pub struct AdamBuffers<'a> {
    /// Parameters (updated in place).
    pub params: &'a Buffer<f32>,
    /// Gradients.
    pub grads: &'a Buffer<f32>,
    /// First moments.
    pub m: &'a Buffer<f32>,
    /// Second moments.
    pub v: &'a Buffer<f32>,
}

/// CPU reference (float64 arithmetic on float32 state, as PyTorch's float32 update with the
/// bias corrections in double): one step at `step ≥ 1`.
pub fn adam_step_cpu(
    cfg: AdamConfig,
    lr: f32,
    step: u32,
    params: &mut [f32],
    grads: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    assert!(step >= 1, "Adam steps count from 1");
    let (b1, b2, eps, lr) = (f64::from(cfg.beta1), f64::from(cfg.beta2), f64::from(cfg.eps), f64::from(lr));
    let bias1 = 1.0 - b1.powi(step as i32);
    let bias2_sqrt = (1.0 - b2.powi(step as i32)).sqrt();
    for i in 0..params.len() {
        let g = f64::from(grads[i]);
        let mi = b1 * f64::from(m[i]) + (1.0 - b1) * g;
        let vi = b2 * f64::from(v[i]) + (1.0 - b2) * g * g;
        m[i] = mi as f32;
        v[i] = vi as f32;
        params[i] = (f64::from(params[i]) - lr / bias1 * mi / (vi.sqrt() / bias2_sqrt + eps)) as f32;
    }
}

/// The Adam kernel.
#[derive(Debug, Clone)]
pub struct Adam {
    kernel: Kernel<AdamParams>,
    config: AdamConfig,
}

impl Adam {
    /// Creates the pipeline with `config`.
    pub fn new(ctx: &Context, config: AdamConfig) -> Result<Self> {
        assert!(
            (0.0..1.0).contains(&config.beta1) && (0.0..1.0).contains(&config.beta2),
            "Adam betas {config:?} must lie in [0, 1)"
        );
        Ok(Self { kernel: Kernel::new(ctx, &ADAM)?, config })
    }

    /// The hyper-parameters.
    pub fn config(&self) -> AdamConfig {
        self.config
    }

    /// Records one step `step` (≥ 1) over every group (one dispatch each; empty groups record
    /// nothing).
    pub fn record_step(&self, rec: &mut Recorder, state: &AdamBuffers<'_>, groups: &[AdamGroup], step: u32) {
        assert!(step >= 1, "Adam steps count from 1 (PyTorch); got {step}");
        let len = state.params.len();
        assert!(
            state.grads.len() == len && state.m.len() == len && state.v.len() == len,
            "Adam: params ({len}), grads ({}), m ({}) and v ({}) must have one length",
            state.grads.len(),
            state.m.len(),
            state.v.len()
        );
        for g in groups {
            assert!(
                g.offset.checked_add(g.len).is_some_and(|end| end <= len),
                "Adam group {g:?} overflows the {len}-element parameter buffer \"{}\"",
                state.params.name()
            );
            if g.len == 0 {
                continue;
            }
            let p = AdamParams {
                offset: as_u32(g.offset, "group offset"),
                n: as_u32(g.len, "group length"),
                step,
                lr: g.lr,
                beta1: self.config.beta1,
                beta2: self.config.beta2,
                eps: self.config.eps,
            };
            let binds = [
                bind("Params", state.params),
                bind("Grads", state.grads),
                bind("Moment1", state.m),
                bind("Moment2", state.v),
            ];
            rec.dispatch(&self.kernel, &binds, &p, groups_for(g.len, ELEMENTWISE_WORKGROUP as usize));
        }
    }
}
