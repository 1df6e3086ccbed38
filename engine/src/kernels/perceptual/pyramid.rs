//! The VGG16 pyramid perceptual loss of the training objective (TexAvatars' released code,
//! after First Order Motion Model), for one image pair `[3][H][W]`, and its gradient to the
//! image:
//!
//! `L = Σ_{s ∈ 1,2,4,8} Σ_{i ∈ relu1_1, relu2_1, relu3_1, relu4_1, relu5_1} 10 · mean|f_i(a_s) − f_i(b_s)|`
//!
//! with `a_s = norm(clamp(down_s(a), 0, 1))`: the anti-aliased downsampling of FOMM's
//! `AntiAliasInterpolation2d` (separable Gaussian σ = (s − 1)/2, radius round(4σ), normalized,
//! **zero** padding, every s-th sample from 0: `⌈H/s⌉ × ⌈W/s⌉`), then at every level the clamp
//! and ImageNet normalization `(x − mean)/std` (FOMM's VGG normalizes its own input). The
//! reference pins this: normalizing before downsampling, or reflect padding, change the value;
//! and its gradient at pixels exactly 0 or 1 is that of the coarser levels alone, i.e. the
//! clamp is per level and passes no gradient at the bounds (`0 < x < 1`). For an image in
//! `[0, 1]` the value equals clamping first (a normalized blur stays in `[0, 1]`). The target
//! gets no gradient.
//!
//! Needs `H, W ≥ 128` (relu5_1 at scale 1/8 sits after four pools). One set of activations per
//! image at full size serves every scale in turn (the recorder orders the reuse).

use crate::buffer::Buffer;
use crate::kernels::nn::layer::{at, At};
use crate::recorder::Recorder;
use crate::{Context, MemoryKind, Result};

use super::vgg::{op_shapes, ops_through, Vgg16, VggActivations};
use super::weights::VggWeights;
use super::{check_scratch, Affine, ImagePair, LossOut, PercKernels, TapKind};

/// Pyramid strides.
pub const SCALES: [usize; 4] = [1, 2, 4, 8];
/// Convs whose ReLU outputs the loss compares (relu1_1 … relu5_1).
pub const PERCEPTUAL_TAPS: [usize; 5] = [0, 2, 4, 7, 10];
/// Weight of every tap.
pub const TAP_WEIGHT: f32 = 10.0;
const LAST: usize = 10;
const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The loss: VGG16 and the small kernels.
#[derive(Debug)]
pub struct PerceptualLoss {
    k: PercKernels,
    vgg: Vgg16,
}

/// Scratch for images up to `h × w`.
#[derive(Debug)]
pub struct PerceptualScratch {
    height: usize,
    width: usize,
    level: [Buffer<f32>; 2],
    input: [Buffer<f32>; 2],
    acts_a: VggActivations,
    acts_b: VggActivations,
    d_input: Buffer<f32>,
    d_level: Buffer<f32>,
    partials: Buffer<f32>,
    with_grad: bool,
}

/// Pixels of every (scale, tap), in recording order, and their total.
fn tap_pixels(h: usize, w: usize) -> (Vec<usize>, usize) {
    let mut px = Vec::new();
    for s in SCALES {
        let shapes = op_shapes(h.div_ceil(s), w.div_ceil(s), ops_through(LAST));
        px.extend(PERCEPTUAL_TAPS.iter().map(|&i| shapes[ops_through(i) - 1].1).map(|(_, a, b)| a * b));
    }
    let total = px.iter().sum();
    (px, total)
}

/// ImageNet normalization of the image clamped to `[0, 1]`.
fn normalize_map() -> Affine {
    Affine { mul: std::array::from_fn(|c| 1.0 / STD[c]), add: std::array::from_fn(|c| -MEAN[c] / STD[c]), clamp: true }
}

impl PerceptualLoss {
    /// Uploads the VGG16 weights and creates the pipelines.
    pub fn new(ctx: &Context, weights: &VggWeights) -> Result<Self> {
        Ok(Self { k: PercKernels::new(ctx)?, vgg: Vgg16::new(ctx, weights)? })
    }

    /// Scratch for images up to `h × w`; `with_grad` for [`PerceptualLoss::record`] with a gradient.
    pub fn scratch(&self, ctx: &Context, h: usize, w: usize, with_grad: bool) -> Result<PerceptualScratch> {
        assert!(
            h >= 128 && w >= 128,
            "the perceptual loss needs images of at least 128×128 (relu5_1 at 1/8), got {h}×{w}"
        );
        let n = 3 * h * w;
        let small = 3 * h.div_ceil(2) * w.div_ceil(2);
        let buf = |len: usize, name: &str| Buffer::new(ctx, len, MemoryKind::DeviceLocal, name);
        Ok(PerceptualScratch {
            height: h,
            width: w,
            level: [buf(small, "perceptual level a")?, buf(small, "perceptual level b")?],
            input: [buf(n, "perceptual input a")?, buf(n, "perceptual input b")?],
            acts_a: VggActivations::new(ctx, h, w, LAST, with_grad, "perceptual a")?,
            acts_b: VggActivations::new(ctx, h, w, LAST, false, "perceptual b")?,
            d_input: buf(n, "perceptual d input")?,
            d_level: buf(small, "perceptual d level")?,
            partials: buf(tap_pixels(h, w).1, "perceptual partials")?,
            with_grad,
        })
    }

    /// Records `out.value[0] = L(image, target)` and with `out.grad` `d_image (+)= grad.scale · ∂L/∂image`.
    pub fn record(&self, rec: &mut Recorder, images: ImagePair<'_>, s: &PerceptualScratch, out: LossOut<'_>) {
        let (ImagePair { image, target, h, w }, LossOut { value, grad }) = (images, out);
        check_scratch("perceptual loss", (h, w), 128, (s.height, s.width), s.with_grad, grad.is_some());
        let map = normalize_map();
        let (px, total) = tap_pixels(h, w);
        let mut offset = 0;
        for (si, &scale) in SCALES.iter().enumerate() {
            let (lh, lw) = (h.div_ceil(scale), w.div_ceil(scale));
            let images = [image, target];
            let level = |k: usize| if scale == 1 { images[k] } else { at(&s.level[k], 0) };
            for (k, &x) in images.iter().enumerate() {
                if scale > 1 {
                    self.k.down(rec, 3, (h, w), scale, x, at(&s.level[k], 0));
                }
                self.k.affine(rec, lh * lw, &map, level(k), at(&s.input[k], 0));
            }
            self.vgg.record_forward(rec, at(&s.input[0], 0), lh, lw, LAST, &s.acts_a);
            self.vgg.record_forward(rec, at(&s.input[1], 0), lh, lw, LAST, &s.acts_b);
            let shapes = op_shapes(lh, lw, ops_through(LAST));
            let taps_at = offset;
            let record_tap = |rec: &mut Recorder, t: usize, g: Option<(At<'_>, f32, bool)>| {
                let i = PERCEPTUAL_TAPS[t];
                let channels = shapes[ops_through(i) - 1].1 .0;
                let o = taps_at + px[si * PERCEPTUAL_TAPS.len()..][..t].iter().sum::<usize>();
                self.k.tap(
                    rec,
                    TapKind::L1(TAP_WEIGHT),
                    channels,
                    px[si * PERCEPTUAL_TAPS.len() + t],
                    at(s.acts_a.conv_output(i), 0),
                    at(s.acts_b.conv_output(i), 0),
                    at(&s.partials, o),
                    g,
                );
            };
            offset += px[si * PERCEPTUAL_TAPS.len()..][..PERCEPTUAL_TAPS.len()].iter().sum::<usize>();
            let d_input = at(&s.d_input, 0);
            self.vgg.record_taps(rec, &PERCEPTUAL_TAPS, (lh, lw), LAST, &s.acts_a, d_input, grad, record_tap);
            let Some(g) = grad else { continue };
            // Normalization and clamp, then the downsampling's adjoint, into d_image: scale 1
            // writes it (or adds, as the caller asked), the coarser levels add.
            if scale == 1 {
                self.k.affine_backward(rec, h * w, &map, image, d_input, g.d_image, g.accumulate);
            } else {
                self.k.affine_backward(rec, lh * lw, &map, at(&s.level[0], 0), d_input, at(&s.d_level, 0), false);
                self.k.down_backward(rec, 3, (h, w), scale, at(&s.d_level, 0), g.d_image, true);
            }
        }
        self.k.reduce(rec, total, at(&s.partials, 0), value);
    }
}
