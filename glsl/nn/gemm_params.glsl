// The push-constant block of the implicit-GEMM convolution kernels (gemm_pack.comp,
// gemm_conv.comp, gemm_wgrad.comp), mirrored by GemmParams in engine/src/kernels/nn/gemm/mod.rs.
// Offsets are element offsets into buffers bound whole (packed_offset counts vec4s).
#ifndef TEXAVATARS_GEMM_PARAMS_GLSL
#define TEXAVATARS_GEMM_PARAMS_GLSL

layout(push_constant) uniform GemmParams {
    uint in_offset;
    uint act_offset;
    uint x_offset;
    uint out_offset;
    uint packed_offset;
    uint weight_offset;
    uint bias_offset;
    uint scale_offset;
    uint in_channels;
    uint in_height;
    uint in_width;
    uint out_channels;
    uint out_height;
    uint out_width;
    uint pad;
    int origin;
    uint ksize;
    uint weight_stride_out;
    uint weight_stride_in;
    uint n_blocks;
    uint count;
    uint chunks;
    uint flags;
    float slope;
} pc;

// Flag bits: generated from glsl/flags.toml.
#include "flags_gemm.glsl"
// Packing: the tap walk (bits 8..9): correlation, flipped correlation, stride-2 phases.
const uint PACK_MODE_SHIFT = 8u;
const uint PACK_CORR = 0u;
const uint PACK_FLIP = 1u;
const uint PACK_PHASE = 2u;

// WnState: per-channel scales g[o]/||v|| start here (see nn_params.glsl).
const uint GEMM_STATE_SCALE = 2u;

float act_derivative(float y) {
    return y > 0.0 ? 1.0 : pc.slope;
}

#endif
