#version 450
// Mip-Splatting's 3D smoothing filter (issue 34), 64 Gaussians per workgroup (past 65,535
// workgroups the [6][N] covariances still fit one binding on lavapipe).
// FILTER3D_FORWARD: Rates [N] = the highest sampling rate ν = max(fx, fy) / z at which any
//   training camera of Cameras [K][5] sees the mean of Means [3][N] in front of its near plane and
//   within a margin of its image; when none does, the highest over the cameras it is in front of;
//   0 when it is in front of none (then no filter). Then, from Covariances [6][N] (xx, xy, xz, yy,
//   yz, zz) and Opacities [N], FilteredCovariances = Σ + v·I and FilteredOpacities =
//   opacity · sqrt(max(0, det Σ / det(Σ + v·I))) with v = variance_scale / ν² (0 where ν = 0:
//   passed through). One kernel, so the rates cost no dispatch of their own.
//   Each camera is precomputed by the host (filter3d.rs) so that the loop has no division: rows
//   0..2 map a point to (u·z, v·z, z / max(fx, fy)) = (u', v', q); row 3 holds the image's bounds
//   (margin included) times max(fx, fy), against which u' and v' are compared at q; row 4's x is
//   the near plane over max(fx, fy). ν = 1 / min q.
// FILTER3D_BACKWARD: from FilteredCovariancesGrad [6][N] and FilteredOpacitiesGrad [N] write
//   CovariancesGrad [6][N] (stored-six-numbers convention) and OpacitiesGrad [N]; the rate (the
//   forward's Rates) is held constant, as Mip-Splatting computes it without a gradient.
#ifdef FILTER3D_BACKWARD
#define LOCAL_SIZE_X 64u
#else
// 16 invocations of FILTER3D_BATCH Gaussians: 64 per workgroup, as the adjoint, so that past
// 65,535 workgroups the [6][N] covariances still fit one binding on lavapipe.
#define LOCAL_SIZE_X 16u
#endif
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(push_constant) uniform Filter3dParams {
    uint n;
    uint cameras;
    float variance_scale;
} params;

layout(binding = 0) readonly buffer Covariances { float covariances[]; };
layout(binding = 1) readonly buffer Opacities { float opacities[]; };
#ifdef FILTER3D_BACKWARD
layout(binding = 2) readonly buffer Rates { float rates[]; };
layout(binding = 3) readonly buffer FilteredCovariancesGrad { float d_filtered_covariances[]; };
layout(binding = 4) readonly buffer FilteredOpacitiesGrad { float d_filtered_opacities[]; };
layout(binding = 5) writeonly buffer CovariancesGrad { float d_covariances[]; };
layout(binding = 6) writeonly buffer OpacitiesGrad { float d_opacities[]; };
#else
layout(binding = 2) writeonly buffer Rates { float rates[]; };
layout(binding = 3) writeonly buffer FilteredCovariances { float filtered_covariances[]; };
layout(binding = 4) writeonly buffer FilteredOpacities { float filtered_opacities[]; };
layout(binding = 5) readonly buffer Means { float means[]; };
layout(binding = 6) readonly buffer Cameras { vec4 cameras[]; };

// Each invocation takes the rates of FILTER3D_BATCH Gaussians (LOCAL_SIZE_X apart), so each
// camera read from memory serves that many tests (on lavapipe 2.7× the throughput of one
// Gaussian per invocation, at 10^5 Gaussians and 16 cameras).
#define FILTER3D_BATCH 4u

void sampling_rates(vec4 p[FILTER3D_BATCH], out float rate[FILTER3D_BATCH]) {
    // The smallest q = z / max(fx, fy) is the highest rate; infinity stands for none.
    float none = uintBitsToFloat(0x7f800000u);
    float seen[FILTER3D_BATCH];
    float in_front[FILTER3D_BATCH];
    for (uint j = 0u; j < FILTER3D_BATCH; ++j) {
        seen[j] = none;
        in_front[j] = none;
    }
    for (uint k = 0u; k < params.cameras; ++k) {
        uint at = 5u * k;
        vec4 row_u = cameras[at];
        vec4 row_v = cameras[at + 1u];
        vec4 row_q = cameras[at + 2u];
        vec4 bounds = cameras[at + 3u];
        float near = cameras[at + 4u].x;
        for (uint j = 0u; j < FILTER3D_BATCH; ++j) {
            float q = dot(row_q, p[j]);
            float u = dot(row_u, p[j]);
            float v = dot(row_v, p[j]);
            bool front = q > near;
            bool inside = front && u >= bounds.x * q && u <= bounds.y * q && v >= bounds.z * q && v <= bounds.w * q;
            in_front[j] = front ? min(in_front[j], q) : in_front[j];
            seen[j] = inside ? min(seen[j], q) : seen[j];
        }
    }
    for (uint j = 0u; j < FILTER3D_BATCH; ++j) {
        float q = seen[j] < none ? seen[j] : in_front[j];
        rate[j] = q < none ? 1.0 / q : 0.0;
    }
}
#endif

float det3(float xx, float xy, float xz, float yy, float yz, float zz) {
    return xx * (yy * zz - yz * yz) - xy * (xy * zz - yz * xz) + xz * (xy * yz - yy * xz);
}

void filter_gaussian(uint g, float nu) {
    uint n = params.n;
    float c6[6];
    for (uint k = 0u; k < 6u; ++k) {
        c6[k] = covariances[k * n + g];
    }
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
}

void main() {
    uint n = params.n;
#ifdef FILTER3D_BACKWARD
    uint g = linear_invocation_id();
    if (g < n) {
        filter_gaussian(g, rates[g]);
    }
#else
    uint first = linear_workgroup_id() * (FILTER3D_BATCH * LOCAL_SIZE_X) + gl_LocalInvocationID.x;
    vec4 p[FILTER3D_BATCH];
    for (uint j = 0u; j < FILTER3D_BATCH; ++j) {
        // Past n: the last Gaussian again, stored nowhere (the host records nothing for n = 0).
        uint g = min(first + j * LOCAL_SIZE_X, n - 1u);
        p[j] = vec4(means[g], means[n + g], means[2u * n + g], 1.0);
    }
    float nu[FILTER3D_BATCH];
    sampling_rates(p, nu);
    for (uint j = 0u; j < FILTER3D_BATCH; ++j) {
        uint g = first + j * LOCAL_SIZE_X;
        if (g < n) {
            rates[g] = nu[j];
            filter_gaussian(g, nu[j]);
        }
    }
#endif
}
