#version 450
// 2x2 max pool, stride 2, floor mode (PyTorch / flax `max_pool`: the last row or column of an
// odd-sized input is dropped), and its adjoint, on planar [C][H][W] at element offsets.
// Ties go to the first maximum in row-major window order (PyTorch's CPU kernel: strict `>`),
// a NaN always wins (`v > best || isnan(v)`, as in PyTorch), so NaN propagates.
// Forward (grid: C*OH*OW / 256):  out[c, i, j] = max x[c, 2i + a, 2j + b].
// Adjoint (POOL_BACKWARD, grid: C*H*W / 256), gather form (no atomics, deterministic): every
//   input element recomputes its window's argmax and takes d_out of that window if it is the
//   argmax, else 0; written, or added with FLAG_ACCUMULATE.
// Push constants: NnParams (in_offset x, x_offset x for the adjoint, out_offset, in_* input
//   shape, out_height/out_width pooled shape, count = elements of the grid's domain).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#ifndef POOL_BACKWARD
layout(binding = 0) readonly buffer In { float in_values[]; };
layout(binding = 1) buffer Out { float out_values[]; };
#else
layout(binding = 0) readonly buffer In { float d_out[]; };
layout(binding = 1) readonly buffer X { float x_values[]; };
layout(binding = 2) buffer Out { float out_values[]; };
#endif

#include "nn_params.glsl"

// Index (0..3, row-major) of the first maximum of window (i, j) of channel c; `base` is the
// offset of the input tensor in `values`.
#ifndef POOL_BACKWARD
#define SRC in_values
#else
#define SRC x_values
#endif
uint window_argmax(uint base, uint c, uint i, uint j, out float best) {
    uint plane = base + c * pc.in_height * pc.in_width;
    uint arg = 0u;
    best = SRC[plane + (2u * i) * pc.in_width + 2u * j];
    for (uint k = 1u; k < 4u; ++k) {
        float v = SRC[plane + (2u * i + k / 2u) * pc.in_width + 2u * j + k % 2u];
        if (v > best || isnan(v)) {
            best = v;
            arg = k;
        }
    }
    return arg;
}

void main() {
    uint e = linear_invocation_id();
    if (e >= pc.count) {
        return;
    }
#ifndef POOL_BACKWARD
    uint plane = pc.out_height * pc.out_width;
    uint c = e / plane;
    uint i = (e % plane) / pc.out_width;
    uint j = e % pc.out_width;
    float best;
    window_argmax(pc.in_offset, c, i, j, best);
    out_values[pc.out_offset + e] = best;
#else
    uint plane = pc.in_height * pc.in_width;
    uint c = e / plane;
    uint y = (e % plane) / pc.in_width;
    uint x = e % pc.in_width;
    uint i = y / 2u;
    uint j = x / 2u;
    float value = 0.0;
    if (i < pc.out_height && j < pc.out_width) {
        float best;
        uint arg = window_argmax(pc.x_offset, c, i, j, best);
        if (arg == (y % 2u) * 2u + x % 2u) {
            value = d_out[pc.in_offset + (c * pc.out_height + i) * pc.out_width + j];
        }
    }
    if ((pc.flags & FLAG_ACCUMULATE) != 0u) {
        out_values[pc.out_offset + e] += value;
    } else {
        out_values[pc.out_offset + e] = value;
    }
#endif
}
