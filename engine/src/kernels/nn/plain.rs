//! Convolutions with *plain* weights (`w`, not `g·v/‖v‖`) through the implicit-GEMM kernels of
//! the weight-normalized layers ([`super::gemm`]): VGG16 of the perceptual metrics.
//!
//! - Parameters: one run `[w | b]` at an element offset, `w [Cout][Cin][3][3]` (the conv layout
//!   of [`super::LayerShape::weight_index`]), tied bias `b [Cout]` ([`plain_param_len`]).
//! - The weights are frozen, so they are packed once ([`WnLayers::record_plain_pack`]) into a
//!   caller's buffer: the forward product's layout, then the input adjoint's (taps flipped),
//!   [`WnLayers::plain_packed_len`] floats at a multiple of 4. No scale is folded in (plain).
//! - Only the input adjoint is offered (the metrics' weights are frozen): `d_x` of `d_y`, with the
//!   activation's derivative read from `y`, written or added.
//! - 3×3 convs at stride 1 or 2 (`LayerKind::Conv3x3`); the shape checks are the layers'.

use crate::recorder::Recorder;

use super::gemm::{packed_len, Bias, Epilogue, PackedAt, Scale};
use super::layer::{adjoint_gather, forward_gather, At, WnLayers};
use super::{Activation, LayerKind, LayerShape};

/// Floats of a plain conv's parameters `[w | b]`.
pub fn plain_param_len(shape: &LayerShape) -> usize {
    shape.weight_len() + shape.out_channels
}

fn check_plain(shape: &LayerShape) -> LayerShape {
    let shape = shape.checked();
    assert!(matches!(shape.kind, LayerKind::Conv3x3 { .. }), "plain layers are 3×3 convs, got {shape:?}");
    shape
}

fn check_packed(packed: &At<'_>) {
    assert!(packed.offset.is_multiple_of(4), "packed plain weights must start at a multiple of 4 floats");
}

/// One frozen conv as its forward and its adjoint see it: the shape, the activation after it,
/// and its weights as [`WnLayers::record_plain_pack`] packed them.
#[derive(Debug, Clone, Copy)]
pub struct PlainConv<'a> {
    /// A `LayerKind::Conv3x3` shape.
    pub shape: &'a LayerShape,
    /// The activation of the output.
    pub act: Activation,
    /// The packed weights, at a multiple of 4 floats.
    pub packed: At<'a>,
}

impl PlainConv<'_> {
    fn checked_shape(&self) -> LayerShape {
        let shape = check_plain(self.shape);
        check_packed(&self.packed);
        shape
    }
}

impl WnLayers {
    /// Floats of a plain layer's packed weights on this device (forward then adjoint; a multiple
    /// of 4).
    pub fn plain_packed_len(&self, shape: &LayerShape) -> usize {
        let shape = check_plain(shape);
        self.plain_adjoint_offset(&shape) + self.adjoint_packed_len(&shape).next_multiple_of(4)
    }

    fn plain_adjoint_offset(&self, shape: &LayerShape) -> usize {
        let g = forward_gather(shape);
        packed_len(&self.gemm.conv_tiles(&g), &g).next_multiple_of(4)
    }

    fn adjoint_packed_len(&self, shape: &LayerShape) -> usize {
        let g = adjoint_gather(shape);
        packed_len(&self.gemm.conv_tiles(&g), &g)
    }

    /// Records the packing of `params = [w | b]` into `packed` ([`WnLayers::plain_packed_len`]
    /// floats at a multiple of 4).
    pub fn record_plain_pack(&self, rec: &mut Recorder, shape: &LayerShape, params: At<'_>, packed: At<'_>) {
        let shape = check_plain(shape);
        check_packed(&packed);
        params.check(plain_param_len(&shape), "plain params");
        packed.check(self.plain_packed_len(&shape), "packed plain weights");
        let w = (params.buffer, params.offset);
        let forward = PackedAt { buffer: packed.buffer, offset: packed.offset };
        self.gemm.record_pack(rec, &forward_gather(&shape), w, shape.weight_len(), Scale::None, forward);
        let adjoint = PackedAt { buffer: packed.buffer, offset: packed.offset + self.plain_adjoint_offset(&shape) };
        self.gemm.record_pack(rec, &adjoint_gather(&shape), w, shape.weight_len(), Scale::None, adjoint);
    }

    /// Records `y = act(conv(x; w) + b)` with plain weights `params = [w | b]` (the bias is read
    /// from it) packed by [`WnLayers::record_plain_pack`] into `conv.packed`.
    pub fn record_plain_forward(&self, rec: &mut Recorder, conv: PlainConv<'_>, x: At<'_>, y: At<'_>, params: At<'_>) {
        let (shape, act, packed) = (conv.checked_shape(), conv.act, conv.packed);
        params.check(plain_param_len(&shape), "plain params");
        self.gemm.record_conv(
            rec,
            &forward_gather(&shape),
            (x.buffer, x.offset),
            None,
            PackedAt { buffer: packed.buffer, offset: packed.offset },
            (y.buffer, y.offset),
            Epilogue {
                bias: Bias::Tied(params.buffer, params.offset + shape.weight_len()),
                activation: Some(act.slope()),
                accumulate: false,
            },
        );
    }

    /// Records the input adjoint `d_x (+)= convᵀ(d_y · act'(y); w)` of a plain layer whose
    /// weights [`WnLayers::record_plain_pack`] packed into `conv.packed`.
    pub fn record_plain_backward_input(
        &self,
        rec: &mut Recorder,
        conv: PlainConv<'_>,
        y: At<'_>,
        d_y: At<'_>,
        d_x: At<'_>,
        accumulate: bool,
    ) {
        let (shape, act, packed) = (conv.checked_shape(), conv.act, conv.packed);
        self.gemm.record_conv(
            rec,
            &adjoint_gather(&shape),
            (d_y.buffer, d_y.offset),
            Some(((y.buffer, y.offset), act.slope())),
            PackedAt { buffer: packed.buffer, offset: packed.offset + self.plain_adjoint_offset(&shape) },
            (d_x.buffer, d_x.offset),
            Epilogue { bias: Bias::None, activation: None, accumulate },
        );
    }
}
