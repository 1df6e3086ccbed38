#version 450
// Weight-normalized linear layer, v [out][in] at weight_offset, scale g[o]/||v|| in WnState.
// LINEAR_PASS 1 (forward): out[o] = act(scale[o] * sum_i v[o,i] x[i] + bias[o]). A workgroup
//   owns 32 rows, 8 invocations per row striding along i (reads of v contiguous per row), x
//   staged through shared memory; the 8 partial sums are added in a fixed order.
// LINEAR_PASS 2 (input adjoint, split over outputs): Partials[chunk][i] = sum over the chunk's
//   outputs o of v[o,i] scale[o] dpre[o], dpre = d_y * LeakyReLU'(y). A workgroup owns 64
//   inputs x 4 output lanes (reads of v coalesced along i); dpre*scale staged.
// LINEAR_PASS 4 (input adjoint, reduce): out[i] (+)= sum over chunks of Partials[chunk][i].
// LINEAR_PASS 3 (weight gradient): Partials[o*in + i] = dpre[o] x[i] (one chunk: nothing to
//   reduce over pixels); grid in / 64 x (out / 4, at most 256), an invocation per (o, i) with o
//   strided by the grid (no integer division per element).
// `chunks` = the number of output chunks in passes 2 and 4.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#if LINEAR_PASS == 1
layout(binding = 0) readonly buffer In { float in_values[]; };
layout(binding = 1) readonly buffer Params { float param_values[]; };
layout(binding = 2) readonly buffer WnState { float wn_state[]; };
layout(binding = 3) writeonly buffer Out { float out_values[]; };
#elif LINEAR_PASS == 2
layout(binding = 0) readonly buffer In { float in_values[]; };
layout(binding = 1) readonly buffer InAct { float in_act[]; };
layout(binding = 2) readonly buffer Params { float param_values[]; };
layout(binding = 3) readonly buffer WnState { float wn_state[]; };
layout(binding = 4) writeonly buffer Partials { float partials[]; };
#elif LINEAR_PASS == 3
layout(binding = 0) readonly buffer In { float in_values[]; };
layout(binding = 1) readonly buffer InAct { float in_act[]; };
layout(binding = 2) readonly buffer X { float x_values[]; };
layout(binding = 3) writeonly buffer Partials { float partials[]; };
#else
layout(binding = 0) readonly buffer Partials { float partials[]; };
layout(binding = 1) buffer Out { float out_values[]; };
#endif

#include "nn_params.glsl"

#define ROWS 32u
#define ROW_LANES 8u
#define INPUTS 64u
#define OUT_LANES 4u

#if LINEAR_PASS == 1 || LINEAR_PASS == 2
shared float staged[LOCAL_SIZE_X];
shared float lanes[LOCAL_SIZE_X];
#endif

void main() {
    uint lid = gl_LocalInvocationID.x;
    uint n_in = pc.in_channels;
    uint n_out = pc.out_channels;
#if LINEAR_PASS == 1
    uint o = linear_workgroup_id() * ROWS + lid / ROW_LANES;
    uint lane = lid % ROW_LANES;
    float acc = 0.0;
    for (uint i0 = 0u; i0 < n_in; i0 += LOCAL_SIZE_X) {
        barrier();
        staged[lid] = i0 + lid < n_in ? in_values[pc.in_offset + i0 + lid] : 0.0;
        barrier();
        if (o < n_out) {
            uint m = min(LOCAL_SIZE_X, n_in - i0);
            for (uint j = lane; j < m; j += ROW_LANES) {
                acc += param_values[pc.weight_offset + o * n_in + i0 + j] * staged[j];
            }
        }
    }
    lanes[lid] = acc;
    barrier();
    if (lane == 0u && o < n_out) {
        float sum = 0.0;
        for (uint l = 0u; l < ROW_LANES; ++l) {
            sum += lanes[lid + l];
        }
        float value = sum * wn_state[pc.state_offset + STATE_SCALE + o] + param_values[pc.bias_offset + o];
        if ((pc.flags & FLAG_ACTIVATE) != 0u && value < 0.0) {
            value *= pc.slope;
        }
        out_values[pc.out_offset + o] = value;
    }
#elif LINEAR_PASS == 2
    uint i = gl_WorkGroupID.x * INPUTS + lid % INPUTS;
    uint lane = lid / INPUTS;
    uint per_chunk = (n_out + pc.chunks - 1u) / pc.chunks;
    uint o_begin = gl_WorkGroupID.y * per_chunk;
    uint o_end = min(o_begin + per_chunk, n_out);
    float acc = 0.0;
    for (uint o0 = o_begin; o0 < o_end; o0 += LOCAL_SIZE_X) {
        barrier();
        uint o = o0 + lid;
        staged[lid] = o < o_end ? in_values[pc.in_offset + o] * leaky_derivative(in_act[pc.act_offset + o]) * wn_state[pc.state_offset + STATE_SCALE + o] : 0.0;
        barrier();
        if (i < n_in) {
            uint m = min(LOCAL_SIZE_X, o_end - o0);
            for (uint j = lane; j < m; j += OUT_LANES) {
                acc += param_values[pc.weight_offset + (o0 + j) * n_in + i] * staged[j];
            }
        }
    }
    lanes[lid] = acc;
    barrier();
    if (lane == 0u && i < n_in) {
        float sum = 0.0;
        for (uint l = 0u; l < OUT_LANES; ++l) {
            sum += lanes[lid + l * INPUTS];
        }
        partials[gl_WorkGroupID.y * n_in + i] = sum;
    }
#elif LINEAR_PASS == 3
    uint i = gl_WorkGroupID.x * 64u + lid % 64u;
    if (i < n_in) {
        float x = x_values[pc.x_offset + i];
        for (uint o = gl_WorkGroupID.y * 4u + lid / 64u; o < n_out; o += gl_NumWorkGroups.y * 4u) {
            float d = in_values[pc.in_offset + o] * leaky_derivative(in_act[pc.act_offset + o]);
            partials[o * n_in + i] = d * x;
        }
    }
#else
    uint i = linear_invocation_id();
    if (i < n_in) {
        float sum = 0.0;
        for (uint c = 0u; c < pc.chunks; ++c) {
            sum += partials[c * n_in + i];
        }
        if ((pc.flags & FLAG_ACCUMULATE) != 0u) {
            out_values[pc.out_offset + i] += sum;
        } else {
            out_values[pc.out_offset + i] = sum;
        }
    }
#endif
}
