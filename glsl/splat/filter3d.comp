#version 450
// Mip-Splatting's 3D smoothing filter (issue 34), one Gaussian per invocation, 64 per workgroup
// (past 65,535 workgroups the [6][N] covariances still fit one binding on lavapipe).
// FILTER3D_RATE: Rates [N] = the highest sampling rate ν = max(fx, fy) / z at which any training
//   camera of Cameras [K][18] (world-to-camera rows 0..2 as 12 floats, fx, fy, cx, cy, width,
//   height) sees the mean of Means [3][N] in front of its near plane and within a margin of
//   its image; when none does, the highest over the cameras it is in front of; 0 when it is in
//   front of none (then no filter).
// FILTER3D_FORWARD: from Covariances [6][N] (xx, xy, xz, yy, yz, zz), Opacities [N] and Rates,
//   FilteredCovariances = Σ + v·I and FilteredOpacities = opacity · sqrt(max(0, det Σ / det(Σ + v·I)))
//   with v = variance_scale / ν² (0 where ν = 0: passed through).
// FILTER3D_BACKWARD: from FilteredCovariancesGrad [6][N] and FilteredOpacitiesGrad [N] write
//   CovariancesGrad [6][N] (stored-six-numbers convention) and OpacitiesGrad [N]; the rate is
//   held constant (Mip-Splatting recomputes it without a gradient).
#define LOCAL_SIZE_X 64u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(push_constant) uniform Filter3dParams {
    uint n;
    uint cameras;
    float variance_scale;
    float near_plane;
    float margin;
} params;

#ifdef FILTER3D_RATE
layout(binding = 0) readonly buffer Means { float means[]; };
layout(binding = 1) readonly buffer Cameras { float cameras[]; };
layout(binding = 2) writeonly buffer Rates { float rates[]; };
#else
layout(binding = 0) readonly buffer Covariances { float covariances[]; };
layout(binding = 1) readonly buffer Opacities { float opacities[]; };
layout(binding = 2) readonly buffer Rates { float rates[]; };
#ifdef FILTER3D_BACKWARD
layout(binding = 3) readonly buffer FilteredCovariancesGrad { float d_filtered_covariances[]; };
layout(binding = 4) readonly buffer FilteredOpacitiesGrad { float d_filtered_opacities[]; };
layout(binding = 5) writeonly buffer CovariancesGrad { float d_covariances[]; };
layout(binding = 6) writeonly buffer OpacitiesGrad { float d_opacities[]; };
#else
layout(binding = 3) writeonly buffer FilteredCovariances { float filtered_covariances[]; };
layout(binding = 4) writeonly buffer FilteredOpacities { float filtered_opacities[]; };
#endif
#endif

#ifndef FILTER3D_RATE
float det3(float xx, float xy, float xz, float yy, float yz, float zz) {
    return xx * (yy * zz - yz * yz) - xy * (xy * zz - yz * xz) + xz * (xy * yz - yy * xz);
}
#endif

void main() {
    uint g = linear_invocation_id();
    uint n = params.n;
    if (g >= n) {
        return;
    }
#ifdef FILTER3D_RATE
    vec3 p = vec3(means[g], means[n + g], means[2u * n + g]);
    float seen = 0.0;
    float in_front = 0.0;
    for (uint k = 0u; k < params.cameras; ++k) {
        uint at = 18u * k;
        vec3 c = vec3(dot(vec3(cameras[at], cameras[at + 1u], cameras[at + 2u]), p) + cameras[at + 3u],
                      dot(vec3(cameras[at + 4u], cameras[at + 5u], cameras[at + 6u]), p) + cameras[at + 7u],
                      dot(vec3(cameras[at + 8u], cameras[at + 9u], cameras[at + 10u]), p) + cameras[at + 11u]);
        if (!(c.z > params.near_plane)) {
            continue;
        }
        float fx = cameras[at + 12u];
        float fy = cameras[at + 13u];
        float rate = max(fx, fy) / c.z;
        in_front = max(in_front, rate);
        float u = fx * c.x / c.z + cameras[at + 14u];
        float v = fy * c.y / c.z + cameras[at + 15u];
        float w = cameras[at + 16u];
        float h = cameras[at + 17u];
        if (u >= -params.margin * w && u <= (1.0 + params.margin) * w && v >= -params.margin * h
            && v <= (1.0 + params.margin) * h) {
            seen = max(seen, rate);
        }
    }
    rates[g] = seen > 0.0 ? seen : in_front;
#else
    float c6[6];
    for (uint k = 0u; k < 6u; ++k) {
        c6[k] = covariances[k * n + g];
    }
    float nu = rates[g];
    float v = nu > 0.0 ? params.variance_scale / (nu * nu) : 0.0;
    float det = det3(c6[0], c6[1], c6[2], c6[3], c6[4], c6[5]);
    float det_f = det3(c6[0] + v, c6[1], c6[2], c6[3] + v, c6[4], c6[5] + v);
    float comp = v > 0.0 ? sqrt(max(0.0, det / det_f)) : 1.0;
    float opacity = opacities[g];
#ifdef FILTER3D_BACKWARD
    float d_op = d_filtered_opacities[g];
    float d6[6];
    for (uint k = 0u; k < 6u; ++k) {
        d6[k] = d_filtered_covariances[k * n + g];
    }
    if (v > 0.0 && det > 0.0 && det_f > 0.0) {
        // comp = sqrt(det Σ / det Σ'): d comp = comp / 2 · tr((Σ^-1 − Σ'^-1) dΣ), Σ' = Σ + v·I.
        mat3 s = mat3(vec3(c6[0], c6[1], c6[2]), vec3(c6[1], c6[3], c6[4]), vec3(c6[2], c6[4], c6[5]));
        mat3 sf = s + v * mat3(1.0);
        mat3 m = (0.5 * comp * opacity * d_op) * (inverse(s) - inverse(sf));
        d6[0] += m[0][0];
        d6[1] += m[0][1] + m[1][0];
        d6[2] += m[0][2] + m[2][0];
        d6[3] += m[1][1];
        d6[4] += m[1][2] + m[2][1];
        d6[5] += m[2][2];
    }
    for (uint k = 0u; k < 6u; ++k) {
        d_covariances[k * n + g] = d6[k];
    }
    d_opacities[g] = d_op * comp;
#else
    for (uint k = 0u; k < 6u; ++k) {
        filtered_covariances[k * n + g] = c6[k] + ((k == 0u || k == 3u || k == 5u) ? v : 0.0);
    }
    filtered_opacities[g] = opacity * comp;
#endif
#endif
}
