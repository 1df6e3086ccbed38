//! Runner adapter for the photometric loss's SSIM term (the `ssim` reference file).

use engine::kernels::loss::photometric::{GradMode, GradOutput, LossImages, PhotometricLoss};
use engine::kernels::loss::{ImageShape, LossWeights, LOSS_VALUES};

use super::dims::{C, D1, H, W};
use super::tensors::Outputs;
use super::texel::{download, scratch, upload};
use super::{f32_tensor, KernelInfo, RunnerError, Session, TensorInfo};

const IMAGE: TensorInfo = f32_tensor("image", &[C, H, W]);
const TARGET: TensorInfo = f32_tensor("target", &[C, H, W]);
const D_SSIM: TensorInfo = f32_tensor("d_ssim", &[D1]);

/// SSIM of an image against a target.
pub static SSIM: KernelInfo = KernelInfo {
    name: "ssim",
    about: "3DGS ssim(): 11x11 Gaussian window (sigma 1.5), zero padding, mean over channels and pixels; adjoint to image (d_ssim optional, default 1)",
    params: &[],
    inputs: &[IMAGE, TARGET],
    outputs: &[f32_tensor("ssim", &[D1])],
    upstream: &[D_SSIM],
    grads: &[f32_tensor("d_image", &[C, H, W])],
    unit: "pixels",
    run: run_ssim,
};

fn run_ssim(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let (image, target) = (s.f32(&IMAGE)?, s.f32(&TARGET)?);
    let shape = ImageShape { channels: s.size("C"), height: s.size("H"), width: s.size("W") };
    // The reference file's d_image is d ssim / d image: an upstream of 1 unless one is given.
    let d_ssim = if s.backward && s.input.has(D_SSIM.name) { s.f32(&D_SSIM)?[0] } else { 1.0 };
    let loss = PhotometricLoss::new(s.ctx)?;
    let (image_b, target_b) = (upload(s.ctx, &image, "image")?, upload(s.ctx, &target, "target")?);
    let (scratch_b, values_b, grad_b) = (
        scratch(s.ctx, loss.scratch_requirements(shape), "loss scratch")?,
        scratch(s.ctx, LOSS_VALUES, "loss values")?,
        scratch(s.ctx, shape.len(), "d_image")?,
    );
    let images = LossImages { image: &image_b, target: &target_b, shape };
    // Loss = 1 − SSIM, so d ssim / d image = −d loss / d image.
    let weights = LossWeights { l1: 0.0, ssim: 1.0 };
    let out = GradOutput { grad: &grad_b, scale: -d_ssim, mode: GradMode::Overwrite };
    s.execute(
        shape.height * shape.width,
        &|rec| loss.record(rec, images.pass(weights, &scratch_b), &values_b),
        &|rec| loss.record_backward(rec, images.pass(weights, &scratch_b), out),
    )?;
    let values = download(s.ctx, &values_b, LOSS_VALUES)?;
    let mut o = Outputs::default();
    o.f32("ssim", vec![1], vec![values[2]]);
    if s.backward {
        o.f32("d_image", vec![shape.channels, shape.height, shape.width], download(s.ctx, &grad_b, shape.len())?);
    }
    Ok(o)
}
