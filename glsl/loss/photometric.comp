#version 450
// Photometric loss tiles: L1 + SSIM (3DGS ssim(): 11x11 Gaussian window sigma 1.5, zero
// padding, C1 = 0.01^2, C2 = 0.03^2) on planar [C][H][W] float images, one 16x16 tile of one
// channel per workgroup (tile = workgroup index decoded by tile_of).
//
// LOSS_PASS 1 (forward): blurs x, d = x - t, x^2, t^2, d^2 (separable, in shared memory) and
//   per pixel computes S = A1 A2 / (B1 B2) with B1 = mx^2 + mt^2 + C1, A1 = B1 - md^2,
//   B2 = vx + vt + C2, A2 = B2 - vd (v = variances; 2 mx mt = mx^2 + mt^2 - md^2 and
//   2 cov = vx + vt - vd). Written this way, the small differences that matter where the
//   images are flat and nearly equal (B1 - A1, B2 - A2) come from blurs of d, not from
//   cancelling blurs of x and t, and identical images give S = 1 exactly. The partials of S
//   with respect to the blurred maps that depend on x: DMu = dS/d blur(x) + dS/d blur(d),
//   DVar = dS/d blur(x^2), DDiff = dS/d blur(d^2).
//   Partials[group] = (sum (1 - S), sum |x - t|, sum (x - t)^2, 0) over the tile, summed in a
//   fixed order so the loss is bit-reproducible.
// LOSS_PASS 2 (backward): Grad = l1_scale sign(d) + ssim_scale (G*DMu + 2x G*DVar + 2d G*DDiff),
//   the window G being symmetric so its transpose is itself; FLAG_ACCUMULATE accumulates (+=).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "ssim_tile.glsl"
#include "flags_photometric.glsl"

layout(binding = 0) readonly buffer Image { float image[]; };
layout(binding = 1) readonly buffer Target { float target[]; };
#if LOSS_PASS == 1
layout(binding = 2) writeonly buffer DMu { float d_mu[]; };
layout(binding = 3) writeonly buffer DVar { float d_var[]; };
layout(binding = 4) writeonly buffer DDiff { float d_diff[]; };
layout(binding = 5) writeonly buffer Partials { vec4 partials[]; };
#else
layout(binding = 2) readonly buffer DMu { float d_mu[]; };
layout(binding = 3) readonly buffer DVar { float d_var[]; };
layout(binding = 4) readonly buffer DDiff { float d_diff[]; };
layout(binding = 6) buffer Grad { float grad[]; };
#endif

layout(push_constant) uniform LossTileParams {
    uint height;
    uint width;
    uint tiles_x;
    uint tiles_y;
    uint tiles;
    uint flags;      // backward: FLAG_ACCUMULATE accumulates into Grad instead of overwriting it
    float l1_scale;  // backward: d loss / d |x - t| per pixel (grad_scale * lambda_l1 / n)
    float ssim_scale; // backward: d loss / d S per pixel (-grad_scale * lambda_ssim / n)
} params;

const float C1 = 0.0001;
const float C2 = 0.0009;

#if LOSS_PASS == 1
#define MAPS 2u
#define MOMENTS 5u
#else
#define MAPS 3u
#define MOMENTS 3u
#endif

shared float span[MAPS][SPAN_AREA];
shared float rows[MOMENTS][ROWS_AREA];
#if LOSS_PASS == 1
#define FAN 16u
shared vec4 tree[LOCAL_SIZE_X];
shared vec4 fan_sums[FAN];
#endif

float load(uint which, uint index) {
#if LOSS_PASS == 1
    return which == 0u ? image[index] : target[index];
#else
    return which == 0u ? d_mu[index] : (which == 1u ? d_var[index] : d_diff[index]);
#endif
}

void main() {
    uint group = linear_workgroup_id();
    if (group >= params.tiles) {
        return;
    }
    uvec3 tile = tile_of(group, params.tiles_x, params.tiles_y);
    uint t = gl_LocalInvocationID.x;
    uint plane = tile.z * params.height * params.width;
    int x0 = int(tile.x * TILE) - int(HALO);
    int y0 = int(tile.y * TILE) - int(HALO);

    for (uint i = t; i < SPAN_AREA; i += LOCAL_SIZE_X) {
        int gx = x0 + int(i % SPAN);
        int gy = y0 + int(i / SPAN);
        // Zero padding: the window is not renormalized at the border.
        bool inside = gx >= 0 && gy >= 0 && gx < int(params.width) && gy < int(params.height);
        for (uint m = 0u; m < MAPS; ++m) {
            float value = 0.0;
            if (inside) {
                value = load(m, plane + uint(gy) * params.width + uint(gx));
            }
            span[m][i] = value;
        }
    }
    barrier();

    // Horizontal pass over every span row, the tile's columns only.
    for (uint i = t; i < ROWS_AREA; i += LOCAL_SIZE_X) {
        uint r = i / TILE;
        uint base = r * SPAN + i % TILE;
        float acc[MOMENTS];
        for (uint m = 0u; m < MOMENTS; ++m) {
            acc[m] = 0.0;
        }
        for (uint k = 0u; k < TAPS; ++k) {
            float w = WINDOW[k];
#if LOSS_PASS == 1
            float x = span[0][base + k];
            float t = span[1][base + k];
            float d = x - t;
            acc[0] += w * x;
            acc[1] += w * d;
            acc[2] += w * (x * x);
            acc[3] += w * (t * t);
            acc[4] += w * (d * d);
#else
            for (uint m = 0u; m < MOMENTS; ++m) {
                acc[m] += w * span[m][base + k];
            }
#endif
        }
        for (uint m = 0u; m < MOMENTS; ++m) {
            rows[m][i] = acc[m];
        }
    }
    barrier();

    uint ly = t / TILE;
    uint lx = t % TILE;
    float blurred[MOMENTS];
    for (uint m = 0u; m < MOMENTS; ++m) {
        blurred[m] = 0.0;
    }
    for (uint k = 0u; k < TAPS; ++k) {
        float w = WINDOW[k];
        for (uint m = 0u; m < MOMENTS; ++m) {
            blurred[m] += w * rows[m][(ly + k) * TILE + lx];
        }
    }
    uint px = tile.x * TILE + lx;
    uint py = tile.y * TILE + ly;
    bool inside = px < params.width && py < params.height;
    uint index = plane + py * params.width + px;

#if LOSS_PASS == 1
    vec4 contribution = vec4(0.0);
    if (inside) {
        float mx = blurred[0];
        float md = blurred[1];
        // Blurring is linear (zero padding included), so G*t = G*x - G*d.
        float mt = mx - md;
        float vx = blurred[2] - mx * mx;
        float vt = blurred[3] - mt * mt;
        float vd = blurred[4] - md * md;
        float b1 = mx * mx + mt * mt + C1;
        float a1 = b1 - md * md;
        float b2 = vx + vt + C2;
        float a2 = b2 - vd;
        float den = b1 * b2;
        float s = (a1 * a2) / den;
        float s_a1 = a2 / den;
        float s_a2 = a1 / den;
        // dS/dB1 + dS/dA1 and dS/dB2 + dS/dA2, in closed forms that do not cancel.
        float p1 = s_a1 * (md * md) / b1;
        float p2 = s_a2 * vd / b2;
        // blur(x) and blur(d) both move with x by the same window: one map for their sum.
        d_mu[index] = 2.0 * mx * (p1 - p2) + 2.0 * md * (s_a2 - s_a1);
        d_var[index] = p2;
        d_diff[index] = -s_a2;
        float x = span[0][(ly + HALO) * SPAN + lx + HALO];
        float d = x - span[1][(ly + HALO) * SPAN + lx + HALO];
        // 1 - S rather than S: exact zero for identical images, and no cancellation near 1.
        contribution = vec4(1.0 - s, abs(d), d * d, 0.0);
    }
    tree[t] = contribution;
    barrier();
    // Two levels of 16 sequential sums in a fixed order: deterministic, independent of the
    // subgroup size, and two barriers instead of a log2(256)-step tree.
    if (t < FAN) {
        vec4 part = vec4(0.0);
        for (uint j = 0u; j < FAN; ++j) {
            part += tree[t * FAN + j];
        }
        fan_sums[t] = part;
    }
    barrier();
    if (t == 0u) {
        vec4 total = vec4(0.0);
        for (uint j = 0u; j < FAN; ++j) {
            total += fan_sums[j];
        }
        partials[group] = total;
    }
#else
    if (inside) {
        float x = image[index];
        float d = x - target[index];
        float g = params.l1_scale * sign(d) + params.ssim_scale * (blurred[0] + 2.0 * x * blurred[1] + 2.0 * d * blurred[2]);
        if ((params.flags & FLAG_ACCUMULATE) != 0u) {
            grad[index] += g;
        } else {
            grad[index] = g;
        }
    }
#endif
}
