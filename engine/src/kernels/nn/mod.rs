//! Decoder layers of the TexAvatars model (DESIGN §7), forward and adjoint, on planar
//! `[C][H][W]` float32 activations, batch 1:
//!
//! - [`LayerKind::Linear`]: `y = act(g[o]·(v/‖v‖_F)·x + b)`, `v [out][in]`, `b [out]`.
//! - [`LayerKind::Conv3x3`]: 3×3 conv, pad 1, stride 1 or 2, `v [Cout][Cin][3][3]`, `b [Cout]`.
//! - [`LayerKind::ConvTranspose4x4`]: 4×4 transposed conv, stride 2, pad 1 (`H → 2H`),
//!   `v [Cin][Cout][4][4]`, untied bias `b [Cout][2H][2W]`.
//!
//! Weight norm everywhere: `w = g[o]·v/‖v‖_F` with the norm over the *whole* tensor and one
//! gain per output channel; `act` is LeakyReLU with a per-layer slope ([`Activation`]; the
//! identity is slope 1). A layer's parameters are one contiguous run `[v | g | b]` of a flat
//! buffer ([`LayerShape::param_len`]); gradients use the same layout in a gradient buffer.
//!
//! Modules: [`layer`] (the GPU kernels), [`gemm`] (their implicit-GEMM convolutions),
//! [`cpu`] (float64 references), [`resize`] (bilinear resize), [`init`] (seeded
//! initialization), [`stack`] (decoders declared as data), [`stack_cpu`] (the stack's float64 reference),
//! [`sq_error`] (a squared-error gradient for tests), [`plain`] (the same conv kernels with
//! plain, not weight-normalized, weights: VGG16), [`pool`] (2×2 max pool and its adjoint).

pub mod cpu;
pub mod gemm;
pub mod init;
pub mod layer;
pub mod plain;
pub mod pool;
pub mod resize;
pub mod sq_error;
pub mod stack;
pub mod stack_cpu;

pub use crate::kernels::generated::NnParams;
pub(crate) use crate::kernels::generated::{
    NN_FLAG_ACCUMULATE, NN_FLAG_ACTIVATE, NN_FLAG_BIAS_TIED, NN_FLAG_BIAS_UNTIED, NN_FLAG_INPUT_GRAD, NN_FLAG_SCALE_IN,
    NN_FLAG_THREAD_PER_CHANNEL,
};

/// Partial sums of `‖v‖²` per layer (`NORM_PARTS` in `nn_params.glsl`).
pub const NORM_PARTS: usize = 256;

/// LeakyReLU slope of the paper's decoders.
pub const LEAKY_SLOPE: f32 = 0.2;

/// The output nonlinearity of a layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// No nonlinearity (the last layer of a decoder).
    None,
    /// LeakyReLU with the given negative slope (> 0, so `sign(y)` = sign of the pre-activation,
    /// which the adjoint reads from `y`).
    LeakyRelu(f32),
    /// ReLU (slope 0; VGG16 of the perceptual metrics). The adjoint still reads the derivative
    /// from `y`: `y > 0` exactly where the pre-activation is, and `y = 0` gets derivative 0, as
    /// PyTorch's ReLU does at 0.
    Relu,
}

impl Activation {
    /// The negative slope (1 for the identity, 0 for ReLU).
    pub fn slope(self) -> f32 {
        match self {
            Activation::None => 1.0,
            Activation::Relu => 0.0,
            Activation::LeakyRelu(s) => {
                assert!(s > 0.0, "LeakyReLU slope {s} must be positive: the adjoint reads the sign from y");
                s
            }
        }
    }
}

/// The kind of a layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayerKind {
    /// Weight-normalized linear layer; the input is a `[in]` vector (`height = width = 1`); the
    /// output `[out]` may be read as any `[C][H][W]` with `C·H·W = out` (reshape is free).
    Linear,
    /// Weight-normalized 3×3 conv, pad 1, with this stride (1 or 2), tied bias.
    Conv3x3 {
        /// 1 or 2.
        stride: usize,
    },
    /// Weight-normalized 4×4 transposed conv, stride 2, pad 1, untied bias.
    ConvTranspose4x4,
}

/// Shape of one layer: kind, channels and *input* spatial size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerShape {
    /// The kind.
    pub kind: LayerKind,
    /// Input channels (input features for [`LayerKind::Linear`]).
    pub in_channels: usize,
    /// Output channels (output features for [`LayerKind::Linear`]).
    pub out_channels: usize,
    /// Input rows (1 for linear).
    pub height: usize,
    /// Input columns (1 for linear).
    pub width: usize,
}

impl LayerShape {
    /// A linear layer `in → out`.
    pub fn linear(inputs: usize, outputs: usize) -> Self {
        Self { kind: LayerKind::Linear, in_channels: inputs, out_channels: outputs, height: 1, width: 1 }.checked()
    }

    /// A 3×3 conv on `[cin][h][w]`.
    pub fn conv3x3(cin: usize, cout: usize, h: usize, w: usize, stride: usize) -> Self {
        Self { kind: LayerKind::Conv3x3 { stride }, in_channels: cin, out_channels: cout, height: h, width: w }
            .checked()
    }

    /// A 4×4/2/1 transposed conv on `[cin][h][w]`.
    pub fn conv_transpose(cin: usize, cout: usize, h: usize, w: usize) -> Self {
        Self { kind: LayerKind::ConvTranspose4x4, in_channels: cin, out_channels: cout, height: h, width: w }.checked()
    }

    /// Panics (caller bug) on zero sizes, a bad stride or a linear layer with a spatial size.
    pub fn checked(self) -> Self {
        assert!(
            self.in_channels > 0 && self.out_channels > 0 && self.height > 0 && self.width > 0,
            "layer {self:?}: every size must be positive"
        );
        match self.kind {
            LayerKind::Linear => {
                assert!(self.height == 1 && self.width == 1, "linear layer {self:?}: the input is a vector (1×1)")
            }
            LayerKind::Conv3x3 { stride } => {
                assert!(stride == 1 || stride == 2, "conv {self:?}: stride must be 1 or 2")
            }
            LayerKind::ConvTranspose4x4 => {}
        }
        self
    }

    /// Kernel side (1 for linear).
    pub fn ksize(&self) -> usize {
        match self.kind {
            LayerKind::Linear => 1,
            LayerKind::Conv3x3 { .. } => 3,
            LayerKind::ConvTranspose4x4 => 4,
        }
    }

    /// Stride.
    pub fn stride(&self) -> usize {
        match self.kind {
            LayerKind::Linear => 1,
            LayerKind::Conv3x3 { stride } => stride,
            LayerKind::ConvTranspose4x4 => 2,
        }
    }

    /// Padding.
    pub fn pad(&self) -> usize {
        if self.kind == LayerKind::Linear {
            0
        } else {
            1
        }
    }

    /// Whether the forward map is a transposed convolution.
    pub fn transposed(&self) -> bool {
        self.kind == LayerKind::ConvTranspose4x4
    }

    /// Output rows.
    pub fn out_height(&self) -> usize {
        match self.kind {
            LayerKind::Linear => 1,
            LayerKind::Conv3x3 { stride } => (self.height - 1) / stride + 1,
            LayerKind::ConvTranspose4x4 => 2 * self.height,
        }
    }

    /// Output columns.
    pub fn out_width(&self) -> usize {
        match self.kind {
            LayerKind::Linear => 1,
            LayerKind::Conv3x3 { stride } => (self.width - 1) / stride + 1,
            LayerKind::ConvTranspose4x4 => 2 * self.width,
        }
    }

    /// Input elements.
    pub fn input_len(&self) -> usize {
        self.in_channels * self.height * self.width
    }

    /// Output elements.
    pub fn output_len(&self) -> usize {
        self.out_channels * self.out_height() * self.out_width()
    }

    /// Elements of `v`.
    pub fn weight_len(&self) -> usize {
        self.in_channels * self.out_channels * self.ksize() * self.ksize()
    }

    /// `(stride of the output channel, stride of the input channel)` in `v`; the tap is the
    /// innermost index (`ky·k + kx`).
    pub fn weight_strides(&self) -> (usize, usize) {
        let kk = self.ksize() * self.ksize();
        if self.transposed() {
            (kk, self.out_channels * kk)
        } else {
            (self.in_channels * kk, kk)
        }
    }

    /// Index of `v[o, i, tap]` in the layer's own layout.
    pub fn weight_index(&self, o: usize, i: usize, tap: usize) -> usize {
        let (so, si) = self.weight_strides();
        o * so + i * si + tap
    }

    /// Whether the bias is untied (`[Cout][OH][OW]`).
    pub fn untied_bias(&self) -> bool {
        self.transposed()
    }

    /// Elements of the bias.
    pub fn bias_len(&self) -> usize {
        if self.untied_bias() {
            self.output_len()
        } else {
            self.out_channels
        }
    }

    /// Offset of `g` within the layer's parameters.
    pub fn gain_offset(&self) -> usize {
        self.weight_len()
    }

    /// Offset of the bias within the layer's parameters.
    pub fn bias_offset(&self) -> usize {
        self.weight_len() + self.out_channels
    }

    /// Parameters `[v | g | b]`.
    pub fn param_len(&self) -> usize {
        self.weight_len() + self.out_channels + self.bias_len()
    }

    /// Floats of weight-norm state: `‖v‖²`, `Σ g·d_g`, per-channel scale, norm partials, and
    /// for convs the forward pass's packed weights (at a multiple of 4 floats from the buffer's
    /// start, whatever the state's offset; sized for any device's tiles).
    pub fn state_len(&self) -> usize {
        let norm = 2 + self.out_channels + NORM_PARTS;
        if self.kind == LayerKind::Linear {
            return norm;
        }
        norm + 3 + gemm::packed_len_bound(&layer::forward_gather(self))
    }

    /// Multiply–adds of the forward pass (`Cout·OH·OW·Cin·taps`, taps = `k²` for conv and
    /// linear, `k²/4` for the stride-2 transposed conv, whose outputs each see one phase).
    pub fn forward_macs(&self) -> usize {
        let kk = self.ksize() * self.ksize();
        let taps = if self.transposed() { kk / 4 } else { kk };
        self.output_len() * self.in_channels * taps
    }
}
