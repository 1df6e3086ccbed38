#version 450
// Gradient of the squared error scale/2 * sum (y - t)^2: d_y = scale * (y - t). A test loss for
// the decoder stack (the training losses live elsewhere).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Prediction { float prediction[]; };
layout(binding = 1) readonly buffer Target { float target_values[]; };
layout(binding = 2) writeonly buffer Gradient { float gradient[]; };

layout(push_constant) uniform SqErrorParams {
    uint n;
    uint offset;
    float scale;
} params;

void main() {
    uint i = linear_invocation_id();
    if (i < params.n) {
        gradient[i] = params.scale * (prediction[params.offset + i] - target_values[i]);
    }
}
