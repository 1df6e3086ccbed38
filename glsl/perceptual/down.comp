#version 450
// Anti-aliased downsampling of planar [C][H][W] by an integer stride s (the pyramid of the
// perceptual loss; First Order Motion Model's AntiAliasInterpolation2d, which the reference
// reproduces): a separable Gaussian, sigma = (s - 1)/2, radius r = round(4 sigma) (the kernel has
// 2r + 1 taps, normalized to sum 1), zero padding, then every s-th sample from 0:
//   out[c, i, j] = sum_{u,v} g[u] g[v] x[c, i*s - r + u, j*s - r + v],   OH = ceil(H/s).
// DOWN_BACKWARD: the adjoint in gather form (deterministic), d_x[c, y, x] =
//   sum over (i, j) with |y - i*s| <= r, |x - j*s| <= r of g[y - i*s + r] g[x - j*s + r] d_out,
//   written or added (PERC_ACCUMULATE). Grid: one invocation per output element (count).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer In { float in_values[]; };
layout(binding = 1) buffer Out { float out_values[]; };

#include "perceptual_params.glsl"

// Up to radius 32 (stride 17); the pyramid uses radius 14 at stride 8.
#define MAX_TAPS 65
float taps[MAX_TAPS];

void make_taps(int r) {
    float total = 0.0;
    for (int u = 0; u <= 2 * r; ++u) {
        float t = float(u - r);
        taps[u] = exp(-t * t / (2.0 * pc.sigma * pc.sigma));
        total += taps[u];
    }
    for (int u = 0; u <= 2 * r; ++u) {
        taps[u] /= total;
    }
}

void main() {
    uint e = linear_invocation_id();
    if (e >= pc.count) {
        return;
    }
    int r = int(pc.radius);
    int s = int(pc.stride);
    make_taps(r);
#ifndef DOWN_BACKWARD
    uint plane = pc.out_height * pc.out_width;
    uint c = e / plane;
    int i = int((e % plane) / pc.out_width);
    int j = int(e % pc.out_width);
    int h = int(pc.in_height);
    int w = int(pc.in_width);
    uint base = pc.in_offset + c * pc.in_height * pc.in_width;
    float acc = 0.0;
    for (int u = 0; u <= 2 * r; ++u) {
        int y = i * s - r + u;
        if (y < 0 || y >= h) {
            continue;
        }
        float row = 0.0;
        for (int v = 0; v <= 2 * r; ++v) {
            int x = j * s - r + v;
            if (x >= 0 && x < w) {
                row += taps[v] * in_values[base + uint(y * w + x)];
            }
        }
        acc += taps[u] * row;
    }
    float value = acc;
#else
    // Here the kernel's input is d_out (out_height x out_width), its output d_x (in_* shape).
    uint plane = pc.in_height * pc.in_width;
    uint c = e / plane;
    int y = int((e % plane) / pc.in_width);
    int x = int(e % pc.in_width);
    int oh = int(pc.out_height);
    int ow = int(pc.out_width);
    int i0 = max(0, (y - r + s - 1) / s);
    int i1 = min(oh - 1, (y + r) / s);
    int j0 = max(0, (x - r + s - 1) / s);
    int j1 = min(ow - 1, (x + r) / s);
    uint base = pc.in_offset + c * pc.out_height * pc.out_width;
    float acc = 0.0;
    for (int i = i0; i <= i1; ++i) {
        float row = 0.0;
        for (int j = j0; j <= j1; ++j) {
            row += taps[x - j * s + r] * in_values[base + uint(i * ow + j)];
        }
        acc += taps[y - i * s + r] * row;
    }
    float value = acc;
#endif
    if ((pc.flags & PERC_ACCUMULATE) != 0u) {
        out_values[pc.out_offset + e] += value;
    } else {
        out_values[pc.out_offset + e] = value;
    }
}
