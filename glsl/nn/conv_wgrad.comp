#version 450
// Weight gradient of the 3x3 conv and the 4x4 transposed conv, in partial sums over pixel
// chunks (no atomics, deterministic):
//   Partials[chunk][o*so + i*si + k] = sum over the chunk's output pixels q of
//       dpre[o, q] * x[i, p(q, k)],   dpre = d_y * LeakyReLU'(y)
// with p(q, k) the layer's forward map (see conv_gather.comp). A workgroup owns 16 output x
// 8 input channels (per invocation one input and two output channels, o and o + 8, so each
// staged input value feeds two FMAs; 2*k*k accumulators) and walks the 8x8 output tiles
// t = chunk, chunk + chunks, ..., staging the upstream tile and the input patch in shared
// memory (14.1 KiB). weight_norm.comp's gain pass sums the chunks.
#define LOCAL_SIZE_X 64u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#if !defined(CONV_K) || !defined(CONV_STRIDE) || !defined(CONV_TRANSPOSED)
#error "define CONV_K, CONV_STRIDE and CONV_TRANSPOSED"
#endif

layout(binding = 0) readonly buffer In { float d_y[]; };
layout(binding = 1) readonly buffer InAct { float y_values[]; };
layout(binding = 2) readonly buffer X { float x_values[]; };
layout(binding = 3) writeonly buffer Partials { float partials[]; };

#include "nn_params.glsl"

#define TILE 8
#define OCB 16
#define ICB 8
#define KMAX 4
#define PMAX 18

shared float upstream[OCB * TILE * TILE];
shared float tile_in[ICB * PMAX * PMAX];

void main() {
    uint lid = gl_LocalInvocationID.x;
    // Kernel side, stride and map kind are compile-time (one SPIR-V variant each), so the tap
    // loops unroll; the push constants carry the same values for the host-side checks.
    const int k = CONV_K;
    const int s = CONV_STRIDE;
    int pad = int(pc.pad);
    const bool transposed = CONV_TRANSPOSED != 0;
    uint ic_blocks = (pc.in_channels + ICB - 1u) / ICB;
    uint oc0 = (gl_WorkGroupID.x / ic_blocks) * OCB;
    uint ic0 = (gl_WorkGroupID.x % ic_blocks) * ICB;
    uint ocl = lid / ICB;
    uint icl = lid % ICB;
    uint tiles_x = (pc.out_width + TILE - 1u) / TILE;
    uint tiles = tiles_x * ((pc.out_height + TILE - 1u) / TILE);
    int ih = int(pc.in_height);
    int iw = int(pc.in_width);
    float acc0[KMAX * KMAX];
    float acc1[KMAX * KMAX];
    for (int t = 0; t < KMAX * KMAX; ++t) {
        acc0[t] = 0.0;
        acc1[t] = 0.0;
    }
    for (uint tile = gl_WorkGroupID.y; tile < tiles; tile += pc.chunks) {
        int ty0 = int(tile / tiles_x) * TILE;
        int tx0 = int(tile % tiles_x) * TILE;
        int py0, px0, ph, pw;
        if (transposed) {
            py0 = floor_div(ty0 + pad - (k - 1), s);
            px0 = floor_div(tx0 + pad - (k - 1), s);
            ph = floor_div(ty0 + TILE - 1 + pad, s) - py0 + 1;
            pw = floor_div(tx0 + TILE - 1 + pad, s) - px0 + 1;
        } else {
            py0 = ty0 * s - pad;
            px0 = tx0 * s - pad;
            ph = (TILE - 1) * s + k;
            pw = ph;
        }
        barrier();
        for (uint e = lid; e < OCB * TILE * TILE; e += LOCAL_SIZE_X) {
            uint oc = oc0 + e / (TILE * TILE);
            int oy = ty0 + int(e % (TILE * TILE)) / TILE;
            int ox = tx0 + int(e % (TILE * TILE)) % TILE;
            float value = 0.0;
            if (oc < pc.out_channels && oy < int(pc.out_height) && ox < int(pc.out_width)) {
                uint at = (oc * pc.out_height + uint(oy)) * pc.out_width + uint(ox);
                value = d_y[pc.in_offset + at] * leaky_derivative(y_values[pc.act_offset + at]);
            }
            upstream[e] = value;
        }
        uint tile_in_len = uint(ICB * ph * pw);
        for (uint e = lid; e < tile_in_len; e += LOCAL_SIZE_X) {
            uint pl = e / uint(ph * pw);
            int r = int(e % uint(ph * pw));
            int iy = py0 + r / pw;
            int ix = px0 + r % pw;
            uint ic = ic0 + pl;
            float value = 0.0;
            if (ic < pc.in_channels && iy >= 0 && iy < ih && ix >= 0 && ix < iw) {
                value = x_values[pc.x_offset + (ic * pc.in_height + uint(iy)) * pc.in_width + uint(ix)];
            }
            tile_in[(pl * PMAX + uint(r / pw)) * PMAX + uint(r % pw)] = value;
        }
        barrier();
        for (int p = 0; p < TILE * TILE; ++p) {
            float d0 = upstream[ocl * TILE * TILE + uint(p)];
            float d1 = upstream[(ocl + 8u) * TILE * TILE + uint(p)];
            if (d0 == 0.0 && d1 == 0.0) {
                continue;
            }
            int ly = p / TILE;
            int lx = p % TILE;
            int oy = ty0 + ly;
            int ox = tx0 + lx;
            // Transposed: only the stride phase ky = (oy + pad) mod s divides exactly.
            for (int ky = transposed ? (oy + pad) % s : 0; ky < k; ky += transposed ? s : 1) {
                int yy = transposed ? (oy + pad - ky) / s - py0 : ly * s + ky;
                for (int kx = transposed ? (ox + pad) % s : 0; kx < k; kx += transposed ? s : 1) {
                    int xx = transposed ? (ox + pad - kx) / s - px0 : lx * s + kx;
                    float value = tile_in[(icl * PMAX + uint(yy)) * PMAX + uint(xx)];
                    acc0[ky * k + kx] += d0 * value;
                    acc1[ky * k + kx] += d1 * value;
                }
            }
        }
    }
    uint ic = ic0 + icl;
    if (ic >= pc.in_channels) {
        return;
    }
    uint oc = oc0 + ocl;
    uint base = gl_WorkGroupID.y * pc.count + oc * pc.weight_stride_out + ic * pc.weight_stride_in;
    if (oc < pc.out_channels) {
        for (int t = 0; t < k * k; ++t) {
            partials[base + uint(t)] = acc0[t];
        }
    }
    if (oc + 8u < pc.out_channels) {
        for (int t = 0; t < k * k; ++t) {
            partials[base + 8u * pc.weight_stride_out + uint(t)] = acc1[t];
        }
    }
}
