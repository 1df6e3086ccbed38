//! Convolutions with *plain* weights (`w`, not `g·v/‖v‖`) through the very kernels of the
//! weight-normalized layers ([`super::layer`]): VGG16 of the perceptual metrics.
//!
//! Why this works without a new kernel or flag: the gather convolution never reads `g` or
//! `‖v‖`; it multiplies every output (forward) or input (adjoint) channel by the per-channel
//! scale `scale[o] = g[o]/‖v‖` that the weight-norm pass writes into the layer's state. Here the
//! weight-norm passes are skipped and the state is a caller-kept [`unit_state`] whose scales are
//! all 1, so `y = act(conv(x; w) + b)` exactly (a multiply by 1.0 is exact). Bindings, push
//! constants and SPIR-V are the layers' own ([`super::NnParams`], `nn_conv_gather_*`): one source
//! of truth.
//!
//! - Parameters: one run `[w | b]` at an element offset, `w [Cout][Cin][3][3]` (the conv layout
//!   of [`super::LayerShape::weight_index`]), tied bias `b [Cout]` ([`plain_param_len`]).
//! - Only the input adjoint is offered (the metrics' weights are frozen): `d_x` of `d_y`, with the
//!   activation's derivative read from `y`, written or added.
//! - 3×3 convs at stride 1 or 2 (`LayerKind::Conv3x3`); the shape checks are the layers'.

use crate::buffer::Buffer;
use crate::recorder::{bind, Recorder};
use crate::{Context, MemoryKind, Result};

use super::layer::{base_params, conv_grid, swap_for_input_adjoint, variant, At, WnLayers, GATHER_VARIANTS};
use super::{
    Activation, LayerKind, LayerShape, FLAG_ACCUMULATE, FLAG_ACTIVATE, FLAG_BIAS_TIED, FLAG_INPUT_GRAD, FLAG_SCALE_IN,
};

/// Floats of a plain conv's parameters `[w | b]`.
pub fn plain_param_len(shape: &LayerShape) -> usize {
    shape.weight_len() + shape.out_channels
}

/// A state buffer for plain layers of up to `max_channels` channels: the weight-norm state
/// layout with every per-channel scale 1 (`[‖v‖², S, scale…]`, all ones). Read-only to the
/// kernels, so one buffer serves every plain layer.
pub fn unit_state(ctx: &Context, max_channels: usize) -> Result<Buffer<f32>> {
    Buffer::from_slice(ctx, &vec![1.0f32; 2 + max_channels], MemoryKind::DeviceLocal, "plain conv unit scales")
}

fn check_plain(shape: &LayerShape, state: &At<'_>) -> LayerShape {
    let shape = shape.checked();
    assert!(matches!(shape.kind, LayerKind::Conv3x3 { .. }), "plain layers are 3×3 convs, got {shape:?}");
    let channels = shape.in_channels.max(shape.out_channels);
    assert!(
        state.offset + 2 + channels <= state.buffer.len(),
        "unit state \"{}\" covers fewer than {channels} channels",
        state.buffer.name()
    );
    shape
}

impl WnLayers {
    /// Records `y = act(conv(x; w) + b)` with plain weights `params = [w | b]`; `state` is a
    /// [`unit_state`].
    #[allow(clippy::too_many_arguments)]
    pub fn record_plain_forward(
        &self,
        rec: &mut Recorder,
        shape: &LayerShape,
        act: Activation,
        x: At<'_>,
        y: At<'_>,
        params: At<'_>,
        state: At<'_>,
    ) {
        let shape = check_plain(shape, &state);
        let mut p = base_params(&shape, act);
        p.in_offset = x.check(shape.input_len(), "x");
        p.out_offset = y.check(shape.output_len(), "y");
        p.weight_offset = params.check(plain_param_len(&shape), "plain params");
        p.bias_offset = (params.offset + shape.weight_len()) as u32;
        p.state_offset = state.offset as u32;
        p.flags = FLAG_ACTIVATE | FLAG_BIAS_TIED;
        let binds = [
            bind("In", x.buffer),
            bind("InAct", x.buffer),
            bind("Params", params.buffer),
            bind("WnState", state.buffer),
            bind("Out", y.buffer),
        ];
        rec.dispatch_grid(
            &self.gather[variant(&GATHER_VARIANTS, &p)],
            &binds,
            &p,
            conv_grid(shape.out_channels, shape.out_height(), shape.out_width()),
        );
    }

    /// Records the input adjoint `d_x (+)= convᵀ(d_y · act'(y); w)` of a plain layer.
    #[allow(clippy::too_many_arguments)]
    pub fn record_plain_backward_input(
        &self,
        rec: &mut Recorder,
        shape: &LayerShape,
        act: Activation,
        y: At<'_>,
        d_y: At<'_>,
        d_x: At<'_>,
        accumulate: bool,
        params: At<'_>,
        state: At<'_>,
    ) {
        let shape = check_plain(shape, &state);
        let mut q = base_params(&shape, act);
        swap_for_input_adjoint(&mut q, &shape);
        q.in_offset = d_y.check(shape.output_len(), "d_y");
        q.act_offset = y.check(shape.output_len(), "y");
        q.out_offset = d_x.check(shape.input_len(), "d_x");
        q.weight_offset = params.check(plain_param_len(&shape), "plain params");
        q.state_offset = state.offset as u32;
        q.flags = FLAG_INPUT_GRAD | FLAG_SCALE_IN | if accumulate { FLAG_ACCUMULATE } else { 0 };
        let binds = [
            bind("In", d_y.buffer),
            bind("InAct", y.buffer),
            bind("Params", params.buffer),
            bind("WnState", state.buffer),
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
