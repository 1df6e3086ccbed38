#version 450
// The product kernel of gemm_conv.comp for devices whose loads run lane by lane (CPU drivers):
// the same tiles, grid, packed weights, push constants and epilogue, and the same summation
// order per output (input channel, then tap row, then tap column), so the results are bitwise
// those of gemm_conv.comp; but the input, the activation and the packed weights are read through
// uniform texel buffers and nothing is staged in shared memory. On llvmpipe a storage-buffer or
// shared-memory load is a loop over the lanes with a branch per lane and component (its uniform
// fast path needs an address it can prove constant, which a loop counter is not), while a
// texel fetch is one branch-free gather: fetches cost a fraction of what the staged loads cost,
// and no barrier splits the kernel into coroutines.
//
// GEMM_INPUT_GRAD (a variant, not the flag: llvmpipe runs both sides of a branch) multiplies the
// input by the activation derivative read from InAct (FLAG_INPUT_GRAD of gemm_conv.comp).
// Bindings: In and InAct as R32_SFLOAT texels (bound whole; in_offset / act_offset count
// floats), Packed as R32G32B32A32_SFLOAT texels (packed_offset counts vec4s), Params and Out as
// storage buffers. Positions past the image compute on zeros and are not stored; input reads
// outside the image are zero (the index is replaced by a valid one and the value selected away,
// so a NaN at that valid index cannot leak into padding).
#extension GL_EXT_control_flow_attributes : require
#extension GL_EXT_samplerless_texture_functions : require

#if !defined(GEMM_TU) || !defined(GEMM_S) || !defined(GEMM_PHASED) || !defined(GEMM_INPUT_GRAD)
#error "define GEMM_TU (taps per axis), GEMM_S (input stride), GEMM_PHASED and GEMM_INPUT_GRAD (0 or 1)"
#endif

layout(constant_id = 0) const uint sg = 8u;
layout(constant_id = 1) const uint wg = 64u;
layout(constant_id = 2) const uint tm = 4u;
layout(constant_id = 3) const uint tn = 32u;
layout(constant_id = 4) const uint gx = 8u;
layout(constant_id = 5) const uint gy = 8u;
layout(constant_id = 6) const uint ns_blocks = 1u;
// The shared-memory stage depth of gemm_conv.comp; this kernel stages nothing.
layout(constant_id = 7) const uint cb = 8u;
layout(local_size_x_id = 1) in;

layout(binding = 0) uniform textureBuffer In;
layout(binding = 1) uniform textureBuffer InAct;
layout(binding = 2) uniform textureBuffer Packed;
layout(binding = 3) readonly buffer Params { float param_values[]; };
layout(binding = 4) buffer Out { float out_values[]; };

#include "gemm_params.glsl"

const uint TU = GEMM_TU;
const uint S = GEMM_S;
const uint PX = GEMM_PHASED != 0 ? 2u : 1u;
const uint PY = PX;
const uint TAPS = TU * TU;
const uint TW = gx * tm;
// A lane's input row segment: the columns its tm positions (both x phases) read.
const uint NA = (tm - 1u) * S + TU + PX - 1u;
const uint NVB = PX * TAPS * tn / 4u;
const uint GROUPS_PER_BLOCK = gx * gy / sg;

void main() {
    uint lid = gl_LocalInvocationID.x;
    // Roles as in gemm_conv.comp.
    uint lane = lid % sg;
    uint sub = lid / sg;
    uint pix = (sub % GROUPS_PER_BLOCK) * sg + lane;
    uint ns = sub / GROUPS_PER_BLOCK % ns_blocks;
    uint py = sub / GROUPS_PER_BLOCK / ns_blocks;
    uint ly = pix / gx;
    uint lx = pix % gx;

    uint npy = (pc.out_height + PY - 1u) / PY;
    uint npx = (pc.out_width + PX - 1u) / PX;
    uint tiles_x = (npx + TW - 1u) / TW;
    int a0 = int(gl_WorkGroupID.x / tiles_x * gy);
    int b0 = int(gl_WorkGroupID.x % tiles_x * TW);
    int origin = GEMM_PHASED != 0 ? -1 : pc.origin;
    // The first input row and column this lane reads (phased: y phase py from row ly + 1 - py).
    uint row_shift = GEMM_PHASED != 0 ? 1u - py : 0u;
    int iy0 = (a0 + int(ly)) * int(S) + origin + int(row_shift);
    int ix0 = (b0 + int(lx * tm)) * int(S) + origin;
    uint nb = gl_WorkGroupID.y * ns_blocks + ns;
    int ih = int(pc.in_height);
    int iw = int(pc.in_width);
    uint cin = pc.in_channels;
    uint plane = pc.in_height * pc.in_width;
    int block0 = int(pc.packed_offset + (py * pc.n_blocks + nb) * cin * NVB);

    // Column validity of the segment, the same for every row and channel.
    bool col_ok[NA];
    [[unroll]] for (uint i = 0u; i < NA; ++i) {
        col_ok[i] = ix0 + int(i) >= 0 && ix0 + int(i) < iw;
    }

    float acc[PX * tm * tn];
    [[unroll]] for (uint i = 0u; i < PX * tm * tn; ++i) {
        acc[i] = 0.0;
    }
    for (uint c = 0u; c < cin; ++c) {
        int block = block0 + int(c * NVB);
        float seg[TU * NA];
        [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
            int iy = iy0 + int(uy);
            bool row_ok = iy >= 0 && iy < ih;
            int row = int(c * plane) + iy * iw + ix0;
            [[unroll]] for (uint i = 0u; i < NA; ++i) {
                // Plain symbols on both sides, so that glslang emits OpSelect, not branches.
                bool ok = row_ok && col_ok[i];
                int inside = row + int(i);
                int at = ok ? inside : 0;
                float value = texelFetch(In, int(pc.in_offset) + at).x;
#if GEMM_INPUT_GRAD
                value *= act_derivative(texelFetch(InAct, int(pc.act_offset) + at).x);
#endif
                float zero = 0.0;
                seg[uy * NA + i] = ok ? value : zero;
            }
        }
        [[unroll]] for (uint px = 0u; px < PX; ++px) {
            uint col_shift = GEMM_PHASED != 0 ? 1u - px : 0u;
            [[unroll]] for (uint j4 = 0u; j4 < tn / 4u; ++j4) {
                vec4 w[TAPS];
                [[unroll]] for (uint t = 0u; t < TAPS; ++t) {
                    w[t] = texelFetch(Packed, block + int((px * TAPS + t) * (tn / 4u) + j4));
                }
                [[unroll]] for (uint m = 0u; m < tm; ++m) {
                    [[unroll]] for (uint jj = 0u; jj < 4u; ++jj) {
                        uint at = (px * tm + m) * tn + j4 * 4u + jj;
                        float sum = acc[at];
                        [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
                            [[unroll]] for (uint ux = 0u; ux < TU; ++ux) {
                                sum = fma(seg[uy * NA + m * S + col_shift + ux], w[uy * TU + ux][jj], sum);
                            }
                        }
                        acc[at] = sum;
                    }
                }
            }
        }
    }

    uint qy = (uint(a0) + ly) * PY + PY - 1u - py;
    if (qy >= pc.out_height) {
        return;
    }
    [[unroll]] for (uint px = 0u; px < PX; ++px) {
        [[unroll]] for (uint m = 0u; m < tm; ++m) {
            uint qx = (uint(b0) + lx * tm + m) * PX + PX - 1u - px;
            if (qx < pc.out_width) {
                [[unroll]] for (uint j = 0u; j < tn; ++j) {
                    uint n = nb * tn + j;
                    if (n < pc.out_channels) {
                        uint at = (n * pc.out_height + qy) * pc.out_width + qx;
                        float value = acc[(px * tm + m) * tn + j];
                        if ((pc.flags & FLAG_BIAS_TIED) != 0u) {
                            value += param_values[pc.bias_offset + n];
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
            }
        }
    }
}
