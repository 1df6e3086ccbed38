#version 450
// Weight-normalized linear layer, v [out][in] at weight_offset, scale g[o]/||v|| in WnState.
// LINEAR_PASS 1 (forward): out[o] = act(scale[o] * sum_i v[o,i] x[i] + bias[o]), one output per
//   invocation, x staged through shared memory in blocks of 256.
// LINEAR_PASS 2 (input adjoint): out[i] (+)= sum_o v[o,i] scale[o] dpre[o], dpre = d_y *
//   LeakyReLU'(y), one input per invocation (reads of v coalesced along i), dpre staged.
// LINEAR_PASS 3 (weight gradient): Partials[o*in + i] = dpre[o] x[i] (one chunk: nothing to
//   reduce over pixels).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer In { float in_values[]; };
#if LINEAR_PASS == 1
layout(binding = 1) readonly buffer Params { float param_values[]; };
layout(binding = 2) readonly buffer WnState { float wn_state[]; };
layout(binding = 3) writeonly buffer Out { float out_values[]; };
#elif LINEAR_PASS == 2
layout(binding = 1) readonly buffer InAct { float in_act[]; };
layout(binding = 2) readonly buffer Params { float param_values[]; };
layout(binding = 3) readonly buffer WnState { float wn_state[]; };
layout(binding = 4) buffer Out { float out_values[]; };
#else
layout(binding = 1) readonly buffer InAct { float in_act[]; };
layout(binding = 2) readonly buffer X { float x_values[]; };
layout(binding = 3) writeonly buffer Partials { float partials[]; };
#endif

#include "nn_params.glsl"

#if LINEAR_PASS != 3
shared float staged[LOCAL_SIZE_X];
#endif

void main() {
    uint lid = gl_LocalInvocationID.x;
    uint n_in = pc.in_channels;
    uint n_out = pc.out_channels;
#if LINEAR_PASS == 1
    uint o = linear_invocation_id();
    float acc = 0.0;
    for (uint i0 = 0u; i0 < n_in; i0 += LOCAL_SIZE_X) {
        barrier();
        staged[lid] = i0 + lid < n_in ? in_values[pc.in_offset + i0 + lid] : 0.0;
        barrier();
        if (o < n_out) {
            uint m = min(LOCAL_SIZE_X, n_in - i0);
            for (uint j = 0u; j < m; ++j) {
                acc += param_values[pc.weight_offset + o * n_in + i0 + j] * staged[j];
            }
        }
    }
    if (o < n_out) {
        float value = acc * wn_state[pc.state_offset + 1u + o] + param_values[pc.bias_offset + o];
        if ((pc.flags & FLAG_ACTIVATE) != 0u && value < 0.0) {
            value *= pc.slope;
        }
        out_values[pc.out_offset + o] = value;
    }
#elif LINEAR_PASS == 2
    uint i = linear_invocation_id();
    float acc = 0.0;
    for (uint o0 = 0u; o0 < n_out; o0 += LOCAL_SIZE_X) {
        barrier();
        uint o = o0 + lid;
        staged[lid] = o < n_out ? in_values[pc.in_offset + o] * leaky_derivative(in_act[pc.act_offset + o]) * wn_state[pc.state_offset + 1u + o] : 0.0;
        barrier();
        if (i < n_in) {
            uint m = min(LOCAL_SIZE_X, n_out - o0);
            for (uint j = 0u; j < m; ++j) {
                acc += param_values[pc.weight_offset + (o0 + j) * n_in + i] * staged[j];
            }
        }
    }
    if (i < n_in) {
        if ((pc.flags & FLAG_ACCUMULATE) != 0u) {
            out_values[pc.out_offset + i] += acc;
        } else {
            out_values[pc.out_offset + i] = acc;
        }
    }
#else
    uint e = linear_invocation_id();
    if (e < n_in * n_out) {
        uint o = e / n_in;
        uint i = e % n_in;
        float d = in_values[pc.in_offset + o] * leaky_derivative(in_act[pc.act_offset + o]);
        partials[e] = d * x_values[pc.x_offset + i];
    }
#endif
}
