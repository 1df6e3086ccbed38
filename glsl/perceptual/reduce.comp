#version 450
// Sum of Partials[in_offset .. in_offset + count) into Out[out_offset] (written, or added with
// PERC_ACCUMULATE), by one workgroup: strided sums, then a tree — a fixed order, so the value is
// bit-reproducible (no float atomics). Grid: 1.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Partials { float partials[]; };
layout(binding = 1) buffer Out { float out_values[]; };

#include "perceptual_params.glsl"

shared float reduction[LOCAL_SIZE_X];

void main() {
    uint lid = gl_LocalInvocationID.x;
    float acc = 0.0;
    for (uint e = lid; e < pc.count; e += LOCAL_SIZE_X) {
        acc += partials[pc.in_offset + e];
    }
    reduction[lid] = acc;
    barrier();
    for (uint half_size = LOCAL_SIZE_X / 2u; half_size > 0u; half_size /= 2u) {
        if (lid < half_size) {
            reduction[lid] += reduction[lid + half_size];
        }
        barrier();
    }
    if (lid == 0u) {
        float total = reduction[0];
        if ((pc.flags & PERC_ACCUMULATE) != 0u) {
            out_values[pc.out_offset] += total;
        } else {
            out_values[pc.out_offset] = total;
        }
    }
}
