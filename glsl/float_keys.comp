#version 450
// Float keys: Keys[i] = key(Floats[i]) for i < n, with mode 0 = float_to_ordered_key (any
// float) and mode 1 = positive_float_key (non-negative floats). See float_key.glsl.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "float_key.glsl"

layout(binding = 0) readonly buffer Floats { float floats[]; };
layout(binding = 1) writeonly buffer Keys { uint keys[]; };

layout(push_constant) uniform FloatKeyParams {
    uint n;
    uint mode;
} params;

void main() {
    uint i = linear_invocation_id();
    if (i < params.n) {
        keys[i] = params.mode == 1u ? positive_float_key(floats[i]) : float_to_ordered_key(floats[i]);
    }
}
