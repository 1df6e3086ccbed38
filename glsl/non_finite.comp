#version 450
// Non-finite count: Count[slot] += #{ i < n : Src[offset + i] is NaN or ±Inf }.
// Tested on the bits (exponent all ones), not with isnan/isinf, so no driver's float
// relaxations can fold the test away. Atomics only on non-finite elements: a healthy buffer
// costs one read per element. One element per invocation, 256 per workgroup, tiled past
// 65,535 workgroups.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Src { uint src[]; };
layout(binding = 1) buffer Count { uint count[]; };

layout(push_constant) uniform NonFiniteParams {
    uint n;
    uint offset;
    uint slot;
} params;

void main() {
    uint i = linear_invocation_id();
    if (i < params.n && (src[params.offset + i] & 0x7f800000u) == 0x7f800000u) {
        atomicAdd(count[params.slot], 1u);
    }
}
