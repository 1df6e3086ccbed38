#version 450
// Bilinear grid sample, PyTorch semantics (align_corners = False, zeros padding), one point
// per invocation. Map planar [C][H][W]; Points [N][2] (x, y) in [-1, 1], x along W; Samples
// planar [C][N]. x_pix = ((x + 1) W - 1) / 2, corners outside the map count as zero.
// GRID_SAMPLE_BACKWARD: from SamplesGrad [C][N] accumulate MapGrad (zeroed by the caller) by
// scatter-add — GRID_SAMPLE_ATOMIC_FLOAT uses float atomic add, otherwise a compare-and-swap
// loop on the bits — and write PointsGrad [N][2].
#ifdef GRID_SAMPLE_ATOMIC_FLOAT
#extension GL_EXT_shader_atomic_float : require
#endif
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Map { float map_values[]; };
layout(binding = 1) readonly buffer Points { vec2 points[]; };
#ifdef GRID_SAMPLE_BACKWARD
layout(binding = 2) readonly buffer SamplesGrad { float d_samples[]; };
#ifdef GRID_SAMPLE_ATOMIC_FLOAT
layout(binding = 3) buffer MapGrad { float d_map[]; };
#else
layout(binding = 3) buffer MapGrad { uint d_map_bits[]; };
#endif
layout(binding = 4) writeonly buffer PointsGrad { vec2 d_points[]; };
#else
layout(binding = 2) writeonly buffer Samples { float samples[]; };
#endif

layout(push_constant) uniform GridSampleParams {
    uint n;
    uint channels;
    uint height;
    uint width;
} params;

#ifdef GRID_SAMPLE_BACKWARD
void accumulate(uint index, float value) {
#ifdef GRID_SAMPLE_ATOMIC_FLOAT
    atomicAdd(d_map[index], value);
#else
    uint expected = d_map_bits[index];
    while (true) {
        uint seen = atomicCompSwap(d_map_bits[index], expected, floatBitsToUint(uintBitsToFloat(expected) + value));
        if (seen == expected) {
            break;
        }
        expected = seen;
    }
#endif
}
#endif

void main() {
    uint s = linear_invocation_id();
    if (s >= params.n) {
        return;
    }
    int w = int(params.width);
    int h = int(params.height);
    vec2 p = points[s];
    float xp = ((p.x + 1.0) * float(w) - 1.0) * 0.5;
    float yp = ((p.y + 1.0) * float(h) - 1.0) * 0.5;
    float x0f = floor(xp);
    float y0f = floor(yp);
    float fx = xp - x0f;
    float fy = yp - y0f;
    // Points far outside would overflow int; their corners are all outside anyway.
    ivec2 c0 = ivec2(clamp(x0f, -2.0, float(w) + 1.0), clamp(y0f, -2.0, float(h) + 1.0));
    bool in_x0 = c0.x >= 0 && c0.x < w;
    bool in_x1 = c0.x + 1 >= 0 && c0.x + 1 < w;
    bool in_y0 = c0.y >= 0 && c0.y < h;
    bool in_y1 = c0.y + 1 >= 0 && c0.y + 1 < h;
    bool inside[4] = bool[4](in_y0 && in_x0, in_y0 && in_x1, in_y1 && in_x0, in_y1 && in_x1);
    int offset[4] = int[4](c0.y * w + c0.x, c0.y * w + c0.x + 1, (c0.y + 1) * w + c0.x, (c0.y + 1) * w + c0.x + 1);
    float weight[4] = float[4]((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
    uint plane = params.height * params.width;
#ifndef GRID_SAMPLE_BACKWARD
    for (uint c = 0u; c < params.channels; ++c) {
        float value = 0.0;
        for (int k = 0; k < 4; ++k) {
            if (inside[k]) {
                value += weight[k] * map_values[c * plane + uint(offset[k])];
            }
        }
        samples[c * params.n + s] = value;
    }
#else
    vec2 d_p = vec2(0.0);
    for (uint c = 0u; c < params.channels; ++c) {
        float g = d_samples[c * params.n + s];
        float v[4];
        for (int k = 0; k < 4; ++k) {
            v[k] = inside[k] ? map_values[c * plane + uint(offset[k])] : 0.0;
            if (inside[k] && g != 0.0) {
                accumulate(c * plane + uint(offset[k]), g * weight[k]);
            }
        }
        d_p.x += g * ((1.0 - fy) * (v[1] - v[0]) + fy * (v[3] - v[2]));
        d_p.y += g * ((1.0 - fx) * (v[2] - v[0]) + fx * (v[3] - v[1]));
    }
    d_points[s] = d_p * vec2(float(w), float(h)) * 0.5;
#endif
}
