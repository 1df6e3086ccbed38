#version 450
// Packs a convolution's weights for gemm_conv.comp: one float per invocation of
//   Packed[phase][nb][c][uy][ux][j] = v[n*so + c*si + ky*K + kx] * scale,   n = nb*TN + j,
// zero where n >= out_channels (block padding) or the tap (ky, kx) does not exist. The tap of
// a patch offset u along an axis depends on the map (pack mode): correlation k = u; flipped
// correlation (the adjoint of a stride-1 conv) k = K-1-u; stride-2 phases k = phase + 2*(TU-1-u)
// with TU = ceil(K/2). scale = g/||v|| of n (FLAG_SCALE_OUT), of c (FLAG_SCALE_IN), or 1.
// count = phases * n_blocks * TN * in_channels * TU^2 floats from packed_offset*4; `chunks`
// carries TN.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Params { float param_values[]; };
layout(binding = 1) readonly buffer WnState { float wn_state[]; };
layout(binding = 2) writeonly buffer Packed { float packed[]; };

#include "gemm_params.glsl"

void main() {
    uint e = linear_invocation_id();
    if (e >= pc.count) {
        return;
    }
    uint mode = (pc.flags >> PACK_MODE_SHIFT) & 3u;
    uint k = pc.ksize;
    uint tu = mode == PACK_PHASE ? (k + 1u) / 2u : k;
    uint tn = pc.chunks;
    uint j = e % tn;
    uint r = e / tn;
    uint ux = r % tu;
    r /= tu;
    uint uy = r % tu;
    r /= tu;
    uint c = r % pc.in_channels;
    r /= pc.in_channels;
    uint nb = r % pc.n_blocks;
    uint phase = r / pc.n_blocks;
    uint n = nb * tn + j;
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
    if (n < pc.out_channels && ky < k && kx < k) {
        w = param_values[pc.weight_offset + n * pc.weight_stride_out + c * pc.weight_stride_in + ky * k + kx];
        if ((pc.flags & FLAG_SCALE_OUT) != 0u) {
            w *= wn_state[pc.scale_offset + GEMM_STATE_SCALE + n];
        } else if ((pc.flags & FLAG_SCALE_IN) != 0u) {
            w *= wn_state[pc.scale_offset + GEMM_STATE_SCALE + c];
        }
    }
    packed[pc.packed_offset * 4u + e] = w;
}
