// The push-constant block of every perceptual kernel (mirrored by PercParams in
// engine/src/kernels/perceptual/mod.rs). Offsets are element offsets into buffers bound whole.
#ifndef TEXAVATARS_PERCEPTUAL_PARAMS_GLSL
#define TEXAVATARS_PERCEPTUAL_PARAMS_GLSL

layout(push_constant) uniform PercParams {
    uint in_offset;
    uint aux_offset;
    uint out_offset;
    uint grad_offset;
    uint lin_offset;
    uint channels;
    uint in_height;
    uint in_width;
    uint out_height;
    uint out_width;
    uint count;
    uint stride;
    uint radius;
    uint flags;
    float sigma;
    float scale;
    float grad_scale;
    float mul0;
    float mul1;
    float mul2;
    float add0;
    float add1;
    float add2;
} pc;

// Flag bits: generated from glsl/flags.toml.
#include "flags_perceptual.glsl"

float channel_mul(uint c) {
    return c == 0u ? pc.mul0 : (c == 1u ? pc.mul1 : pc.mul2);
}

float channel_add(uint c) {
    return c == 0u ? pc.add0 : (c == 1u ? pc.add1 : pc.add2);
}

#endif
