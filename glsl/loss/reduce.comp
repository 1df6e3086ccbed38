#version 450
// Final reduction of the photometric loss: one workgroup sums every tile's partial
// (sum (1 - S), sum |x - t|, sum (x - t)^2) in a fixed order — strided per invocation, then a
// shared-memory tree — so the result is bit-reproducible and independent of subgroup size.
// Values = [loss, l1, ssim, mse] with loss = l1_weight l1 + ssim_weight (1 - ssim), each mean
// over `count` = C H W elements.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Partials { vec4 partials[]; };
layout(binding = 1) writeonly buffer Values { float values[]; };

layout(push_constant) uniform LossReduceParams {
    uint tiles;
    uint count;
    float l1_weight;
    float ssim_weight;
} params;

shared vec4 tree[LOCAL_SIZE_X];

void main() {
    uint t = gl_LocalInvocationID.x;
    vec4 sum = vec4(0.0);
    for (uint i = t; i < params.tiles; i += LOCAL_SIZE_X) {
        sum += partials[i];
    }
    tree[t] = sum;
    barrier();
    for (uint stride = LOCAL_SIZE_X / 2u; stride > 0u; stride >>= 1) {
        if (t < stride) {
            tree[t] += tree[t + stride];
        }
        barrier();
    }
    if (t == 0u) {
        float n = float(params.count);
        float dissimilarity = tree[0].x / n;
        float l1 = tree[0].y / n;
        values[0] = params.l1_weight * l1 + params.ssim_weight * dissimilarity;
        values[1] = l1;
        values[2] = 1.0 - dissimilarity;
        values[3] = tree[0].z / n;
    }
}
