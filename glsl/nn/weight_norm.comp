#version 450
// Weight normalization w = g[o] v / ||v||_F (norm over the whole tensor) and its adjoint; bias
// gradients. All reductions are workgroup tree reductions in a fixed order (deterministic; no
// subgroup operations, so any subgroup size works). WnState layout: see nn_params.glsl.
// The elements of output channel o are e = o*so + i*si + t for input channels i < in_channels
// and taps t < kk; passes 3 and 4 walk them by (o, i, t) so no index needs an integer division
// (a CPU driver scalarizes those).
// WN_PASS 1: `chunks` (<= NORM_PARTS) partial sums of v^2.   (grid: chunks)
// WN_PASS 2: ||v||^2 (sum of the chunks partials) and scale[o] = g[o]/||v||.   (grid: 1)
// WN_PASS 3: G = sum over chunks of Partials, stored back in chunk 0; d_g[o] = sum G v / ||v||.
//            (grid: out_channels, or out_channels / 256 with FLAG_THREAD_PER_CHANNEL)
// WN_PASS 6: S = sum_o g[o] d_g[o] into WnState.      (grid: 1)
// WN_PASS 4: d_v = scale[o] G - v S / ||v||^2.   (grid: in_channels / 64 x (out_channels / 4,
//            at most 256): an invocation per (o, i), o strided by the grid)
// WN_PASS 5: d_bias = sum over pixels of dpre (tied, grid: out_channels) or dpre itself
//            (untied, grid: count / 256), dpre = d_y * LeakyReLU'(y); FLAG_THREAD_PER_CHANNEL as
//            in pass 3.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#if WN_PASS == 1
layout(binding = 0) readonly buffer Params { float param_values[]; };
layout(binding = 1) writeonly buffer WnState { float wn_state[]; };
#elif WN_PASS == 2
layout(binding = 0) readonly buffer Params { float param_values[]; };
layout(binding = 1) buffer WnState { float wn_state[]; };
#elif WN_PASS == 3
layout(binding = 0) readonly buffer Params { float param_values[]; };
layout(binding = 1) readonly buffer WnState { float wn_state[]; };
layout(binding = 2) buffer Partials { float partials[]; };
layout(binding = 3) writeonly buffer Grads { float grads[]; };
#elif WN_PASS == 4
layout(binding = 0) readonly buffer Params { float param_values[]; };
layout(binding = 1) readonly buffer WnState { float wn_state[]; };
layout(binding = 2) readonly buffer Partials { float partials[]; };
layout(binding = 3) writeonly buffer Grads { float grads[]; };
#elif WN_PASS == 6
layout(binding = 0) readonly buffer Params { float param_values[]; };
layout(binding = 1) buffer WnState { float wn_state[]; };
layout(binding = 2) readonly buffer Grads { float grads[]; };
#else
layout(binding = 0) readonly buffer In { float d_y[]; };
layout(binding = 1) readonly buffer InAct { float y_values[]; };
layout(binding = 2) writeonly buffer Grads { float grads[]; };
#endif

#include "nn_params.glsl"

shared float reduction[LOCAL_SIZE_X];

float workgroup_sum(float value) {
    uint lid = gl_LocalInvocationID.x;
    barrier();
    reduction[lid] = value;
    barrier();
    for (uint half_size = LOCAL_SIZE_X / 2u; half_size > 0u; half_size /= 2u) {
        if (lid < half_size) {
            reduction[lid] += reduction[lid + half_size];
        }
        barrier();
    }
    return reduction[0];
}

void main() {
    uint lid = gl_LocalInvocationID.x;
    uint kk = pc.ksize * pc.ksize;
#if WN_PASS == 1
    float acc = 0.0;
    for (uint e = gl_WorkGroupID.x * LOCAL_SIZE_X + lid; e < pc.count; e += pc.chunks * LOCAL_SIZE_X) {
        float v = param_values[pc.weight_offset + e];
        acc += v * v;
    }
    float total = workgroup_sum(acc);
    if (lid == 0u) {
        wn_state[pc.state_offset + STATE_SCALE + pc.out_channels + gl_WorkGroupID.x] = total;
    }
#elif WN_PASS == 2
    float acc = 0.0;
    for (uint p = lid; p < pc.chunks; p += LOCAL_SIZE_X) {
        acc += wn_state[pc.state_offset + STATE_SCALE + pc.out_channels + p];
    }
    float norm2 = workgroup_sum(acc);
    float inv_norm = inversesqrt(norm2);
    for (uint o = lid; o < pc.out_channels; o += LOCAL_SIZE_X) {
        wn_state[pc.state_offset + STATE_SCALE + o] = param_values[pc.gain_offset + o] * inv_norm;
    }
    if (lid == 0u) {
        wn_state[pc.state_offset + STATE_NORM2] = norm2;
    }
#elif WN_PASS == 3
    // FLAG_THREAD_PER_CHANNEL: one invocation per channel sums its elements serially (few
    // elements per channel, many channels); otherwise one workgroup per channel.
    bool per_thread = (pc.flags & FLAG_THREAD_PER_CHANNEL) != 0u;
    uint o = per_thread ? linear_invocation_id() : gl_WorkGroupID.x;
    float acc = 0.0;
    for (uint i = per_thread ? 0u : lid; o < pc.out_channels && i < pc.in_channels; i += per_thread ? 1u : LOCAL_SIZE_X) {
        for (uint t = 0u; t < kk; ++t) {
            uint e = o * pc.weight_stride_out + i * pc.weight_stride_in + t;
            float g = 0.0;
            for (uint c = 0u; c < pc.chunks; ++c) {
                g += partials[c * pc.count + e];
            }
            partials[e] = g;
            acc += g * param_values[pc.weight_offset + e];
        }
    }
    float total = per_thread ? acc : workgroup_sum(acc);
    if ((per_thread || lid == 0u) && o < pc.out_channels) {
        grads[pc.gain_offset + o] = total * inversesqrt(wn_state[pc.state_offset + STATE_NORM2]);
    }
#elif WN_PASS == 6
    float acc = 0.0;
    for (uint o = lid; o < pc.out_channels; o += LOCAL_SIZE_X) {
        acc += param_values[pc.gain_offset + o] * grads[pc.gain_offset + o];
    }
    float total = workgroup_sum(acc);
    if (lid == 0u) {
        wn_state[pc.state_offset + STATE_GRAD_DOT] = total;
    }
#elif WN_PASS == 4
    float s_over_norm2 = wn_state[pc.state_offset + STATE_GRAD_DOT] / wn_state[pc.state_offset + STATE_NORM2];
    uint i = gl_WorkGroupID.x * 64u + lid % 64u;
    for (uint o = gl_WorkGroupID.y * 4u + lid / 64u; i < pc.in_channels && o < pc.out_channels; o += gl_NumWorkGroups.y * 4u) {
        float scale = wn_state[pc.state_offset + STATE_SCALE + o];
        for (uint t = 0u; t < kk; ++t) {
            uint e = o * pc.weight_stride_out + i * pc.weight_stride_in + t;
            grads[pc.weight_offset + e] = scale * partials[e] - param_values[pc.weight_offset + e] * s_over_norm2;
        }
    }
#else
    if ((pc.flags & FLAG_BIAS_UNTIED) != 0u) {
        uint e = linear_invocation_id();
        if (e < pc.count) {
            grads[pc.bias_offset + e] = d_y[pc.in_offset + e] * leaky_derivative(y_values[pc.act_offset + e]);
        }
    } else {
        bool per_thread = (pc.flags & FLAG_THREAD_PER_CHANNEL) != 0u;
        uint o = per_thread ? linear_invocation_id() : gl_WorkGroupID.x;
        uint plane = pc.out_height * pc.out_width;
        float acc = 0.0;
        for (uint p = per_thread ? 0u : lid; o < pc.out_channels && p < plane; p += per_thread ? 1u : LOCAL_SIZE_X) {
            uint at = o * plane + p;
            acc += d_y[pc.in_offset + at] * leaky_derivative(y_values[pc.act_offset + at]);
        }
        float total = per_thread ? acc : workgroup_sum(acc);
        if ((per_thread || lid == 0u) && o < pc.out_channels) {
            grads[pc.bias_offset + o] = total;
        }
    }
#endif
}
