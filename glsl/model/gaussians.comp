#version 450
// The splatting inputs from the sampled payload (DESIGN §5 step 4) and the adjoint.
// Payload [13][n] planar: covariance (xx, xy, xz, yy, yz, zz) 0..5, mean 6..8, rgb 9..11,
// opacity logit 12. The covariances are used in place (the projection reads channels 0..5);
// this kernel writes means [3][n], colours [3][n] and opacities [n] = sigmoid(logit).
// Backward (GAUSSIANS_BACKWARD): SamplesGrad channels 6..12 from the gradients of the means,
// colours and opacities (d_logit = d_o * o * (1 - o)); channels 0..5 are the projection
// adjoint's, written there directly, and are not touched.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#ifndef GAUSSIANS_BACKWARD
layout(binding = 0) readonly buffer Samples { float samples[]; };     // [13][n]
layout(binding = 1) writeonly buffer Means { float means[]; };        // [3][n]
layout(binding = 2) writeonly buffer Colors { float colors[]; };      // [3][n]
layout(binding = 3) writeonly buffer Opacities { float opacities[]; };// [n]
#else
layout(binding = 0) readonly buffer Opacities { float opacities[]; }; // [n]
layout(binding = 1) readonly buffer MeansGrad { float d_means[]; };   // [3][n]
layout(binding = 2) readonly buffer ColorsGrad { float d_colors[]; }; // [3][n]
layout(binding = 3) readonly buffer OpacitiesGrad { float d_opacities[]; }; // [n]
layout(binding = 4) writeonly buffer SamplesGrad { float d_samples[]; };    // [13][n]
#endif

layout(push_constant) uniform GaussiansParams {
    uint n;
} params;

void main() {
    uint i = linear_invocation_id();
    uint n = params.n;
    if (i >= n) {
        return;
    }
#ifndef GAUSSIANS_BACKWARD
    for (uint c = 0u; c < 3u; ++c) {
        means[c * n + i] = samples[(6u + c) * n + i];
        colors[c * n + i] = samples[(9u + c) * n + i];
    }
    opacities[i] = 1.0 / (1.0 + exp(-samples[12u * n + i]));
#else
    for (uint c = 0u; c < 3u; ++c) {
        d_samples[(6u + c) * n + i] = d_means[c * n + i];
        d_samples[(9u + c) * n + i] = d_colors[c * n + i];
    }
    float o = opacities[i];
    d_samples[12u * n + i] = d_opacities[i] * o * (1.0 - o);
#endif
}
