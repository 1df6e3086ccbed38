#version 450
// The weight-gradient kernel of gemm_wgrad.comp for devices whose loads run lane by lane (CPU
// drivers): the same tiles, grid, partials and summation order per weight (so the results are
// bitwise those of gemm_wgrad.comp), but nothing is staged in shared memory. The layer input X
// is read as R32_SFLOAT texels (one input channel per lane, as there); the pre-activation
// gradient is read from Dpre, written beforehand by gemm_dpre.comp with rows padded to 4
// columns, as R32G32B32A32_SFLOAT texels: 4 positions per fetch, at an address the same across
// the lanes. See gemm_conv_texel.comp for why (llvmpipe's storage and shared loads run a loop
// over the lanes; a texel fetch is one gather).
//
// Bindings: X and Dpre as texels (bound whole; x_offset counts floats, out_offset — Dpre's
// start — counts vec4s), Partials as a storage buffer.
#extension GL_EXT_control_flow_attributes : require
#extension GL_EXT_samplerless_texture_functions : require

#if !defined(GEMM_TU) || !defined(GEMM_S) || !defined(GEMM_PHASED)
#error "define GEMM_TU (taps per axis), GEMM_S (input stride) and GEMM_PHASED (0 or 1)"
#endif

layout(constant_id = 0) const uint sg = 8u;
layout(constant_id = 1) const uint wg = 64u;
layout(constant_id = 2) const uint tm = 4u;
layout(constant_id = 3) const uint tn = 16u;
layout(constant_id = 4) const uint gx = 4u;
layout(constant_id = 5) const uint gy = 8u;
layout(constant_id = 6) const uint gn = 1u;
layout(constant_id = 7) const uint gc = 1u;
layout(local_size_x_id = 1) in;

layout(binding = 0) uniform textureBuffer X;
layout(binding = 1) uniform textureBuffer Dpre;
layout(binding = 2) writeonly buffer Partials { float partials[]; };

#include "gemm_params.glsl"

const uint TU = GEMM_TU;
const uint S = GEMM_S;
const uint PX = GEMM_PHASED != 0 ? 2u : 1u;
const uint PY = PX;
const uint TAPS = TU * TU;
const uint TW = gx * tm;
const uint NA = (tm - 1u) * S + TU + PX - 1u;
const uint CW = sg * gc;
const uint NW = tn * gn;
// A lane's Dpre of one output channel at one step: PX*tm values, in vec4s.
const uint DV = PX * tm / 4u;

void main() {
    uint lid = gl_LocalInvocationID.x;
    uint lane = lid % sg;
    uint sub = lid / sg;
    uint sc = sub % gc;
    uint sn = sub / gc % gn;
    uint py = sub / gc / gn;
    uint cin = pc.in_channels;
    uint cblocks = (cin + CW - 1u) / CW;
    uint c_base = gl_WorkGroupID.x % cblocks * CW;
    uint n_base = gl_WorkGroupID.x / cblocks * NW;
    uint cl = sc * sg + lane;
    uint c = c_base + cl;

    uint npy = (pc.out_height + PY - 1u) / PY;
    uint npx = (pc.out_width + PX - 1u) / PX;
    uint band0 = gl_WorkGroupID.y * pc.n_blocks;
    uint band1 = min(npy, band0 + pc.n_blocks);
    int origin = GEMM_PHASED != 0 ? -1 : pc.origin;
    uint row_shift = GEMM_PHASED != 0 ? 1u - py : 0u;
    int ih = int(pc.in_height);
    int iw = int(pc.in_width);
    bool channel_ok = c < cin;
    int plane_start = int(pc.x_offset + min(c, cin - 1u) * pc.in_height * pc.in_width);
    // Dpre rows in vec4s.
    uint w4 = (pc.out_width + 3u) / 4u;

    float acc[PX * TAPS * tn];
    [[unroll]] for (uint i = 0u; i < PX * TAPS * tn; ++i) {
        acc[i] = 0.0;
    }
    for (uint a0 = band0; a0 < band1; a0 += gy) {
        for (uint b0 = 0u; b0 < npx; b0 += TW) {
            for (uint ly = 0u; ly < gy; ++ly) {
                uint a = a0 + ly;
                uint qy = a * PY + PY - 1u - py;
                bool step_rows_ok = a < band1 && qy < pc.out_height;
                for (uint g = 0u; g < gx; ++g) {
                    int ix0 = int(b0 + g * tm) * int(S) + origin;
                    float seg[TU * NA];
                    [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
                        int iy = int(a) * int(S) + origin + int(row_shift + uy);
                        bool row_ok = channel_ok && iy >= 0 && iy < ih;
                        int row = plane_start + iy * iw + ix0;
                        [[unroll]] for (uint i = 0u; i < NA; ++i) {
                            // Plain symbols on both sides of ?:, so that glslang emits OpSelect.
                            bool ok = row_ok && ix0 + int(i) >= 0 && ix0 + int(i) < iw;
                            int inside = row + int(i);
                            int at = ok ? inside : 0;
                            float value = texelFetch(X, at).x;
                            float zero = 0.0;
                            seg[uy * NA + i] = ok ? value : zero;
                        }
                    }
                    // Output columns PX*(b0 + g*tm) .. + PX*tm of row qy: DV aligned texels.
                    uint col4 = PX * (b0 + g * tm) / 4u;
                    [[unroll]] for (uint j = 0u; j < tn; ++j) {
                        uint n = n_base + sn * tn + j;
                        vec4 d4[DV];
                        [[unroll]] for (uint v = 0u; v < DV; ++v) {
                            bool ok = step_rows_ok && n < pc.out_channels && col4 + v < w4;
                            int inside = int(pc.out_offset + (n * pc.out_height + qy) * w4 + col4 + v);
                            int at = ok ? inside : 0;
                            vec4 value = texelFetch(Dpre, at);
                            vec4 zero = vec4(0.0);
                            d4[v] = ok ? value : zero;
                        }
                        [[unroll]] for (uint m = 0u; m < tm; ++m) {
                            [[unroll]] for (uint px = 0u; px < PX; ++px) {
                                uint dc = PX * m + PX - 1u - px;
                                float d = d4[dc / 4u][dc % 4u];
                                uint col_shift = GEMM_PHASED != 0 ? 1u - px : 0u;
                                [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
                                    [[unroll]] for (uint ux = 0u; ux < TU; ++ux) {
                                        uint at = ((px * TU + uy) * TU + ux) * tn + j;
                                        acc[at] = fma(seg[uy * NA + m * S + col_shift + ux], d, acc[at]);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }

    if (!channel_ok) {
        return;
    }
    uint k = pc.ksize;
    uint base = gl_WorkGroupID.y * pc.count + c * pc.weight_stride_in;
    [[unroll]] for (uint px = 0u; px < PX; ++px) {
        [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
            [[unroll]] for (uint ux = 0u; ux < TU; ++ux) {
                uint ky = GEMM_PHASED != 0 ? py + 2u * (TU - 1u - uy) : uy;
                uint kx = GEMM_PHASED != 0 ? px + 2u * (TU - 1u - ux) : ux;
                if (ky < k && kx < k) {
                    [[unroll]] for (uint j = 0u; j < tn; ++j) {
                        uint n = n_base + sn * tn + j;
                        if (n < pc.out_channels) {
                            partials[base + n * pc.weight_stride_out + ky * k + kx] = acc[((px * TU + uy) * TU + ux) * tn + j];
                        }
                    }
                }
            }
        }
    }
}
