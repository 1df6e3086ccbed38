#version 450
// Final reduction of the photometric loss: one workgroup sums every tile's partial
// (sum (1 - S), sum |x - t|, sum (x - t)^2) in a fixed order — strided per invocation, then
// two levels of 16 sequential sums in shared memory — so the result is bit-reproducible and
// independent of the subgroup size.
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

#define FAN 16u
shared vec4 tree[LOCAL_SIZE_X];
shared vec4 fan_sums[FAN];

void main() {
    uint t = gl_LocalInvocationID.x;
    vec4 sum = vec4(0.0);
    for (uint i = t; i < params.tiles; i += LOCAL_SIZE_X) {
        sum += partials[i];
    }
    tree[t] = sum;
    barrier();
    // Two levels of 16 sequential sums in a fixed order: deterministic, independent of the
    // subgroup size, and two barriers instead of a log2(256)-step tree.
    if (t < FAN) {
        vec4 part = vec4(0.0);
        for (uint j = 0u; j < FAN; ++j) {
            part += tree[t * FAN + j];
        }
        fan_sums[t] = part;
    }
    barrier();
    if (t == 0u) {
        vec4 total = vec4(0.0);
        for (uint j = 0u; j < FAN; ++j) {
            total += fan_sums[j];
        }
        float n = float(params.count);
        float dissimilarity = total.x / n;
        float l1 = total.y / n;
        values[0] = params.l1_weight * l1 + params.ssim_weight * dissimilarity;
        values[1] = l1;
        values[2] = 1.0 - dissimilarity;
        values[3] = total.z / n;
    }
}
