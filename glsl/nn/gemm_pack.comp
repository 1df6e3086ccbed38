#version 450
// Packs a convolution's weights for gemm_conv.comp:
//   Packed[y phase][nb][c][x phase][uy][ux][j] = v[n*so + c*si + ky*K + kx] * scale,
// n = nb*TN + j (one phase, x and y phase 0, for correlations),
// zero where n >= out_channels (block padding) or the tap (ky, kx) does not exist. The tap of
// a patch offset u along an axis depends on the map (pack mode): correlation k = u; flipped
// correlation (the adjoint of a stride-1 conv) k = K-1-u; stride-2 phases k = phase + 2*(TU-1-u)
// with TU = ceil(K/2). scale = g/||v|| of n (FLAG_SCALE_OUT), of c (FLAG_SCALE_IN), or 1.
// One invocation per (j, c, phase): workgroups of 8 input channels x 32 lanes (x = c / 8,
// y = phase) walking the channel blocks and taps, so no index needs a division per element (a
// CPU driver scalarizes integer division) and a workgroup does a few thousand elements.
// `chunks` carries TN (<= 32).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;

layout(binding = 0) readonly buffer Params { float param_values[]; };
layout(binding = 1) readonly buffer WnState { float wn_state[]; };
layout(binding = 2) writeonly buffer Packed { float packed[]; };

#include "gemm_params.glsl"

void main() {
    uint j = gl_LocalInvocationID.x % 32u;
    uint c = gl_WorkGroupID.x * 8u + gl_LocalInvocationID.x / 32u;
    uint tn = pc.chunks;
    if (j >= tn || c >= pc.in_channels) {
        return;
    }
    uint phase = gl_WorkGroupID.y;
    uint mode = (pc.flags >> PACK_MODE_SHIFT) & 3u;
    uint k = pc.ksize;
    uint tu = mode == PACK_PHASE ? (k + 1u) / 2u : k;
    float scale_in = (pc.flags & FLAG_SCALE_IN) != 0u ? wn_state[pc.scale_offset + GEMM_STATE_SCALE + c] : 1.0;
    for (uint nb = 0u; nb < pc.n_blocks; ++nb) {
        uint n = nb * tn + j;
        bool real = n < pc.out_channels;
        float scale = scale_in;
        if (real && (pc.flags & FLAG_SCALE_OUT) != 0u) {
            scale = wn_state[pc.scale_offset + GEMM_STATE_SCALE + n];
        }
        uint src = pc.weight_offset + n * pc.weight_stride_out + c * pc.weight_stride_in;
        // Layout [y phase][nb][c][x phase][uy][ux][j]: gemm_conv.comp reads both x phases of a
        // channel as one block.
        uint px_count = mode == PACK_PHASE ? 2u : 1u;
        uint block = ((phase / 2u * pc.n_blocks + nb) * pc.in_channels + c) * px_count + phase % 2u;
        uint dst = pc.packed_offset * 4u + block * tu * tu * tn + j;
        for (uint uy = 0u; uy < tu; ++uy) {
            for (uint ux = 0u; ux < tu; ++ux) {
                uint ky = uy;
                uint kx = ux;
                if (mode == PACK_FLIP) {
                    ky = k - 1u - uy;
                    kx = k - 1u - ux;
                } else if (mode == PACK_PHASE) {
                    ky = phase / 2u + 2u * (tu - 1u - uy);
                    kx = phase % 2u + 2u * (tu - 1u - ux);
                }
                float w = 0.0;
                if (real && ky < k && kx < k) {
                    w = param_values[src + ky * k + kx] * scale;
                }
                packed[dst + (uy * tu + ux) * tn] = w;
            }
        }
    }
}
