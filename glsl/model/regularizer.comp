#version 450
// The texel regularizers of DESIGN §6 (released code) on the geometry decoder's output
// Geometry [11][n] (mu 0..2, quaternion 3..6, log-scale 7..9, opacity logit 10):
//   R = w_mu * sum_i relu(|mu_i| - t_mu) + w_s * sum_{i,k} relu(exp(s_ik) - t_s),
// with the means folded into the weights by the caller (w_mu = lambda_mu / n,
// w_s = lambda_s / (3 n)). Each invocation adds its texel's gradient to GeometryGrad
// (channels 0..2 and 7..9; the lift adjoint has written them before) and the workgroup
// writes its two weighted partial sums to Partials[wg] and Partials[groups + wg], summed in a
// fixed tree order (bit-reproducible, no atomics). relu'(0) = 0, as in PyTorch.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Geometry { float geometry[]; };  // [11][n]
layout(binding = 1) buffer GeometryGrad { float d_geometry[]; };     // [11][n], accumulated
layout(binding = 2) writeonly buffer Partials { float partials[]; }; // [2][groups]

layout(push_constant) uniform RegularizerParams {
    uint n;
    uint groups;
    float mu_weight;
    float mu_threshold;
    float scale_weight;
    float scale_threshold;
} params;

shared vec2 tree[LOCAL_SIZE_X];

void main() {
    uint i = linear_invocation_id();
    uint n = params.n;
    vec2 value = vec2(0.0);
    if (i < n) {
        vec3 mu = vec3(geometry[i], geometry[n + i], geometry[2u * n + i]);
        float norm = length(mu);
        if (norm > params.mu_threshold) {
            value.x = params.mu_weight * (norm - params.mu_threshold);
            vec3 g = params.mu_weight * mu / norm;
            d_geometry[i] += g.x;
            d_geometry[n + i] += g.y;
            d_geometry[2u * n + i] += g.z;
        }
        for (uint k = 0u; k < 3u; ++k) {
            uint at = (7u + k) * n + i;
            float e = exp(geometry[at]);
            if (e > params.scale_threshold) {
                value.y += params.scale_weight * (e - params.scale_threshold);
                d_geometry[at] += params.scale_weight * e;
            }
        }
    }
    uint lane = gl_LocalInvocationID.x;
    tree[lane] = value;
    barrier();
    for (uint stride = LOCAL_SIZE_X / 2u; stride > 0u; stride >>= 1u) {
        if (lane < stride) {
            tree[lane] += tree[lane + stride];
        }
        barrier();
    }
    uint wg = linear_workgroup_id();
    if (lane == 0u && wg < params.groups) {
        partials[wg] = tree[0].x;
        partials[params.groups + wg] = tree[0].y;
    }
}
