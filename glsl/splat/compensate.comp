#version 450
// gsplat's antialiased mode, the opacity side (splat/project.comp with PROJECT_ANTIALIASED writes
// the compensations): Effective [N] = Opacities [N] · Compensations [N], which the binning and
// the rasterizer read in place of the opacities.
// COMPENSATE_BACKWARD: from EffectiveGrad [N] write OpacitiesGrad = EffectiveGrad · Compensations
// and CompensationsGrad = EffectiveGrad · Opacities (the projection's adjoint reads the latter).
// One Gaussian per invocation, 256 per workgroup, tiled past 65,535 workgroups.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Opacities { float opacities[]; };
layout(binding = 1) readonly buffer Compensations { float compensations[]; };
#ifdef COMPENSATE_BACKWARD
layout(binding = 2) readonly buffer EffectiveGrad { float d_effective[]; };
layout(binding = 3) writeonly buffer OpacitiesGrad { float d_opacities[]; };
layout(binding = 4) writeonly buffer CompensationsGrad { float d_compensations[]; };
#else
layout(binding = 2) writeonly buffer Effective { float effective[]; };
#endif

layout(push_constant) uniform CompensateParams {
    uint n;
} params;

void main() {
    uint g = linear_invocation_id();
    if (g >= params.n) {
        return;
    }
#ifdef COMPENSATE_BACKWARD
    float d = d_effective[g];
    d_opacities[g] = d * compensations[g];
    d_compensations[g] = d * opacities[g];
#else
    effective[g] = opacities[g] * compensations[g];
#endif
}
