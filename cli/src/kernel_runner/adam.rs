//! Runner adapter for one Adam step (the `adam` reference file): `param`, `grad`, `m`, `v` in,
//! `param_out`, `m_out`, `v_out` out, hyper-parameters in the metadata.
//!
//! The kernel updates its state in place, so the file's `param`, `m`, `v` stay in buffers of
//! their own and are copied into the working buffers before every run (outside the timed
//! scope): the written outputs are one step from the file's state however many times
//! `--repeat` runs it.

use engine::kernels::optim::adam::{Adam, AdamBuffers, AdamConfig, AdamGroup};
use engine::Recorder;

use super::dims::N;
use super::tensors::Outputs;
use super::texel::{download, scratch, upload};
use super::{f32_tensor, KernelInfo, RunnerError, Session, TensorInfo};

const PARAM: TensorInfo = f32_tensor("param", &[N]);
const GRAD: TensorInfo = f32_tensor("grad", &[N]);
const M: TensorInfo = f32_tensor("m", &[N]);
const V: TensorInfo = f32_tensor("v", &[N]);

/// One Adam step.
pub static ADAM: KernelInfo = KernelInfo {
    name: "adam",
    about:
        "one torch.optim.Adam step (bias-corrected, eps after the square root, no weight decay) on flat float32 state",
    params: &[
        ("lr", "learning rate (required)"),
        ("step", "step t >= 1, counted from 1 as PyTorch does (required)"),
        ("beta1", "first-moment decay in [0, 1) (default 0.9)"),
        ("beta2", "second-moment decay in [0, 1) (default 0.999)"),
        ("eps", "added after the square root, >= 0 (default 1e-15)"),
    ],
    inputs: &[PARAM, GRAD, M, V],
    outputs: &[f32_tensor("param_out", &[N]), f32_tensor("m_out", &[N]), f32_tensor("v_out", &[N])],
    upstream: &[],
    grads: &[],
    unit: "parameters",
    run: run_adam,
};

fn config(s: &Session<'_>) -> Result<(AdamConfig, f32, u32), RunnerError> {
    let defaults = AdamConfig::default();
    let beta = |key: &str, default: f32| -> Result<f32, RunnerError> {
        let b = s.input.param(key, Some(f64::from(default)))?;
        if (0.0..1.0).contains(&b) {
            Ok(b as f32)
        } else {
            Err(RunnerError::BadParam { name: key.into(), reason: format!("{b} is not in [0, 1)") })
        }
    };
    let (beta1, beta2) = (beta("beta1", defaults.beta1)?, beta("beta2", defaults.beta2)?);
    let eps = s.input.param("eps", Some(f64::from(defaults.eps)))?;
    if eps < 0.0 {
        return Err(RunnerError::BadParam { name: "eps".into(), reason: format!("{eps} is negative") });
    }
    let lr = s.input.param("lr", None)? as f32;
    let step = s.input.size_param("step", None)?;
    Ok((AdamConfig { beta1, beta2, eps: eps as f32 }, lr, step))
}

fn run_adam(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let (param, grad, m, v) = (s.f32(&PARAM)?, s.f32(&GRAD)?, s.f32(&M)?, s.f32(&V)?);
    let n = s.size("N");
    let (cfg, lr, step) = config(s)?;
    let adam = Adam::new(s.ctx, cfg)?;
    // `upload` pads an empty tensor to one element; all four buffers stay one length.
    let (param0, grad_b, m0, v0) = (
        upload(s.ctx, &param, "param (file)")?,
        upload(s.ctx, &grad, "grad")?,
        upload(s.ctx, &m, "m (file)")?,
        upload(s.ctx, &v, "v (file)")?,
    );
    let len = param0.len();
    let (param_b, m_b, v_b) = (scratch(s.ctx, len, "param")?, scratch(s.ctx, len, "m")?, scratch(s.ctx, len, "v")?);
    let reset = |rec: &mut Recorder| {
        rec.copy_buffer(param0.whole(), param_b.whole());
        rec.copy_buffer(m0.whole(), m_b.whole());
        rec.copy_buffer(v0.whole(), v_b.whole());
    };
    let state = AdamBuffers { params: &param_b, grads: &grad_b, m: &m_b, v: &v_b };
    let groups = [AdamGroup { offset: 0, len: n, lr }];
    s.execute_from(n, &reset, &|rec| adam.record_step(rec, &state, &groups, step), &|_| {})?;
    let mut out = Outputs::default();
    out.f32("param_out", vec![n], download(s.ctx, &param_b, n)?);
    out.f32("m_out", vec![n], download(s.ctx, &m_b, n)?);
    out.f32("v_out", vec![n], download(s.ctx, &v_b, n)?);
    Ok(out)
}
