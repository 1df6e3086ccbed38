// The push-constant block every decoder-layer kernel shares (mirrored by NnParams in
// engine/src/kernels/nn/mod.rs). Offsets are element offsets into the bound buffers, so one flat
// parameter buffer, one flat gradient buffer and shared activation buffers (channel concat by
// offset) are bound whole and no sub-range alignment applies.
#ifndef TEXAVATARS_NN_PARAMS_GLSL
#define TEXAVATARS_NN_PARAMS_GLSL

layout(push_constant) uniform NnParams {
    uint in_offset;
    uint act_offset;
    uint x_offset;
    uint out_offset;
    uint weight_offset;
    uint gain_offset;
    uint bias_offset;
    uint state_offset;
    uint in_channels;
    uint in_height;
    uint in_width;
    uint out_channels;
    uint out_height;
    uint out_width;
    uint ksize;
    uint stride;
    uint pad;
    uint transposed;
    uint weight_stride_out;
    uint weight_stride_in;
    uint count;
    uint chunks;
    uint flags;
    float slope;
} pc;

// Flag bits: generated from glsl/flags.toml.
#include "flags_nn.glsl"

// WnState layout per layer at state_offset: [0] ‖v‖², [1] S = sum_o g[o] d_g[o] (backward),
// [2, 2 + C_out) scale g[o]/‖v‖, then up to NORM_PARTS partial sums of squares.
const uint STATE_NORM2 = 0u;
const uint STATE_GRAD_DOT = 1u;
const uint STATE_SCALE = 2u;

float leaky_derivative(float y) {
    return y > 0.0 ? 1.0 : pc.slope;
}

int floor_div(int a, int b) {
    return a >= 0 ? a / b : -((-a + b - 1) / b);
}

#endif
