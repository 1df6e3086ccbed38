#version 450
// Weight gradient of the 3x3 conv (stride 1, 2) and of the 4x4/2/1 transposed conv as a tiled
// matrix product over pixels, in partial sums per pixel chunk (no atomics: deterministic):
//   Partials[chunk][n*so + c*si + tap] = sum over the chunk's outputs q of
//       dpre[n, q] * x[c, p(q, u)],   dpre = d_y * act'(y),
// with the layer's forward map in the correlation form of gemm_conv.comp (GEMM_PHASED, the
// transposed conv: output 2a + 1 - phase reads a - phase + u, tap k = phase + 2*(TU-1-u)).
// M = input channels c (one per lane), N = output channels n (tn per invocation), K = pixels.
//
// A workgroup owns sg*gc input channels x tn*gn output channels (x both y phases when phased)
// x one chunk: a band of n_blocks position rows, all columns. It walks the band in tiles of gy
// rows x gx*tm columns; per tile row and group of tm positions each lane loads its channel's row
// segments and reads the tn x tm (x both x phases) dpre block at addresses that are the same
// across the subgroup (a broadcast; no subgroup operation or built-in is used:
// gl_SubgroupID-derived roles read wrong on llvmpipe with 32- and 64-lane subgroups); each lane
// accumulates PX*TU*TU*tn products per position. The chunks are summed in a fixed order
// afterwards (weight_norm.comp's gain pass).
//
// Two load paths, the same tiles, grid, partials and summation order per weight, so their
// results are bitwise equal:
// - staged (default): the input window of the workgroup's channels (once for all phases) and
//   dpre of its output channels (computed here from d_y and y) are staged in shared memory per
//   tile; the row segments are read from there as vec4s.
// - GEMM_FETCH, for devices whose loads run lane by lane (CPU drivers; see gemm_conv.comp for why:
//   llvmpipe's storage and shared loads run a loop over the lanes, a texel fetch is one gather):
//   nothing is staged. The layer input X is read as R32_SFLOAT texels (one input channel per
//   lane, as staged); the pre-activation gradient is read from Dpre, written beforehand by
//   gemm_dpre.comp with rows padded to 4 columns, as R32G32B32A32_SFLOAT texels: 4 positions per
//   fetch, at an address the same across the lanes. Bindings: X and Dpre as texels (bound whole;
//   x_offset counts floats, out_offset — Dpre's start — counts vec4s), Partials as a storage
//   buffer.
#extension GL_EXT_control_flow_attributes : require
#ifdef GEMM_FETCH
#extension GL_EXT_samplerless_texture_functions : require
#endif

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

#ifdef GEMM_FETCH
layout(binding = 0) uniform textureBuffer X;
layout(binding = 1) uniform textureBuffer Dpre;
layout(binding = 2) writeonly buffer Partials { float partials[]; };
#else
layout(binding = 0) readonly buffer In { float d_y[]; };
layout(binding = 1) readonly buffer InAct { float y_values[]; };
layout(binding = 2) readonly buffer X { float x_values[]; };
layout(binding = 3) writeonly buffer Partials { float partials[]; };
#endif

#include "gemm_params.glsl"

const uint TU = GEMM_TU;
const uint S = GEMM_S;
const uint PX = GEMM_PHASED != 0 ? 2u : 1u;
const uint PY = PX;
const uint TAPS = TU * TU;
const uint TW = gx * tm;
#ifdef GEMM_FETCH
// A lane's input row segment: the columns its tm positions (both x phases) read.
const uint NA = (tm - 1u) * S + TU + PX - 1u;
#else
// dpre of one tile row: PX*TW output columns, in vec4s.
const uint DW4 = PX * TW / 4u;
// The staged window: rows and row length in vec4s; a lane's row segment in vec4s.
const uint PH = (gy - 1u) * S + TU + PY - 1u;
const uint PW4 = ((TW - 1u) * S + TU + PX - 1u + 3u) / 4u;
const uint NVA = ((tm - 1u) * S + TU + PX - 1u + 3u) / 4u;
#endif
const uint CW = sg * gc;
const uint NW = tn * gn;
// A lane's dpre of one output channel at one step: PX*tm values, in vec4s.
const uint DV = PX * tm / 4u;

#ifndef GEMM_FETCH
shared vec4 tile_in[CW * PH * PW4];
shared vec4 dtile[NW * PY * gy * DW4];
#endif

void main() {
    uint lid = gl_LocalInvocationID.x;
    // Roles in groups of sg consecutive invocations (sg = the device's subgroup size, wg a
    // multiple of it), so that the dpre addresses are the same across a subgroup where
    // invocations map to subgroups in order (correct in any case: no subgroup operation).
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
#ifdef GEMM_FETCH
    uint c = c_base + cl;
#endif

    // Positions per axis (the union of the phases') of the layer's output grid (out_*); its
    // input grid is in_*.
    uint npy = (pc.out_height + PY - 1u) / PY;
    uint npx = (pc.out_width + PX - 1u) / PX;
    uint band0 = gl_WorkGroupID.y * pc.n_blocks;
    uint band1 = min(npy, band0 + pc.n_blocks);
    int origin = GEMM_PHASED != 0 ? -1 : pc.origin;
    uint row_shift = GEMM_PHASED != 0 ? 1u - py : 0u;
    int ih = int(pc.in_height);
    int iw = int(pc.in_width);
#ifdef GEMM_FETCH
    bool channel_ok = c < cin;
    int plane_start = int(pc.x_offset + min(c, cin - 1u) * pc.in_height * pc.in_width);
    // Dpre rows in vec4s.
    uint w4 = (pc.out_width + 3u) / 4u;
#else
    uint plane = pc.in_height * pc.in_width;
#endif

    float acc[PX * TAPS * tn];
    [[unroll]] for (uint i = 0u; i < PX * TAPS * tn; ++i) {
        acc[i] = 0.0;
    }
    for (uint a0 = band0; a0 < band1; a0 += gy) {
        for (uint b0 = 0u; b0 < npx; b0 += TW) {
#ifdef GEMM_FETCH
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
                                // Output column PX*m + PX-1-px of the step; x phase px reads
                                // input columns from m + 1 - px when phased.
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
#else
            barrier();
            int iy0 = int(a0) * int(S) + origin;
            int ix0 = int(b0) * int(S) + origin;
            for (uint e = lid; e < CW * PH * PW4; e += wg) {
                uint c = c_base + e / (PH * PW4);
                uint r = e % (PH * PW4);
                int iy = iy0 + int(r / PW4);
                int ix = ix0 + int(r % PW4 * 4u);
                vec4 v = vec4(0.0);
                if (c < cin && iy >= 0 && iy < ih) {
                    uint row = pc.x_offset + c * plane + uint(iy) * pc.in_width;
                    [[unroll]] for (int k = 0; k < 4; ++k) {
                        if (ix + k >= 0 && ix + k < iw) {
                            v[k] = x_values[row + uint(ix + k)];
                        }
                    }
                }
                tile_in[e] = v;
            }
            // dtile[n][y phase][row][column]: a row holds output columns PX*b0 .. PX*(b0+TW).
            for (uint e = lid; e < NW * PY * gy * DW4; e += wg) {
                uint n = n_base + e / (PY * gy * DW4);
                uint r = e % (PY * gy * DW4);
                uint ph = r / (gy * DW4);
                uint a = a0 + r % (gy * DW4) / DW4;
                uint qx = PX * b0 + r % DW4 * 4u;
                uint qy = a * PY + PY - 1u - ph;
                vec4 v = vec4(0.0);
                if (n < pc.out_channels && a < band1 && qy < pc.out_height) {
                    uint row = (n * pc.out_height + qy) * pc.out_width;
                    [[unroll]] for (uint k = 0u; k < 4u; ++k) {
                        if (qx + k < pc.out_width) {
                            uint at = row + qx + k;
                            v[k] = d_y[pc.in_offset + at] * act_derivative(y_values[pc.act_offset + at]);
                        }
                    }
                }
                dtile[e] = v;
            }
            barrier();
            for (uint ly = 0u; ly < gy; ++ly) {
                for (uint g = 0u; g < gx; ++g) {
                    vec4 seg[TU * NVA];
                    [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
                        uint row = (cl * PH + ly * S + row_shift + uy) * PW4 + g * tm * S / 4u;
                        [[unroll]] for (uint i = 0u; i < NVA; ++i) {
                            seg[uy * NVA + i] = tile_in[row + i];
                        }
                    }
                    [[unroll]] for (uint j = 0u; j < tn; ++j) {
                        [[unroll]] for (uint m = 0u; m < tm; ++m) {
                            [[unroll]] for (uint px = 0u; px < PX; ++px) {
                                // Output column PX*m + PX-1-px of the step; x phase px reads
                                // window columns from m + 1 - px when phased.
                                uint dc = PX * m + PX - 1u - px;
                                // The same shared address across the subgroup: a broadcast.
                                float d = dtile[(((sn * tn + j) * PY + py) * gy + ly) * DW4 + g * DV + dc / 4u][dc % 4u];
                                uint col_shift = GEMM_PHASED != 0 ? 1u - px : 0u;
                                [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
                                    [[unroll]] for (uint ux = 0u; ux < TU; ++ux) {
                                        uint col = m * S + col_shift + ux;
                                        uint at = ((px * TU + uy) * TU + ux) * tn + j;
                                        acc[at] = fma(seg[uy * NVA + col / 4u][col % 4u], d, acc[at]);
                                    }
                                }
                            }
                        }
                    }
                }
            }
#endif
        }
    }

#ifdef GEMM_FETCH
    if (!channel_ok) {
        return;
    }
#else
    uint c = c_base + cl;
    if (c >= cin) {
        return;
    }
#endif
    uint k = pc.ksize;
    uint base = gl_WorkGroupID.y * pc.count + c * pc.weight_stride_in;
    [[unroll]] for (uint px = 0u; px < PX; ++px) {
        [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
            [[unroll]] for (uint ux = 0u; ux < TU; ++ux) {
                // Phased: y phase py, x phase px, tap k = phase + 2*(TU-1-u).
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
