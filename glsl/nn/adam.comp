#version 450
// Adam, PyTorch semantics (torch.optim.Adam, no weight decay, no amsgrad), over
// [offset, offset + n) of flat parameter, gradient and moment buffers:
//   m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2
//   p -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps),  t = step >= 1.
// One element per invocation; large groups arrive tiled (see common.glsl).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) buffer Params { float param_values[]; };
layout(binding = 1) readonly buffer Grads { float grad_values[]; };
layout(binding = 2) buffer Moment1 { float m_values[]; };
layout(binding = 3) buffer Moment2 { float v_values[]; };

layout(push_constant) uniform AdamParams {
    uint offset;
    uint n;
    uint step;
    float lr;
    float beta1;
    float beta2;
    float eps;
} params;

void main() {
    uint i = linear_invocation_id();
    if (i >= params.n) {
        return;
    }
    uint at = params.offset + i;
    float g = grad_values[at];
    float m = params.beta1 * m_values[at] + (1.0 - params.beta1) * g;
    float v = params.beta2 * v_values[at] + (1.0 - params.beta2) * g * g;
    m_values[at] = m;
    v_values[at] = v;
    float t = float(params.step);
    float bias1 = 1.0 - pow(params.beta1, t);
    float bias2_sqrt = sqrt(1.0 - pow(params.beta2, t));
    param_values[at] -= (params.lr / bias1) * m / (sqrt(v) / bias2_sqrt + params.eps);
}
