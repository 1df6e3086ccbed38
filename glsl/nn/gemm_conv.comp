#version 450
// Implicit-GEMM convolution in gather form: the forward pass of the 3x3 conv (stride 1, 2) and
// of the 4x4/2/1 transposed conv, and the input adjoints of both, as one tiled matrix product
//   out[n, q] = sum_{c, u} in[c, p(q, u)] * W[n, c, u]      (M = pixels q, N = channels n,
//                                                            K = input channels c x taps u)
// in correlation form (see engine/src/kernels/nn/gemm/mod.rs): a correlation reads, along each
// axis, inputs a*S + origin + u (u < TU) for output a; a stride-2 transposed map (GEMM_PHASED,
// pad 1) splits into four phases with TU = 2: output 2a + 1 - phase reads a - phase + u, so
// the four phases of position a read inside one 3x3 input window. W is the packed weight
// tensor of gemm_pack.comp, [y phase][n block][c][x phase][uy][ux][tn], zero-padded, with the
// weight-norm scale and the tap walk folded in: no per-element weight bounds or indexing here.
//
// Tiling (specialization constants chosen per device by conv_tiles in gemm/tiles.rs): a workgroup owns
// gy x (gx*tm) positions x ns_blocks*tn channels (x both y phases when phased); an invocation a
// register block of tm consecutive positions of one row (x both x phases) x tn channels.
// Positions past the image compute on zeros and are not stored. No subgroup operation or
// built-in is used (gl_SubgroupID-derived roles read wrong on llvmpipe with 32- and 64-lane
// subgroups).
//
// Two load paths, the same tiles, grid, packed weights, push constants and epilogue, and the same
// summation order per output (input channel, then tap row, then tap column), so their results
// are bitwise equal:
// - staged (default): the K loop walks the input channels in stages of cb: the stage's input
//   window is staged in shared memory once for all phases as vec4s (zero outside the image; an
//   activation derivative applied once here, FLAG_INPUT_GRAD); then per channel each invocation
//   loads its row segments as aligned vec4s (tm is a multiple of 4) and reads the channel's weight
//   block as vec4s at addresses that are the same across the subgroup (subgroup-uniform: one load
//   broadcast to every lane), so one weight load feeds sg lanes x tm FMAs.
// - GEMM_FETCH, for devices whose loads run lane by lane (CPU drivers): the input, the activation
//   and the packed weights are read through uniform texel buffers and nothing is staged in shared
//   memory. On llvmpipe a storage-buffer or shared-memory load is a loop over the lanes with a
//   branch per lane and component (its uniform fast path needs an address it can prove constant,
//   which a loop counter is not), while a texel fetch is one branch-free gather: fetches cost a
//   fraction of what the staged loads cost, and no barrier splits the kernel into coroutines.
//   GEMM_INPUT_GRAD (a variant, not the flag: llvmpipe runs both sides of a branch) multiplies
//   the input by the activation derivative read from InAct. Bindings: In and InAct as R32_SFLOAT
//   texels (bound whole; in_offset / act_offset count floats), Packed as R32G32B32A32_SFLOAT
//   texels (packed_offset counts vec4s), Params and Out as storage buffers. Input reads outside
//   the image are zero (the index is replaced by a valid one and the value selected away, so a
//   NaN at that valid index cannot leak into padding).
#extension GL_EXT_control_flow_attributes : require
#ifdef GEMM_FETCH
#extension GL_EXT_samplerless_texture_functions : require
#endif

#if !defined(GEMM_TU) || !defined(GEMM_S) || !defined(GEMM_PHASED)
#error "define GEMM_TU (taps per axis), GEMM_S (input stride) and GEMM_PHASED (0 or 1)"
#endif
#if defined(GEMM_FETCH) && !defined(GEMM_INPUT_GRAD)
#error "GEMM_FETCH: define GEMM_INPUT_GRAD (0 or 1)"
#endif

layout(constant_id = 0) const uint sg = 8u;
layout(constant_id = 1) const uint wg = 64u;
layout(constant_id = 2) const uint tm = 4u;
layout(constant_id = 3) const uint tn = 32u;
layout(constant_id = 4) const uint gx = 8u;
layout(constant_id = 5) const uint gy = 8u;
layout(constant_id = 6) const uint ns_blocks = 1u;
// The shared-memory stage depth (GEMM_FETCH stages nothing).
layout(constant_id = 7) const uint cb = 8u;
layout(local_size_x_id = 1) in;

#ifdef GEMM_FETCH
layout(binding = 0) uniform textureBuffer In;
layout(binding = 1) uniform textureBuffer InAct;
layout(binding = 2) uniform textureBuffer Packed;
#else
layout(binding = 0) readonly buffer In { float in_values[]; };
layout(binding = 1) readonly buffer InAct { float in_act[]; };
layout(binding = 2) readonly buffer Packed { vec4 packed[]; };
#endif
layout(binding = 3) readonly buffer Params { float param_values[]; };
layout(binding = 4) buffer Out { float out_values[]; };

#include "gemm_params.glsl"

const uint TU = GEMM_TU;
const uint S = GEMM_S;
// Phases along x inside an invocation and along y across a workgroup's subgroups.
const uint PX = GEMM_PHASED != 0 ? 2u : 1u;
const uint PY = PX;
const uint TAPS = TU * TU;
const uint TW = gx * tm;
#ifdef GEMM_FETCH
// A lane's input row segment: the columns its tm positions (both x phases) read.
const uint NA = (tm - 1u) * S + TU + PX - 1u;
#else
// The staged window: rows and row length in vec4s; a lane's row segment in vec4s.
const uint PH = (gy - 1u) * S + TU + PY - 1u;
const uint PW4 = ((TW - 1u) * S + TU + PX - 1u + 3u) / 4u;
const uint NVA = ((tm - 1u) * S + TU + PX - 1u + 3u) / 4u;
#endif
// A channel's weight block (both x phases) in vec4s.
const uint NVB = PX * TAPS * tn / 4u;
const uint GROUPS_PER_BLOCK = gx * gy / sg;

#ifndef GEMM_FETCH
shared vec4 tile_in[cb * PH * PW4];
#endif

void main() {
    uint lid = gl_LocalInvocationID.x;
    // Roles in groups of sg consecutive invocations (sg = the device's subgroup size, wg a
    // multiple of it), so that the weight addresses are the same across a subgroup where
    // invocations map to subgroups in order (correct in any case: no subgroup operation).
    uint lane = lid % sg;
    uint sub = lid / sg;
    uint pix = (sub % GROUPS_PER_BLOCK) * sg + lane;
    uint ns = sub / GROUPS_PER_BLOCK % ns_blocks;
    uint py = sub / GROUPS_PER_BLOCK / ns_blocks;
    uint ly = pix / gx;
    uint lx = pix % gx;

    // Positions per axis (the union of the phases').
    uint npy = (pc.out_height + PY - 1u) / PY;
    uint npx = (pc.out_width + PX - 1u) / PX;
    uint tiles_x = (npx + TW - 1u) / TW;
    int a0 = int(gl_WorkGroupID.x / tiles_x * gy);
    int b0 = int(gl_WorkGroupID.x % tiles_x * TW);
    int origin = GEMM_PHASED != 0 ? -1 : pc.origin;
#ifdef GEMM_FETCH
    // The first input row and column this lane reads (phased: y phase py from row ly + 1 - py).
    uint row_shift = GEMM_PHASED != 0 ? 1u - py : 0u;
    int iy0 = (a0 + int(ly)) * int(S) + origin + int(row_shift);
    int ix0 = (b0 + int(lx * tm)) * int(S) + origin;
#else
    // Where the window starts; phased: y phase py reads window rows from ly + 1 - py.
    int iy0 = a0 * int(S) + origin;
    int ix0 = b0 * int(S) + origin;
    uint row_shift = GEMM_PHASED != 0 ? 1u - py : 0u;
#endif
    uint nb = gl_WorkGroupID.y * ns_blocks + ns;
    int ih = int(pc.in_height);
    int iw = int(pc.in_width);
    uint cin = pc.in_channels;
    uint plane = pc.in_height * pc.in_width;
#ifdef GEMM_FETCH
    int block0 = int(pc.packed_offset + (py * pc.n_blocks + nb) * cin * NVB);

    // Column validity of the segment, the same for every row and channel.
    bool col_ok[NA];
    [[unroll]] for (uint i = 0u; i < NA; ++i) {
        col_ok[i] = ix0 + int(i) >= 0 && ix0 + int(i) < iw;
    }
#else
    bool input_grad = (pc.flags & FLAG_INPUT_GRAD) != 0u;
    uint block0 = pc.packed_offset + (py * pc.n_blocks + nb) * cin * NVB;
#endif

    float acc[PX * tm * tn];
    [[unroll]] for (uint i = 0u; i < PX * tm * tn; ++i) {
        acc[i] = 0.0;
    }
#ifdef GEMM_FETCH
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
#else
    for (uint c0 = 0u; c0 < cin; c0 += cb) {
        barrier();
        for (uint e = lid; e < cb * PH * PW4; e += wg) {
            uint cl = e / (PH * PW4);
            uint r = e % (PH * PW4);
            int iy = iy0 + int(r / PW4);
            int ix = ix0 + int(r % PW4 * 4u);
            uint c = c0 + cl;
            vec4 v = vec4(0.0);
            if (c < cin && iy >= 0 && iy < ih) {
                uint row = c * plane + uint(iy) * pc.in_width;
                [[unroll]] for (int k = 0; k < 4; ++k) {
                    if (ix + k >= 0 && ix + k < iw) {
                        uint at = row + uint(ix + k);
                        float value = in_values[pc.in_offset + at];
                        if (input_grad) {
                            value *= act_derivative(in_act[pc.act_offset + at]);
                        }
                        v[k] = value;
                    }
                }
            }
            tile_in[e] = v;
        }
        barrier();
        uint cn = min(cb, cin - c0);
        for (uint cl = 0u; cl < cn; ++cl) {
            uint block = block0 + (c0 + cl) * NVB;
            [[unroll]] for (uint uy = 0u; uy < TU; ++uy) {
                uint row = (cl * PH + ly * S + row_shift + uy) * PW4 + lx * tm * S / 4u;
                vec4 seg[NVA];
                [[unroll]] for (uint i = 0u; i < NVA; ++i) {
                    seg[i] = tile_in[row + i];
                }
                [[unroll]] for (uint px = 0u; px < PX; ++px) {
                    // Phased: x phase px reads window columns from m + 1 - px.
                    uint col_shift = GEMM_PHASED != 0 ? 1u - px : 0u;
                    [[unroll]] for (uint ux = 0u; ux < TU; ++ux) {
                        [[unroll]] for (uint j4 = 0u; j4 < tn / 4u; ++j4) {
                            // The same address across the subgroup: one vec4 load, broadcast.
                            vec4 w = packed[block + ((px * TU + uy) * TU + ux) * (tn / 4u) + j4];
                            [[unroll]] for (uint jj = 0u; jj < 4u; ++jj) {
                                [[unroll]] for (uint m = 0u; m < tm; ++m) {
                                    uint col = m * S + col_shift + ux;
                                    uint at = (px * tm + m) * tn + j4 * 4u + jj;
                                    acc[at] = fma(seg[col / 4u][col % 4u], w[jj], acc[at]);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
#endif

    // Output (y phase py, x phase px) of position (a, b): (a*PY + PY-1-py, b*PX + PX-1-px).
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
