#version 450
// Photometric loss tiles: L1 + SSIM (3DGS ssim(): 11x11 Gaussian window sigma 1.5, zero
// padding, C1 = 0.01^2, C2 = 0.03^2) on planar [C][H][W] float images, one 16x16 tile of one
// channel per workgroup (tile = workgroup index decoded by tile_of).
//
// LOSS_PASS 1 (forward): blurs x, t, x^2, t^2, x t (separable, in shared memory) and per pixel
//   computes S = (2 mx mt + C1)(2 sxt + C2) / ((mx^2 + mt^2 + C1)(sx + st + C2)), and the
//   partials of S with respect to the three blurred maps that depend on x:
//   DMu = dS/d mu_x (through the variances too), DVar = dS/d blur(x^2), DCov = dS/d blur(x t).
//   Partials[group] = (sum (1 - S), sum |x - t|, sum (x - t)^2, 0) over the tile, summed in a
//   fixed order so the loss is bit-reproducible.
// LOSS_PASS 2 (backward): Grad = l1_scale sign(x - t) + ssim_scale (G*DMu + 2x G*DVar + t G*DCov),
//   the window G being symmetric so its transpose is itself; flags bit 0 accumulates (+=).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "ssim_tile.glsl"

layout(binding = 0) readonly buffer Image { float image[]; };
layout(binding = 1) readonly buffer Target { float target[]; };
#if LOSS_PASS == 1
layout(binding = 2) writeonly buffer DMu { float d_mu[]; };
layout(binding = 3) writeonly buffer DVar { float d_var[]; };
layout(binding = 4) writeonly buffer DCov { float d_cov[]; };
layout(binding = 5) writeonly buffer Partials { vec4 partials[]; };
#else
layout(binding = 2) readonly buffer DMu { float d_mu[]; };
layout(binding = 3) readonly buffer DVar { float d_var[]; };
layout(binding = 4) readonly buffer DCov { float d_cov[]; };
layout(binding = 6) buffer Grad { float grad[]; };
#endif

layout(push_constant) uniform LossTileParams {
    uint height;
    uint width;
    uint tiles_x;
    uint tiles_y;
    uint tiles;
    uint flags;      // backward: bit 0 accumulates into Grad instead of overwriting it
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
    return which == 0u ? d_mu[index] : (which == 1u ? d_var[index] : d_cov[index]);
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
            float a = span[0][base + k];
            float b = span[1][base + k];
            acc[0] += w * a;
            acc[1] += w * b;
            acc[2] += w * (a * a);
            acc[3] += w * (b * b);
            acc[4] += w * (a * b);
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
        float mt = blurred[1];
        // precise (no fused multiply-add): for x = t the numerator and denominator are then
        // bitwise equal, so identical images give S = 1 and a loss of exactly 0.
        precise float vx = blurred[2] - mx * mx;
        precise float vt = blurred[3] - mt * mt;
        precise float cov = blurred[4] - mx * mt;
        precise float a1 = 2.0 * mx * mt + C1;
        precise float a2 = 2.0 * cov + C2;
        precise float b1 = mx * mx + mt * mt + C1;
        precise float b2 = vx + vt + C2;
        precise float den = b1 * b2;
        precise float s = (a1 * a2) / den;
        // S depends on blur(x) directly and through vx = blur(x^2) - mx^2, cov = blur(xt) - mx mt.
        d_mu[index] = 2.0 * mt * (a2 - a1) / den - 2.0 * mx * s / b1 + 2.0 * mx * s / b2;
        d_var[index] = -s / b2;
        d_cov[index] = 2.0 * a1 / den;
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
        float g = params.l1_scale * sign(d) + params.ssim_scale * (blurred[0] + 2.0 * x * blurred[1] + target[index] * blurred[2]);
        if ((params.flags & 1u) != 0u) {
            grad[index] += g;
        } else {
            grad[index] = g;
        }
    }
#endif
}
