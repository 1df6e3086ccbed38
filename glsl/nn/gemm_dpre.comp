#version 450
// The pre-activation gradient for gemm_wgrad.comp's GEMM_FETCH variants: Dpre[n][q_y][q_x] =
// d_y * act'(y) with rows padded to a multiple of 4 columns with zeros (count = out_channels *
// out_height * W4, W4 = out_width rounded up to 4), so that the weight-gradient kernel reads 4
// consecutive positions as one aligned texel. Elementwise, one invocation per padded element.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer In { float d_y[]; };
layout(binding = 1) readonly buffer InAct { float y_values[]; };
layout(binding = 2) writeonly buffer Dpre { float dpre[]; };

#include "gemm_params.glsl"

void main() {
    uint i = linear_invocation_id();
    if (i >= pc.count) {
        return;
    }
    uint w4 = (pc.out_width + 3u) / 4u * 4u;
    uint qx = i % w4;
    uint row = i / w4;
    float value = 0.0;
    if (qx < pc.out_width) {
        uint at = row * pc.out_width + qx;
        value = d_y[pc.in_offset + at] * act_derivative(y_values[pc.act_offset + at]);
    }
    dpre[pc.out_offset + i] = value;
}
