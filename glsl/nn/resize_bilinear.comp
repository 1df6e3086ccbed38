#version 450
// Bilinear resize, PyTorch F.interpolate(mode="bilinear", align_corners=False, no antialias),
// planar [C][H][W] -> [C][OH][OW]. Per axis: src = (dst + 0.5) * in/out - 0.5, clamped below
// at 0; i0 = floor(src), i1 = min(i0 + 1, in - 1), weights (1 - l, l), l = src - i0.
// RESIZE_BACKWARD: d_x by gather, one input element per invocation, summing the outputs whose
// footprint holds it (deterministic, no atomics; d_x fully written, so no zeroing pass).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Src { float src_values[]; };
layout(binding = 1) writeonly buffer Dst { float dst_values[]; };

layout(push_constant) uniform ResizeParams {
    uint channels;
    uint in_height;
    uint in_width;
    uint out_height;
    uint out_width;
    float scale_y;
    float scale_x;
} params;

// Source index pair and the weight of i1 for output index `o`.
void axis(uint o, float scale, uint n_in, out uint i0, out uint i1, out float l) {
    float src = max((float(o) + 0.5) * scale - 0.5, 0.0);
    i0 = min(uint(src), n_in - 1u);
    i1 = min(i0 + 1u, n_in - 1u);
    l = src - float(i0);
}

float weight_of(uint o, uint i, float scale, uint n_in) {
    uint i0, i1;
    float l;
    axis(o, scale, n_in, i0, i1, l);
    return (i0 == i ? 1.0 - l : 0.0) + (i1 == i ? l : 0.0);
}

void main() {
    uint e = linear_invocation_id();
#ifndef RESIZE_BACKWARD
    uint plane = params.out_height * params.out_width;
    if (e >= params.channels * plane) {
        return;
    }
    uint c = e / plane;
    uint oy = (e % plane) / params.out_width;
    uint ox = e % params.out_width;
    uint y0, y1, x0, x1;
    float ly, lx;
    axis(oy, params.scale_y, params.in_height, y0, y1, ly);
    axis(ox, params.scale_x, params.in_width, x0, x1, lx);
    uint base = c * params.in_height * params.in_width;
    float top = (1.0 - lx) * src_values[base + y0 * params.in_width + x0] + lx * src_values[base + y0 * params.in_width + x1];
    float bottom = (1.0 - lx) * src_values[base + y1 * params.in_width + x0] + lx * src_values[base + y1 * params.in_width + x1];
    dst_values[e] = (1.0 - ly) * top + ly * bottom;
#else
    // Src is d_y [C][OH][OW]; Dst is d_x [C][H][W].
    uint plane = params.in_height * params.in_width;
    if (e >= params.channels * plane) {
        return;
    }
    uint c = e / plane;
    uint iy = (e % plane) / params.in_width;
    uint ix = e % params.in_width;
    // Outputs whose source lies in (i - 1, i + 1), widened by one for rounding and the clamp.
    int oy_lo = max(int(floor((float(iy) - 0.5) / params.scale_y - 0.5)) - 1, 0);
    int oy_hi = min(int(ceil((float(iy) + 1.5) / params.scale_y - 0.5)) + 1, int(params.out_height) - 1);
    int ox_lo = max(int(floor((float(ix) - 0.5) / params.scale_x - 0.5)) - 1, 0);
    int ox_hi = min(int(ceil((float(ix) + 1.5) / params.scale_x - 0.5)) + 1, int(params.out_width) - 1);
    float acc = 0.0;
    for (int oy = oy_lo; oy <= oy_hi; ++oy) {
        float wy = weight_of(uint(oy), iy, params.scale_y, params.in_height);
        if (wy == 0.0) {
            continue;
        }
        float row = 0.0;
        for (int ox = ox_lo; ox <= ox_hi; ++ox) {
            float wx = weight_of(uint(ox), ix, params.scale_x, params.in_width);
            row += wx * src_values[(c * params.out_height + uint(oy)) * params.out_width + uint(ox)];
        }
        acc += wy * row;
    }
    dst_values[e] = acc;
#endif
}
