//! GPU kernels of the weight-normalized layers ([`super::LayerShape`]), recorded into a
//! caller's [`Recorder`].
//!
//! - Forward ([`WnLayers::record_forward`], 3 dispatches for linear, 4 for convs): `‖v‖²` by
//!   ≤ 256 partial sums and a final pass that also writes `scale[o] = g[o]/‖v‖` into the layer's
//!   weight-norm *state* ([`super::LayerShape::state_len`] floats the caller keeps until the
//!   backward pass); then the layer itself — a matrix–vector product for linear (32 rows per
//!   workgroup, 8 invocations per row); for both convolutions the weights `scale·v` packed into
//!   the state and the implicit-GEMM product ([`super::gemm`]) with bias and LeakyReLU.
//! - Backward ([`WnLayers::record_backward`], 7 dispatches, 5 without `d_x`): the LeakyReLU
//!   derivative is read from `y` inside each pass (no `dpre` buffer). The bias gradient; the ordinary weight gradient `G` as partial sums over chunks of phase rows
//!   into caller scratch ([`WnLayers::scratch_requirements`]; the GEMM weight-gradient kernel for
//!   convs) — no atomics, so every gradient is deterministic; `d_g[o] = Σ G·v/‖v‖` (chunks
//!   summed there, in order); `d_v = scale[o]·G − v·S/‖v‖²` with `S = Σ_o g[o]·d_g[o]` (one small
//!   pass); `d_x` by the GEMM product of the adjoint map with the weights packed into scratch
//!   (scaled per input channel) — for linear, partial sums over chunks of ≤ 512 outputs then a
//!   reduce — written or (fan-out) accumulated.
//! - Gradients of `v`, `g`, `b` are *written* (each parameter is used once per pass) at the
//!   layer's offsets of the gradient buffer, in the parameters' layout.
//! - All offsets are element offsets into buffers bound whole, so layers, channel slices
//!   (concat) and parameter runs need no descriptor alignment.
//! - `‖v‖ = 0` gives non-finite outputs, as in PyTorch.

use crate::buffer::Buffer;
use crate::kernel::Kernel;
use crate::kernels::{as_u32, groups_for, kernels};
use crate::recorder::{bind, Recorder};
use crate::{Context, Result};

use super::gemm::{self, Bias, Epilogue, GatherMap, GatherShape, Gemm, PackedAt, Scale};
use super::{
    Activation, LayerKind, LayerShape, NnParams, NN_FLAG_ACCUMULATE, NN_FLAG_ACTIVATE, NN_FLAG_BIAS_TIED,
    NN_FLAG_BIAS_UNTIED, NN_FLAG_INPUT_GRAD, NN_FLAG_SCALE_IN, NN_FLAG_THREAD_PER_CHANNEL, NORM_PARTS,
};

pub use crate::kernels::generated::{
    NN_BIAS_GRAD, NN_LINEAR_BACKWARD_INPUT, NN_LINEAR_BACKWARD_REDUCE, NN_LINEAR_FORWARD, NN_LINEAR_WGRAD,
    NN_WN_GRAD_DOT, NN_WN_GRAD_GAIN, NN_WN_GRAD_WEIGHT, NN_WN_NORM_FINAL, NN_WN_NORM_PARTIAL,
};

const WORKGROUP: usize = 256;
/// Per-channel reductions shorter than this run one invocation per channel.
const THREAD_PER_CHANNEL_BELOW: usize = 512;
/// Output rows per workgroup of the linear forward pass.
const LINEAR_ROWS_PER_GROUP: usize = 32;
/// Inputs per workgroup of the linear input adjoint.
const LINEAR_INPUTS_PER_GROUP: usize = 64;

/// A tensor inside a buffer: the buffer and the element offset where it starts.
#[derive(Debug, Clone, Copy)]
pub struct At<'a> {
    /// The buffer (bound whole).
    pub buffer: &'a Buffer<f32>,
    /// Element offset.
    pub offset: usize,
}

/// `buffer` from element `offset`.
pub fn at(buffer: &Buffer<f32>, offset: usize) -> At<'_> {
    At { buffer, offset }
}

impl At<'_> {
    pub(crate) fn check(&self, len: usize, what: &str) -> u32 {
        assert!(
            self.offset.checked_add(len).is_some_and(|end| end <= self.buffer.len()),
            "{what}: {len} floats at {} overflow \"{}\" (len {})",
            self.offset,
            self.buffer.name(),
            self.buffer.len()
        );
        as_u32(self.offset + len, what);
        self.offset as u32
    }
}

/// Buffers of a forward pass.
#[derive(Debug, Clone, Copy)]
pub struct Forward<'a> {
    /// Input `[Cin][H][W]`.
    pub x: At<'a>,
    /// Output `[Cout][OH][OW]`.
    pub y: At<'a>,
    /// The layer's `[v | g | b]`.
    pub params: At<'a>,
    /// The layer's weight-norm state (written here, read by the backward pass).
    pub state: At<'a>,
}

/// Buffers of a backward pass (`x`, `y`, `params`, `state` as in the forward pass).
#[derive(Debug, Clone, Copy)]
pub struct Backward<'a> {
    /// Forward input.
    pub x: At<'a>,
    /// Forward output (the LeakyReLU derivative is read from its sign).
    pub y: At<'a>,
    /// Upstream gradient, the layout of `y`.
    pub d_y: At<'a>,
    /// Input gradient, the layout of `x`; `None` skips it.
    pub d_x: Option<At<'a>>,
    /// Add into `d_x` instead of overwriting it.
    pub accumulate_d_x: bool,
    /// The layer's `[v | g | b]`.
    pub params: At<'a>,
    /// The layer's run of the gradient buffer, layout of `params`.
    pub grads: At<'a>,
    /// The state the forward pass wrote.
    pub state: At<'a>,
    /// At least [`WnLayers::scratch_requirements`] floats.
    pub scratch: &'a Buffer<f32>,
}

/// Chunks the weight gradient is split into (partials per chunk; [`gemm::wgrad_chunks`]).
pub fn wgrad_chunks(shape: &LayerShape) -> usize {
    if shape.kind == LayerKind::Linear {
        return 1;
    }
    gemm::wgrad_chunks(&forward_gather(shape), shape.weight_len()).0
}

/// The forward pass of a conv layer in gather form.
pub fn forward_gather(shape: &LayerShape) -> GatherShape {
    let (so, si) = shape.weight_strides();
    GatherShape {
        map: GatherMap { ksize: shape.ksize(), stride: shape.stride(), transposed: shape.transposed() },
        in_channels: shape.in_channels,
        in_height: shape.height,
        in_width: shape.width,
        out_channels: shape.out_channels,
        out_height: shape.out_height(),
        out_width: shape.out_width(),
        pad: shape.pad(),
        weight_stride_out: so,
        weight_stride_in: si,
    }
}

/// The input adjoint of a conv layer in gather form: the two sides swap (input the layer's
/// output grid, output its input grid) and the map's kind flips (the adjoint of a correlation
/// is a transposed convolution and back).
pub fn adjoint_gather(shape: &LayerShape) -> GatherShape {
    let f = forward_gather(shape);
    GatherShape {
        map: GatherMap { transposed: !f.map.transposed, ..f.map },
        in_channels: f.out_channels,
        in_height: f.out_height,
        in_width: f.out_width,
        out_channels: f.in_channels,
        out_height: f.in_height,
        out_width: f.in_width,
        pad: f.pad,
        weight_stride_out: f.weight_stride_in,
        weight_stride_in: f.weight_stride_out,
    }
}

/// Where a layer's forward packed weights start in its state (a multiple of 4 floats).
pub(crate) fn packed_in_state(shape: &LayerShape, state_offset: usize) -> usize {
    (state_offset + 2 + shape.out_channels + NORM_PARTS).next_multiple_of(4)
}

/// Output chunks of the linear input adjoint (partial sums per chunk, then a reduce pass).
pub fn linear_input_chunks(shape: &LayerShape) -> usize {
    shape.out_channels.div_ceil(512).clamp(1, 256)
}

/// Workgroups of the `‖v‖²` partial pass: one per 256·16 elements, at most [`NORM_PARTS`].
fn norm_parts(shape: &LayerShape) -> usize {
    shape.weight_len().div_ceil(WORKGROUP * 16).clamp(1, NORM_PARTS)
}

/// The layer kernels.
#[derive(Debug, Clone)]
pub struct WnLayers {
    pub(super) gemm: Gemm,
    linear_forward: Kernel<NnParams>,
    linear_backward: Kernel<NnParams>,
    linear_reduce: Kernel<NnParams>,
    linear_wgrad: Kernel<NnParams>,
    norm_partial: Kernel<NnParams>,
    norm_final: Kernel<NnParams>,
    grad_gain: Kernel<NnParams>,
    grad_dot: Kernel<NnParams>,
    grad_weight: Kernel<NnParams>,
    bias_grad: Kernel<NnParams>,
}

pub(super) fn base_params(shape: &LayerShape, act: Activation) -> NnParams {
    let (so, si) = shape.weight_strides();
    NnParams {
        in_channels: as_u32(shape.in_channels, "in channels"),
        in_height: as_u32(shape.height, "height"),
        in_width: as_u32(shape.width, "width"),
        out_channels: as_u32(shape.out_channels, "out channels"),
        out_height: as_u32(shape.out_height(), "out height"),
        out_width: as_u32(shape.out_width(), "out width"),
        ksize: shape.ksize() as u32,
        stride: shape.stride() as u32,
        pad: shape.pad() as u32,
        transposed: u32::from(shape.transposed()),
        weight_stride_out: as_u32(so, "weight stride"),
        weight_stride_in: as_u32(si, "weight stride"),
        count: as_u32(shape.weight_len(), "weights"),
        chunks: 1,
        slope: act.slope(),
        ..NnParams::default()
    }
}

impl WnLayers {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_gemm(ctx, Gemm::new(ctx)?)
    }

    /// [`WnLayers::new`] with convolution tiles chosen for `limits` ([`Gemm::with_limits`]).
    pub fn with_limits(ctx: &Context, limits: gemm::DeviceLimits) -> Result<Self> {
        Self::with_gemm(ctx, Gemm::with_limits(ctx, limits)?)
    }

    fn with_gemm(ctx: &Context, gemm: Gemm) -> Result<Self> {
        let linear = [&NN_LINEAR_FORWARD, &NN_LINEAR_BACKWARD_INPUT, &NN_LINEAR_BACKWARD_REDUCE, &NN_LINEAR_WGRAD];
        let [linear_forward, linear_backward, linear_reduce, linear_wgrad] = kernels(ctx, linear)?;
        let norm = [&NN_WN_NORM_PARTIAL, &NN_WN_NORM_FINAL, &NN_WN_GRAD_GAIN, &NN_WN_GRAD_DOT, &NN_WN_GRAD_WEIGHT];
        let [norm_partial, norm_final, grad_gain, grad_dot, grad_weight] = kernels(ctx, norm)?;
        Ok(Self {
            gemm,
            linear_forward,
            linear_backward,
            linear_reduce,
            linear_wgrad,
            norm_partial,
            norm_final,
            grad_gain,
            grad_dot,
            grad_weight,
            bias_grad: Kernel::new(ctx, &NN_BIAS_GRAD)?,
        })
    }

    /// Scratch floats [`WnLayers::record_backward`] needs for `shape` (on any device): the
    /// weight-gradient partials, then for convs the adjoint's packed weights
    /// ([`packed_adjoint_offset`]) and the weight gradient's padded pre-activation gradient
    /// ([`gemm::dpre_len`]); for linear, the partials reused afterwards by the input
    /// adjoint's partials.
    pub fn scratch_requirements(shape: &LayerShape) -> usize {
        let partials = wgrad_chunks(shape) * shape.weight_len();
        if shape.kind == LayerKind::Linear {
            return partials.max(linear_input_chunks(shape) * shape.in_channels);
        }
        dpre_offset(shape) + gemm::dpre_len(&forward_gather(shape))
    }

    /// Creates the GEMM pipelines the layers of `shapes` use, so that creation errors surface
    /// here rather than when first recorded (where they panic).
    pub fn prepare(&self, shapes: &[LayerShape]) -> Result<()> {
        let convs: Vec<_> = shapes.iter().filter(|s| s.kind != LayerKind::Linear).collect();
        let forward: Vec<GatherShape> = convs.iter().map(|s| forward_gather(s)).collect();
        let adjoint: Vec<GatherShape> = convs.iter().map(|s| adjoint_gather(s)).collect();
        self.gemm.prepare(&forward, false)?;
        self.gemm.prepare(&adjoint, true)
    }

    /// Packs `shape`'s weights `v` from `params` for the GEMM of `g`, scaled by the weight-norm
    /// state's `g/‖v‖`: [`Scale::Out`] per output row for the forward, [`Scale::In`] per input
    /// channel for the adjoint.
    #[allow(clippy::too_many_arguments)]
    fn record_weight_pack<'s>(
        &self,
        rec: &mut Recorder,
        g: &GatherShape,
        shape: &LayerShape,
        params: At<'_>,
        state: At<'s>,
        scale: fn(&'s Buffer<f32>, usize) -> Scale<'s>,
        packed: PackedAt<'_>,
    ) {
        let weights = (params.buffer, params.offset);
        self.gemm.record_pack(rec, g, weights, shape.weight_len(), scale(state.buffer, state.offset), packed);
    }

    /// Records the forward pass `y = act(conv_or_linear(x; g·v/‖v‖) + b)`.
    pub fn record_forward(&self, rec: &mut Recorder, shape: &LayerShape, act: Activation, io: &Forward<'_>) {
        let shape = shape.checked();
        let mut p = base_params(&shape, act);
        p.in_offset = io.x.check(shape.input_len(), "x");
        p.out_offset = io.y.check(shape.output_len(), "y");
        let params = io.params.check(shape.param_len(), "params");
        p.weight_offset = params;
        p.gain_offset = params + shape.gain_offset() as u32;
        p.bias_offset = params + shape.bias_offset() as u32;
        p.state_offset = io.state.check(shape.state_len(), "weight-norm state");
        p.flags = NN_FLAG_ACTIVATE | if shape.untied_bias() { NN_FLAG_BIAS_UNTIED } else { NN_FLAG_BIAS_TIED };
        let (params_buf, state) = (io.params.buffer, io.state.buffer);
        let mut norm = p;
        norm.chunks = norm_parts(&shape) as u32;
        rec.dispatch(&self.norm_partial, &[bind("Params", params_buf), bind("WnState", state)], &norm, norm.chunks);
        rec.dispatch(&self.norm_final, &[bind("Params", params_buf), bind("WnState", state)], &norm, 1);
        if shape.kind == LayerKind::Linear {
            let binds =
                [bind("In", io.x.buffer), bind("Params", params_buf), bind("WnState", state), bind("Out", io.y.buffer)];
            rec.dispatch(&self.linear_forward, &binds, &p, groups_for(shape.out_channels, LINEAR_ROWS_PER_GROUP));
        } else {
            let g = forward_gather(&shape);
            let packed = PackedAt { buffer: state, offset: packed_in_state(&shape, io.state.offset) };
            self.record_weight_pack(rec, &g, &shape, io.params, io.state, Scale::Out, packed);
            let bias = if shape.untied_bias() {
                Bias::Untied(params_buf, p.bias_offset as usize)
            } else {
                Bias::Tied(params_buf, p.bias_offset as usize)
            };
            self.gemm.record_conv(
                rec,
                &g,
                (io.x.buffer, io.x.offset),
                None,
                packed,
                (io.y.buffer, io.y.offset),
                Epilogue { bias, activation: Some(act.slope()), accumulate: false },
            );
        }
    }

    /// Records the backward pass: gradients of `v`, `g`, `b` into `io.grads`, and `d_x`.
    pub fn record_backward(&self, rec: &mut Recorder, shape: &LayerShape, act: Activation, io: &Backward<'_>) {
        let shape = shape.checked();
        let mut p = base_params(&shape, act);
        p.x_offset = io.x.check(shape.input_len(), "x");
        p.act_offset = io.y.check(shape.output_len(), "y");
        p.in_offset = io.d_y.check(shape.output_len(), "d_y");
        let params = io.params.check(shape.param_len(), "params");
        let grads = io.grads.check(shape.param_len(), "grads");
        assert_eq!(params, grads, "params and grads must sit at the same offset (one layout for both)");
        p.weight_offset = params;
        p.gain_offset = params + shape.gain_offset() as u32;
        p.bias_offset = params + shape.bias_offset() as u32;
        p.state_offset = io.state.check(shape.state_len(), "weight-norm state");
        let need = Self::scratch_requirements(&shape);
        assert!(
            io.scratch.len() >= need,
            "scratch \"{}\" holds {} floats; {shape:?} needs {need}",
            io.scratch.name(),
            io.scratch.len()
        );
        let chunks = wgrad_chunks(&shape);
        p.chunks = chunks as u32;
        let (params_buf, grads_buf, state, scratch) = (io.params.buffer, io.grads.buffer, io.state.buffer, io.scratch);

        // Per-channel reductions of fewer than THREAD_PER_CHANNEL_BELOW elements run one
        // invocation per channel: a 256-wide workgroup per channel would idle (Exp2Code has
        // 16,384 channels of 243 weights and one pixel).
        let per_channel = |work: usize| work < THREAD_PER_CHANNEL_BELOW;
        let channel_groups = |work: usize| {
            if per_channel(work) {
                groups_for(shape.out_channels, WORKGROUP)
            } else {
                as_u32(shape.out_channels, "out channels")
            }
        };
        let channel_flag = |work: usize| if per_channel(work) { NN_FLAG_THREAD_PER_CHANNEL } else { 0 };
        let plane = shape.out_height() * shape.out_width();
        let mut bias = p;
        bias.flags = if shape.untied_bias() { NN_FLAG_BIAS_UNTIED } else { NN_FLAG_BIAS_TIED | channel_flag(plane) };
        bias.count = as_u32(shape.bias_len(), "bias");
        let bias_groups =
            if shape.untied_bias() { groups_for(shape.bias_len(), WORKGROUP) } else { channel_groups(plane) };
        rec.dispatch(
            &self.bias_grad,
            &[bind("In", io.d_y.buffer), bind("InAct", io.y.buffer), bind("Grads", grads_buf)],
            &bias,
            bias_groups,
        );

        let wgrad_binds =
            [bind("In", io.d_y.buffer), bind("InAct", io.y.buffer), bind("X", io.x.buffer), bind("Partials", scratch)];
        if shape.kind == LayerKind::Linear {
            rec.dispatch_grid(&self.linear_wgrad, &wgrad_binds, &p, pair_grid(&shape));
        } else {
            self.gemm.record_wgrad(
                rec,
                &forward_gather(&shape),
                shape.weight_len(),
                (io.x.buffer, io.x.offset),
                (io.y.buffer, io.y.offset),
                (io.d_y.buffer, io.d_y.offset),
                act.slope(),
                scratch,
                PackedAt { buffer: scratch, offset: dpre_offset(&shape) },
            );
        }
        let wn_binds =
            [bind("Params", params_buf), bind("WnState", state), bind("Partials", scratch), bind("Grads", grads_buf)];
        let weights_per_channel = shape.weight_len() / shape.out_channels;
        let mut gain = p;
        gain.flags = channel_flag(weights_per_channel);
        rec.dispatch(&self.grad_gain, &wn_binds, &gain, channel_groups(weights_per_channel));
        rec.dispatch(
            &self.grad_dot,
            &[bind("Params", params_buf), bind("WnState", state), bind("Grads", grads_buf)],
            &p,
            1,
        );
        rec.dispatch_grid(&self.grad_weight, &wn_binds, &p, pair_grid(&shape));

        let Some(d_x) = io.d_x else { return };
        let mut q = p;
        q.out_offset = d_x.check(shape.input_len(), "d_x");
        q.flags = NN_FLAG_INPUT_GRAD | NN_FLAG_SCALE_IN | if io.accumulate_d_x { NN_FLAG_ACCUMULATE } else { 0 };
        if shape.kind == LayerKind::Linear {
            // Partials per output chunk reuse the scratch: the weight-gradient passes that read
            // it are ordered before by the recorder's barrier.
            let chunks = linear_input_chunks(&shape);
            q.chunks = chunks as u32;
            let binds = [
                bind("In", io.d_y.buffer),
                bind("InAct", io.y.buffer),
                bind("Params", params_buf),
                bind("WnState", state),
                bind("Partials", scratch),
            ];
            rec.dispatch_grid(
                &self.linear_backward,
                &binds,
                &q,
                [as_u32(shape.in_channels.div_ceil(LINEAR_INPUTS_PER_GROUP), "linear input blocks"), chunks as u32, 1],
            );
            rec.dispatch(
                &self.linear_reduce,
                &[bind("Partials", scratch), bind("Out", d_x.buffer)],
                &q,
                groups_for(shape.in_channels, WORKGROUP),
            );
            return;
        }
        let g = adjoint_gather(&shape);
        let packed = PackedAt { buffer: scratch, offset: packed_adjoint_offset(&shape) };
        self.record_weight_pack(rec, &g, &shape, io.params, io.state, Scale::In, packed);
        self.gemm.record_conv(
            rec,
            &g,
            (io.d_y.buffer, io.d_y.offset),
            Some(((io.y.buffer, io.y.offset), act.slope())),
            packed,
            (d_x.buffer, d_x.offset),
            Epilogue { bias: Bias::None, activation: None, accumulate: io.accumulate_d_x },
        );
    }
}

/// The grid of the passes with one invocation per `(output, input)` channel pair (64 inputs ×
/// 4 outputs per workgroup, outputs strided past 256 workgroup rows).
fn pair_grid(shape: &LayerShape) -> [u32; 3] {
    [
        as_u32(shape.in_channels.div_ceil(64), "input channel blocks"),
        as_u32(shape.out_channels.div_ceil(4).min(256), "output rows"),
        1,
    ]
}

/// Where the adjoint's packed weights start in the backward scratch: after the weight-gradient
/// partials (which the gain and direction passes have consumed by then), at a multiple of 4.
pub fn packed_adjoint_offset(shape: &LayerShape) -> usize {
    (wgrad_chunks(shape) * shape.weight_len()).next_multiple_of(4)
}

/// Where in a conv layer's backward scratch the weight gradient's padded pre-activation gradient
/// lives (after the adjoint's packed weights).
fn dpre_offset(shape: &LayerShape) -> usize {
    packed_adjoint_offset(shape) + gemm::packed_len_bound(&adjoint_gather(shape))
}
