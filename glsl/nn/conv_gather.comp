#version 450
// Tiled direct convolution in gather form, shared by the forward passes of the 3x3 conv and
// the 4x4 transposed conv and by their input adjoints:
//   out[o, q] = sum_i sum_k in[i, p(q, k)] * W(o, i, k),  W(o, i, k) = v[o*so + i*si + k] * scale
// p(q, k) per axis: correlation  p = q*stride - pad + k;
//                   transposed   p = (q + pad - k)/stride where that division is exact.
// scale = g/||v|| of the output channel, or of the input channel with FLAG_SCALE_IN (adjoint:
// the kernel's input is the layer's output gradient). Input and output planar [C][H][W].
// A workgroup computes an 8x8 pixel tile for 8 output channels; input channels are walked in
// blocks of 8 with the input patch and the weight block staged in shared memory (12.5 KiB).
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

#define TILE 8
#define OCB 8
#define ICB 8
#define KMAX 4
// Largest patch side: correlation with stride 2 and a 4-wide kernel, (TILE - 1)*2 + 4.
#define PMAX 18

shared float tile_in[ICB * PMAX * PMAX];
shared float weights[OCB * ICB * KMAX * KMAX];

void main() {
    uint lid = gl_LocalInvocationID.x;
    // Kernel side, stride and map kind are compile-time (one SPIR-V variant each), so the tap
    // loops unroll; the push constants carry the same values for the host-side checks.
    const int k = CONV_K;
    const int s = CONV_STRIDE;
    int pad = int(pc.pad);
    const bool transposed = CONV_TRANSPOSED != 0;
    uint tiles_x = (pc.out_width + TILE - 1u) / TILE;
    int ty0 = int(gl_WorkGroupID.x / tiles_x) * TILE;
    int tx0 = int(gl_WorkGroupID.x % tiles_x) * TILE;
    uint oc0 = gl_WorkGroupID.y * OCB;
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
    int ly = int(lid) / TILE;
    int lx = int(lid) % TILE;
    int oy = ty0 + ly;
    int ox = tx0 + lx;
    bool pixel = oy < int(pc.out_height) && ox < int(pc.out_width);
    int ih = int(pc.in_height);
    int iw = int(pc.in_width);
    uint kk = uint(k * k);
    float acc[OCB];
    for (int o = 0; o < OCB; ++o) {
        acc[o] = 0.0;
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
            tile_in[(icl * PMAX + uint(yy)) * PMAX + uint(xx)] = value;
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
            weights[(ocl * ICB + icl) * (KMAX * KMAX) + tap] = w;
        }
        barrier();
        if (pixel) {
            uint icn = min(uint(ICB), pc.in_channels - ic0);
            for (uint icl = 0u; icl < icn; ++icl) {
                // Transposed: only taps with ky = (oy + pad) mod s divide exactly (one stride
                // phase), so the loops start there and step by s.
                for (int ky = transposed ? (oy + pad) % s : 0; ky < k; ky += transposed ? s : 1) {
                    int yy = transposed ? (oy + pad - ky) / s - py0 : ly * s + ky;
                    for (int kx = transposed ? (ox + pad) % s : 0; kx < k; kx += transposed ? s : 1) {
                        int xx = transposed ? (ox + pad - kx) / s - px0 : lx * s + kx;
                        float value = tile_in[(icl * PMAX + uint(yy)) * PMAX + uint(xx)];
                        uint tap = uint(ky * k + kx);
                        for (uint o = 0u; o < OCB; ++o) {
                            acc[o] += value * weights[(o * ICB + icl) * (KMAX * KMAX) + tap];
                        }
                    }
                }
            }
        }
    }
    if (!pixel) {
        return;
    }
    for (uint o = 0u; o < OCB; ++o) {
        uint oc = oc0 + o;
        if (oc >= pc.out_channels) {
            break;
        }
        uint at = (oc * pc.out_height + uint(oy)) * pc.out_width + uint(ox);
        float value = acc[o];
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
}
