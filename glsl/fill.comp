#version 450
// Fill: dst[offset + i] = value for i < n (n = min(Count[0], n) with FILL_INDIRECT).
// One element per invocation, 256 per workgroup, tiled past 65,535 workgroups.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) writeonly buffer Dst { uint dst[]; };
#ifdef FILL_INDIRECT
layout(binding = 1) readonly buffer Count { uint count_word[]; };
#endif

layout(push_constant) uniform FillParams {
    uint n;
    uint offset;
    uint value;
} params;

void main() {
#ifdef FILL_INDIRECT
    uint n = min(count_word[0], params.n);
#else
    uint n = params.n;
#endif
    uint i = linear_invocation_id();
    if (i < n) {
        dst[params.offset + i] = params.value;
    }
}
