//! The photometric loss of DESIGN §5 step 6: `L = λ_L1·L1 + λ_SSIM·(1 − SSIM)` between a
//! rendered image and its target, with its adjoint to the rendered image (the target is
//! constant) — forward, adjoint and the scalar reduction all on the GPU.
//!
//! - Images: planar float32 `[C][H][W]` (channel `c`, row `y`, column `x` at
//!   `(c·H + y)·W + x`), image and target of one [`ImageShape`]; any `C, H, W ≥ 1`.
//! - [`l1`]: `mean(|x − t|)` over all `C·H·W` elements; its gradient is `sign(x − t)/n` with
//!   `sign(0) = 0` (PyTorch's convention, so identical pixels get no gradient). Also
//!   `mse = mean((x − t)²)` for PSNR, forward only.
//! - [`ssim`]: exactly 3DGS `ssim()`: an 11×11 Gaussian window (σ 1.5, normalized), zero
//!   padding with "same" output size (window sums count out-of-image pixels as zeros and are
//!   not renormalized), per channel, `C1 = 0.01²`, `C2 = 0.03²`, mean over channels and pixels.
//! - [`photometric`]: the GPU kernels ([`photometric::PhotometricLoss`]) and the combined CPU
//!   reference. The loss values land in a small device buffer of [`LOSS_VALUES`] floats
//!   (`[loss, l1, ssim, mse]`, see [`LossValues`]); the host reads it only by downloading it.
//!
//! Every CPU reference here is float64 and is the contract the GPU kernels are tested against.

pub mod l1;
pub mod photometric;
pub mod ssim;

/// Floats in the loss-values buffer: `[loss, l1, ssim, mse]`.
pub const LOSS_VALUES: usize = 4;

/// Shape of a planar image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageShape {
    /// Channels (3 for RGB).
    pub channels: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

impl ImageShape {
    /// An RGB image.
    pub fn rgb(height: usize, width: usize) -> Self {
        Self { channels: 3, height, width }
    }

    /// Elements `C·H·W`.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// True when the image has no elements (the loss of such an image is undefined).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub(crate) fn assert_valid(&self) {
        assert!(!self.is_empty(), "photometric loss of an empty image {self:?}: the mean is undefined");
    }
}

/// Weights of the two terms; [`Default`] is the paper's `0.8·L1 + 0.2·(1 − SSIM)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossWeights {
    /// λ_L1.
    pub l1: f32,
    /// λ_SSIM (multiplies `1 − SSIM`).
    pub ssim: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self { l1: 0.8, ssim: 0.2 }
    }
}

/// The loss values as the GPU writes them (`[loss, l1, ssim, mse]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossValues<T> {
    /// `λ_L1·l1 + λ_SSIM·(1 − ssim)`.
    pub loss: T,
    /// `mean(|x − t|)`.
    pub l1: T,
    /// Mean SSIM.
    pub ssim: T,
    /// `mean((x − t)²)`; PSNR is `−10·log10(mse)` for images in `[0, 1]`.
    pub mse: T,
}

impl LossValues<f32> {
    /// Reads the values from a downloaded loss-values buffer.
    pub fn from_slice(values: &[f32]) -> Self {
        assert!(values.len() >= LOSS_VALUES, "a loss-values buffer holds {LOSS_VALUES} floats; got {}", values.len());
        Self { loss: values[0], l1: values[1], ssim: values[2], mse: values[3] }
    }
}
