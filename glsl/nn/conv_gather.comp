#version 450
// Tiled direct convolution in gather form, shared by the forward passes of the 3x3 conv and
// the 4x4 transposed conv and by their input adjoints:
//   out[o, q] = sum_i sum_k in[i, p(q, k)] * W(o, i, k),  W(o, i, k) = v[o*so + i*si + k] * scale
// p(q, k) per axis: correlation  p = q*stride - pad + k;
//                   transposed   p = (q + pad - k)/stride where that division is exact.
// scale = g/||v|| of the output channel, or of the input channel with FLAG_SCALE_IN (adjoint:
// the kernel's input is the layer's output gradient). Input and output planar [C][H][W].
// A workgroup computes an 8x16 pixel tile for 8 output channels; each invocation owns two
// pixels of one row and 8 channels (16 accumulators), the two pixels chosen so that they use
// the same taps (columns c and c + stride for a transposed map: the same stride phase), so a
// weight read from shared memory feeds two FMAs. Input channels are walked in blocks of 8 with
// the input patch and the weight block staged in shared memory (23.1 KiB).
#define LOCAL_SIZE_X 64u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#if !defined(CONV_K) || !defined(CONV_STRIDE) || !defined(CONV_TRANSPOSED)
#error "define CONV_K, CONV_STRIDE and CONV_TRANSPOSED"
#endif

layout(binding = 0) readonly buffer In { float in_values[]; };
layout(binding = 1) readonly buffer InAct { float in_act[]; };
layout(binding = 2) readonly buffer Params { float param_values[]; };
layout(binding = 3) readonly buffer WnState { float wn_state[]; };
layout(binding = 4) buffer Out { float out_values[]; };

#include "nn_params.glsl"

#define TILE_H 8
#define TILE_W 16
#define OCB 8
#define ICB 8
#define KMAX 4
// Largest patch: correlation with stride 2 and a 4-wide kernel, (TILE - 1)*2 + 4 per side.
#define PH_MAX 18
#define PW_MAX 34

shared float tile_in[ICB * PH_MAX * PW_MAX];
shared float weights[OCB * ICB * KMAX * KMAX];

void store(uint oc, int oy, int ox, float value) {
    uint at = (oc * pc.out_height + uint(oy)) * pc.out_width + uint(ox);
    if ((pc.flags & FLAG_SCALE_IN) == 0u) {
        value *= wn_state[pc.state_offset + STATE_SCALE + oc];
    }
    if ((pc.flags & FLAG_BIAS_TIED) != 0u) {
        value += param_values[pc.bias_offset + oc];
    } else if ((pc.flags & FLAG_BIAS_UNTIED) != 0u) {
        value += param_values[pc.bias_offset + at];
    }
    if ((pc.flags & FLAG_ACTIVATE) != 0u && value < 0.0) {
        value *= pc.slope;
    }
    if ((pc.flags & FLAG_ACCUMULATE) != 0u) {
        out_values[pc.out_offset + at] += value;
    } else {
        out_values[pc.out_offset + at] = value;
    }
}

void main() {
    uint lid = gl_LocalInvocationID.x;
    // Kernel side, stride and map kind are compile-time (one SPIR-V variant each), so the tap
    // loops unroll; the push constants carry the same values for the host-side checks.
    const int k = CONV_K;
    const int s = CONV_STRIDE;
    const bool transposed = CONV_TRANSPOSED != 0;
    // Patch column step between the invocation's two pixels.
    const int dx = transposed ? 1 : s;
    int pad = int(pc.pad);
    uint tiles_x = (pc.out_width + TILE_W - 1u) / TILE_W;
    int ty0 = int(gl_WorkGroupID.x / tiles_x) * TILE_H;
    int tx0 = int(gl_WorkGroupID.x % tiles_x) * TILE_W;
    uint oc0 = gl_WorkGroupID.y * OCB;
    int py0, px0, ph, pw;
    if (transposed) {
        py0 = floor_div(ty0 + pad - (k - 1), s);
        px0 = floor_div(tx0 + pad - (k - 1), s);
        ph = floor_div(ty0 + TILE_H - 1 + pad, s) - py0 + 1;
        pw = floor_div(tx0 + TILE_W - 1 + pad, s) - px0 + 1;
    } else {
        py0 = ty0 * s - pad;
        px0 = tx0 * s - pad;
        ph = (TILE_H - 1) * s + k;
        pw = (TILE_W - 1) * s + k;
    }
    int ly = int(lid) / 8;
    int lane = int(lid) % 8;
    // Tile columns c0 and c1 = c0 + (transposed ? s : 1) cover 0..15 once over the 8 lanes.
    int c0 = transposed ? (lane / s) * 2 * s + lane % s : 2 * lane;
    int c1 = c0 + (transposed ? s : 1);
    int oy = ty0 + ly;
    int ox0 = tx0 + c0;
    int ox1 = tx0 + c1;
    bool row = oy < int(pc.out_height);
    bool pixel0 = row && ox0 < int(pc.out_width);
    bool pixel1 = row && ox1 < int(pc.out_width);
    int ih = int(pc.in_height);
    int iw = int(pc.in_width);
    const uint kk = uint(k * k);
    float acc0[OCB];
    float acc1[OCB];
    for (int o = 0; o < OCB; ++o) {
        acc0[o] = 0.0;
        acc1[o] = 0.0;
    }
    for (uint ic0 = 0u; ic0 < pc.in_channels; ic0 += ICB) {
        barrier();
        uint tile_in_len = uint(ICB * ph * pw);
        for (uint e = lid; e < tile_in_len; e += LOCAL_SIZE_X) {
            uint icl = e / uint(ph * pw);
            int r = int(e % uint(ph * pw));
            int yy = r / pw;
            int xx = r % pw;
            uint ic = ic0 + icl;
            int iy = py0 + yy;
            int ix = px0 + xx;
            float value = 0.0;
            if (ic < pc.in_channels && iy >= 0 && iy < ih && ix >= 0 && ix < iw) {
                uint at = (ic * pc.in_height + uint(iy)) * pc.in_width + uint(ix);
                value = in_values[pc.in_offset + at];
                if ((pc.flags & FLAG_INPUT_GRAD) != 0u) {
                    value *= leaky_derivative(in_act[pc.act_offset + at]);
                }
                if ((pc.flags & FLAG_SCALE_IN) != 0u) {
                    value *= wn_state[pc.state_offset + STATE_SCALE + ic];
                }
            }
            tile_in[(icl * PH_MAX + uint(yy)) * PW_MAX + uint(xx)] = value;
        }
        for (uint e = lid; e < OCB * ICB * kk; e += LOCAL_SIZE_X) {
            uint ocl = e / (ICB * kk);
            uint icl = (e / kk) % ICB;
            uint tap = e % kk;
            uint oc = oc0 + ocl;
            uint ic = ic0 + icl;
            float w = 0.0;
            if (oc < pc.out_channels && ic < pc.in_channels) {
                w = param_values[pc.weight_offset + oc * pc.weight_stride_out + ic * pc.weight_stride_in + tap];
            }
            weights[(ocl * ICB + icl) * kk + tap] = w;
        }
        barrier();
        if (pixel0) {
            uint icn = min(uint(ICB), pc.in_channels - ic0);
            for (uint icl = 0u; icl < icn; ++icl) {
                // Transposed: only taps with ky = (oy + pad) mod s divide exactly (one stride
                // phase), so the loops start there and step by s; both pixels share the phase.
                for (int ky = transposed ? (oy + pad) % s : 0; ky < k; ky += transposed ? s : 1) {
                    int yy = transposed ? (oy + pad - ky) / s - py0 : ly * s + ky;
                    for (int kx = transposed ? (ox0 + pad) % s : 0; kx < k; kx += transposed ? s : 1) {
                        int xx = transposed ? (ox0 + pad - kx) / s - px0 : c0 * s + kx;
                        uint base = (icl * PH_MAX + uint(yy)) * PW_MAX + uint(xx);
                        float v0 = tile_in[base];
                        float v1 = tile_in[base + uint(dx)];
                        uint tap = uint(ky * k + kx);
                        for (uint o = 0u; o < OCB; ++o) {
                            float w = weights[(o * ICB + icl) * kk + tap];
                            acc0[o] += v0 * w;
                            acc1[o] += v1 * w;
                        }
                    }
                }
            }
        }
    }
    for (uint o = 0u; o < OCB; ++o) {
        uint oc = oc0 + o;
        if (oc >= pc.out_channels) {
            break;
        }
        if (pixel0) {
            store(oc, oy, ox0, acc0[o]);
        }
        if (pixel1) {
            store(oc, oy, ox1, acc1[o]);
        }
    }
}
