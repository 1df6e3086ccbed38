#version 450
// Per-channel affine map of a 3-channel planar image [3][H*W] (count = 3*H*W elements):
//   forward:           out = (PERC_CLAMP ? clamp(x, 0, 1) : x) * mul[c] + add[c]
//   AFFINE_BACKWARD:   out (+)= d * mul[c] * (PERC_CLAMP ? [0 < x < 1] : 1)
// LPIPS' [0,1] -> [-1,1] and scaling layer, and the perceptual loss' clamp and ImageNet
// normalization, are both this map. `in_height * in_width` is the plane size.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer In { float in_values[]; };
#ifdef AFFINE_BACKWARD
layout(binding = 1) readonly buffer X { float x_values[]; };
layout(binding = 2) buffer Out { float out_values[]; };
#else
layout(binding = 1) writeonly buffer Out { float out_values[]; };
#endif

#include "perceptual_params.glsl"

void main() {
    uint e = linear_invocation_id();
    if (e >= pc.count) {
        return;
    }
    uint c = e / (pc.in_height * pc.in_width);
    float v = in_values[pc.in_offset + e];
#ifndef AFFINE_BACKWARD
    if ((pc.flags & PERC_CLAMP) != 0u) {
        v = clamp(v, 0.0, 1.0);
    }
    out_values[pc.out_offset + e] = v * channel_mul(c) + channel_add(c);
#else
    v *= channel_mul(c);
    if ((pc.flags & PERC_CLAMP) != 0u) {
        float x = x_values[pc.aux_offset + e];
        v = (x > 0.0 && x < 1.0) ? v : 0.0;
    }
    if ((pc.flags & PERC_ACCUMULATE) != 0u) {
        out_values[pc.out_offset + e] += v;
    } else {
        out_values[pc.out_offset + e] = v;
    }
#endif
}
