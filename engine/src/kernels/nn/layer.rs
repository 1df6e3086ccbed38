//! GPU kernels of the weight-normalized layers ([`super::LayerShape`]), recorded into a
//! caller's [`Recorder`].
//!
//! - Forward ([`WnLayers::record_forward`], 3 dispatches): `‖v‖²` by ≤ 256 partial sums and a
//!   final pass that also writes `scale[o] = g[o]/‖v‖` into the layer's weight-norm *state*
//!   ([`super::LayerShape::state_len`] floats the caller keeps until the backward pass); then
//!   the layer itself — a matrix–vector product for linear, a shared-memory tiled direct
//!   convolution (8×16 pixels × 8 output channels per workgroup, two pixels sharing their taps
//!   per invocation, input channels in blocks of 8) for both convolutions. Linear: 32 rows per workgroup, 8 invocations per row.
//! - Backward ([`WnLayers::record_backward`], 6 dispatches (7 for linear), 5 without `d_x`):
//!   the LeakyReLU derivative is read from `y` inside each pass (no `dpre` buffer). The bias gradient; the
//!   ordinary weight gradient `G` as partial sums over chunks of 8×8 output tiles into caller
//!   scratch ([`WnLayers::scratch_requirements`]) — no atomics, so every gradient is
//!   deterministic; `d_g[o] = Σ G·v/‖v‖` (chunks summed there); `d_v = scale[o]·G − v·S/‖v‖²`
//!   with `S = Σ_o g[o]·d_g[o]` (one small pass); `d_x` by the same tiled gather kernel run as
//!   the adjoint map — for linear, partial sums over chunks of ≤ 512 outputs then a reduce —
//!   written or (fan-out) accumulated.
//! - Gradients of `v`, `g`, `b` are *written* (each parameter is used once per pass) at the
//!   layer's offsets of the gradient buffer, in the parameters' layout.
//! - All offsets are element offsets into buffers bound whole, so layers, channel slices
//!   (concat) and parameter runs need no descriptor alignment.
//! - `‖v‖ = 0` gives non-finite outputs, as in PyTorch.

use crate::buffer::Buffer;
use crate::kernel::{binding as b, Access, BindingDecl, Kernel, KernelDecl};
use crate::kernels::{as_u32, groups_for};
use crate::recorder::{bind, Recorder};
use crate::{include_spirv, Context, Result};

use super::{
    Activation, LayerKind, LayerShape, NnParams, FLAG_ACCUMULATE, FLAG_ACTIVATE, FLAG_BIAS_TIED, FLAG_BIAS_UNTIED,
    FLAG_INPUT_GRAD, FLAG_SCALE_IN, FLAG_THREAD_PER_CHANNEL, NORM_PARTS,
};

const IN: BindingDecl = b("In", Access::Read);
const IN_ACT: BindingDecl = b("InAct", Access::Read);
const X: BindingDecl = b("X", Access::Read);
const PARAMS: BindingDecl = b("Params", Access::Read);
const STATE_R: BindingDecl = b("WnState", Access::Read);

const GATHER_BINDINGS: &[BindingDecl] = &[IN, IN_ACT, PARAMS, STATE_R, b("Out", Access::ReadWrite)];
const WGRAD_BINDINGS: &[BindingDecl] = &[IN, IN_ACT, X, b("Partials", Access::Write)];

/// `(kernel side, stride, transposed map)` of each compiled gather variant, in the order of
/// [`NN_CONV_GATHER`].
pub const GATHER_VARIANTS: [(usize, usize, bool); 6] =
    [(3, 1, false), (3, 2, false), (3, 1, true), (3, 2, true), (4, 2, false), (4, 2, true)];
/// Tiled gather convolution (forward of both convs, input adjoint of both), one variant per
/// map: 3×3 conv stride 1/2 and their adjoints, the transposed conv and its adjoint.
pub static NN_CONV_GATHER: [KernelDecl; 6] = [
    KernelDecl {
        name: "nn_conv_gather_k3_s1",
        spirv: include_spirv!("nn_conv_gather_k3_s1"),
        bindings: GATHER_BINDINGS,
    },
    KernelDecl {
        name: "nn_conv_gather_k3_s2",
        spirv: include_spirv!("nn_conv_gather_k3_s2"),
        bindings: GATHER_BINDINGS,
    },
    KernelDecl {
        name: "nn_conv_gather_k3_s1_t",
        spirv: include_spirv!("nn_conv_gather_k3_s1_t"),
        bindings: GATHER_BINDINGS,
    },
    KernelDecl {
        name: "nn_conv_gather_k3_s2_t",
        spirv: include_spirv!("nn_conv_gather_k3_s2_t"),
        bindings: GATHER_BINDINGS,
    },
    KernelDecl {
        name: "nn_conv_gather_k4_s2",
        spirv: include_spirv!("nn_conv_gather_k4_s2"),
        bindings: GATHER_BINDINGS,
    },
    KernelDecl {
        name: "nn_conv_gather_k4_s2_t",
        spirv: include_spirv!("nn_conv_gather_k4_s2_t"),
        bindings: GATHER_BINDINGS,
    },
];
/// `(kernel side, stride, transposed map)` of each weight-gradient variant (the forward maps).
pub const WGRAD_VARIANTS: [(usize, usize, bool); 3] = [(3, 1, false), (3, 2, false), (4, 2, true)];
/// Conv weight-gradient partial sums, one variant per forward map.
pub static NN_CONV_WGRAD: [KernelDecl; 3] = [
    KernelDecl { name: "nn_conv_wgrad_k3_s1", spirv: include_spirv!("nn_conv_wgrad_k3_s1"), bindings: WGRAD_BINDINGS },
    KernelDecl { name: "nn_conv_wgrad_k3_s2", spirv: include_spirv!("nn_conv_wgrad_k3_s2"), bindings: WGRAD_BINDINGS },
    KernelDecl {
        name: "nn_conv_wgrad_k4_s2_t",
        spirv: include_spirv!("nn_conv_wgrad_k4_s2_t"),
        bindings: WGRAD_BINDINGS,
    },
];

pub(super) fn variant(table: &[(usize, usize, bool)], p: &NnParams) -> usize {
    let key = (p.ksize as usize, p.stride as usize, p.transposed != 0);
    table
        .iter()
        .position(|&v| v == key)
        .unwrap_or_else(|| panic!("no conv variant for (k, stride, transposed) = {key:?}"))
}
/// Linear forward.
pub static NN_LINEAR_FORWARD: KernelDecl = KernelDecl {
    name: "nn_linear_forward",
    spirv: include_spirv!("nn_linear_forward"),
    bindings: &[IN, PARAMS, STATE_R, b("Out", Access::Write)],
};
/// Linear input adjoint.
pub static NN_LINEAR_BACKWARD_INPUT: KernelDecl = KernelDecl {
    name: "nn_linear_backward_input",
    spirv: include_spirv!("nn_linear_backward_input"),
    bindings: &[IN, IN_ACT, PARAMS, STATE_R, b("Partials", Access::Write)],
};
/// Linear input adjoint, sum over output chunks.
pub static NN_LINEAR_BACKWARD_REDUCE: KernelDecl = KernelDecl {
    name: "nn_linear_backward_reduce",
    spirv: include_spirv!("nn_linear_backward_reduce"),
    bindings: &[b("Partials", Access::Read), b("Out", Access::ReadWrite)],
};
/// Linear weight gradient (outer product).
pub static NN_LINEAR_WGRAD: KernelDecl = KernelDecl {
    name: "nn_linear_wgrad",
    spirv: include_spirv!("nn_linear_wgrad"),
    bindings: &[IN, IN_ACT, X, b("Partials", Access::Write)],
};
/// `‖v‖²` partial sums.
pub static NN_WN_NORM_PARTIAL: KernelDecl = KernelDecl {
    name: "nn_wn_norm_partial",
    spirv: include_spirv!("nn_wn_norm_partial"),
    bindings: &[PARAMS, b("WnState", Access::Write)],
};
/// `‖v‖²` and per-channel scale.
pub static NN_WN_NORM_FINAL: KernelDecl = KernelDecl {
    name: "nn_wn_norm_final",
    spirv: include_spirv!("nn_wn_norm_final"),
    bindings: &[PARAMS, b("WnState", Access::ReadWrite)],
};
/// Gain gradient (sums the weight-gradient chunks).
pub static NN_WN_GRAD_GAIN: KernelDecl = KernelDecl {
    name: "nn_wn_grad_gain",
    spirv: include_spirv!("nn_wn_grad_gain"),
    bindings: &[PARAMS, STATE_R, b("Partials", Access::ReadWrite), b("Grads", Access::Write)],
};
/// `S = Σ_o g[o]·d_g[o]`.
pub static NN_WN_GRAD_DOT: KernelDecl = KernelDecl {
    name: "nn_wn_grad_dot",
    spirv: include_spirv!("nn_wn_grad_dot"),
    bindings: &[PARAMS, b("WnState", Access::ReadWrite), b("Grads", Access::Read)],
};
/// Direction (`v`) gradient.
pub static NN_WN_GRAD_WEIGHT: KernelDecl = KernelDecl {
    name: "nn_wn_grad_weight",
    spirv: include_spirv!("nn_wn_grad_weight"),
    bindings: &[PARAMS, STATE_R, b("Partials", Access::Read), b("Grads", Access::Write)],
};
/// Bias gradient (tied or untied).
pub static NN_BIAS_GRAD: KernelDecl = KernelDecl {
    name: "nn_bias_grad",
    spirv: include_spirv!("nn_bias_grad"),
    bindings: &[IN, IN_ACT, b("Grads", Access::Write)],
};

/// Output pixels `(rows, columns)` of a gather-conv tile (two pixels per invocation).
pub const GATHER_TILE: (usize, usize) = (8, 16);
/// Output pixels per side of a weight-gradient tile.
pub const CONV_TILE: usize = 8;
/// Output (and input) channels per conv workgroup.
pub const CONV_CHANNEL_BLOCK: usize = 8;
/// Output channels per weight-gradient workgroup (two per invocation).
pub const WGRAD_OUT_BLOCK: usize = 16;
const WORKGROUP: usize = 256;
/// Per-channel reductions shorter than this run one invocation per channel.
const THREAD_PER_CHANNEL_BELOW: usize = 512;
/// Output rows per workgroup of the linear forward pass.
const LINEAR_ROWS_PER_GROUP: usize = 32;
/// Inputs per workgroup of the linear input adjoint.
const LINEAR_INPUTS_PER_GROUP: usize = 64;
/// Cap on the weight-gradient partials (floats) one layer may ask for.
const MAX_PARTIAL_FLOATS: usize = 1 << 22;
/// Output tiles each weight-gradient chunk covers at least.
const TILES_PER_CHUNK: usize = 4;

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

/// Chunks of output tiles the weight gradient is split into (partials per chunk).
pub fn wgrad_chunks(shape: &LayerShape) -> usize {
    if shape.kind == LayerKind::Linear {
        return 1;
    }
    let tiles = shape.out_height().div_ceil(CONV_TILE) * shape.out_width().div_ceil(CONV_TILE);
    tiles.div_ceil(TILES_PER_CHUNK).min((MAX_PARTIAL_FLOATS / shape.weight_len()).max(1)).min(65_535)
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
    pub(super) gather: Vec<Kernel<NnParams>>,
    wgrad: Vec<Kernel<NnParams>>,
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

/// Turns the push constants of a conv layer into those of its input adjoint through the gather
/// kernel: the roles of the two sides swap (input the layer's output grid, output its input
/// grid), and the forward map's kind flips (the adjoint of a correlation is a transposed
/// convolution and back). Offsets and flags are the caller's.
pub(super) fn swap_for_input_adjoint(q: &mut NnParams, shape: &LayerShape) {
    let (so, si) = shape.weight_strides();
    (q.in_channels, q.out_channels) = (q.out_channels, q.in_channels);
    (q.in_height, q.out_height) = (q.out_height, q.in_height);
    (q.in_width, q.out_width) = (q.out_width, q.in_width);
    q.transposed = u32::from(!shape.transposed());
    q.weight_stride_out = si as u32;
    q.weight_stride_in = so as u32;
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

pub(super) fn conv_grid(channels: usize, height: usize, width: usize) -> [u32; 3] {
    let tiles = height.div_ceil(GATHER_TILE.0) * width.div_ceil(GATHER_TILE.1);
    [as_u32(tiles, "conv tiles"), as_u32(channels.div_ceil(CONV_CHANNEL_BLOCK), "conv channel blocks"), 1]
}

impl WnLayers {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Self {
            gather: NN_CONV_GATHER.iter().map(|d| Kernel::new(ctx, d)).collect::<Result<_>>()?,
            wgrad: NN_CONV_WGRAD.iter().map(|d| Kernel::new(ctx, d)).collect::<Result<_>>()?,
            linear_forward: Kernel::new(ctx, &NN_LINEAR_FORWARD)?,
            linear_backward: Kernel::new(ctx, &NN_LINEAR_BACKWARD_INPUT)?,
            linear_reduce: Kernel::new(ctx, &NN_LINEAR_BACKWARD_REDUCE)?,
            linear_wgrad: Kernel::new(ctx, &NN_LINEAR_WGRAD)?,
            norm_partial: Kernel::new(ctx, &NN_WN_NORM_PARTIAL)?,
            norm_final: Kernel::new(ctx, &NN_WN_NORM_FINAL)?,
            grad_gain: Kernel::new(ctx, &NN_WN_GRAD_GAIN)?,
            grad_dot: Kernel::new(ctx, &NN_WN_GRAD_DOT)?,
            grad_weight: Kernel::new(ctx, &NN_WN_GRAD_WEIGHT)?,
            bias_grad: Kernel::new(ctx, &NN_BIAS_GRAD)?,
        })
    }

    /// Scratch floats [`WnLayers::record_backward`] needs for `shape`: the weight-gradient
    /// partials, reused afterwards by the linear input adjoint's partials.
    pub fn scratch_requirements(shape: &LayerShape) -> usize {
        let input = if shape.kind == LayerKind::Linear { linear_input_chunks(shape) * shape.in_channels } else { 0 };
        (wgrad_chunks(shape) * shape.weight_len()).max(input)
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
        p.flags = FLAG_ACTIVATE | if shape.untied_bias() { FLAG_BIAS_UNTIED } else { FLAG_BIAS_TIED };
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
            let binds = [
                bind("In", io.x.buffer),
                bind("InAct", io.x.buffer),
                bind("Params", params_buf),
                bind("WnState", state),
                bind("Out", io.y.buffer),
            ];
            rec.dispatch_grid(
                &self.gather[variant(&GATHER_VARIANTS, &p)],
                &binds,
                &p,
                conv_grid(shape.out_channels, shape.out_height(), shape.out_width()),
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
        let channel_flag = |work: usize| if per_channel(work) { FLAG_THREAD_PER_CHANNEL } else { 0 };
        let plane = shape.out_height() * shape.out_width();
        let mut bias = p;
        bias.flags = if shape.untied_bias() { FLAG_BIAS_UNTIED } else { FLAG_BIAS_TIED | channel_flag(plane) };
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
            rec.dispatch(&self.linear_wgrad, &wgrad_binds, &p, groups_for(shape.weight_len(), WORKGROUP));
        } else {
            let blocks = shape.out_channels.div_ceil(WGRAD_OUT_BLOCK) * shape.in_channels.div_ceil(CONV_CHANNEL_BLOCK);
            rec.dispatch_grid(
                &self.wgrad[variant(&WGRAD_VARIANTS, &p)],
                &wgrad_binds,
                &p,
                [as_u32(blocks, "weight-gradient blocks"), chunks as u32, 1],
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
        rec.dispatch(&self.grad_weight, &wn_binds, &p, groups_for(shape.weight_len(), WORKGROUP));

        let Some(d_x) = io.d_x else { return };
        let mut q = p;
        q.out_offset = d_x.check(shape.input_len(), "d_x");
        q.flags = FLAG_INPUT_GRAD | FLAG_SCALE_IN | if io.accumulate_d_x { FLAG_ACCUMULATE } else { 0 };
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
        swap_for_input_adjoint(&mut q, &shape);
        let binds = [
            bind("In", io.d_y.buffer),
            bind("InAct", io.y.buffer),
            bind("Params", params_buf),
            bind("WnState", state),
            bind("Out", d_x.buffer),
        ];
        rec.dispatch_grid(
            &self.gather[variant(&GATHER_VARIANTS, &q)],
            &binds,
            &q,
            conv_grid(shape.in_channels, shape.height, shape.width),
        );
    }
}
