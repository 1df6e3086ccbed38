#version 450
// Copy: dst[dst_offset + i] = src[src_offset + i] for i < n, in 32-bit words.
// Element offsets (rather than descriptor offsets) allow any word alignment.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Src { uint src[]; };
layout(binding = 1) writeonly buffer Dst { uint dst[]; };

layout(push_constant) uniform CopyParams {
    uint n;
    uint src_offset;
    uint dst_offset;
} params;

void main() {
    uint i = linear_invocation_id();
    if (i < params.n) {
        dst[params.dst_offset + i] = src[params.src_offset + i];
    }
}
