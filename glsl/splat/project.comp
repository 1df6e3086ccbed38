#version 450
// EWA projection of 3D Gaussians (DESIGN §6), one Gaussian per invocation.
// Means planar [3][N], Covariances planar [6][N] as (xx, xy, xz, yy, yz, zz).
// Forward: Means2d [N] (pixels), Conics [N][3] (a, b, c) of the dilated 2D covariance,
// Depths [N] (camera z), Radii [N] (per-axis pixels, (0, 0) = culled).
// PROJECT_BACKWARD: from Means2dGrad, ConicsGrad, DepthsGrad write MeansGrad [3][N] and
// CovariancesGrad [6][N] (stored-six-numbers convention), zero for culled Gaussians.
// PROJECT_ANTIALIASED (gsplat's antialiased mode): also Compensations [N] =
// sqrt(max(0, det S / det(S + eps2d I))) of the undilated 2D covariance S, the factor each
// Gaussian's opacity is multiplied by so that the dilation does not brighten small Gaussians;
// its backward also reads CompensationsGrad [N] and adds that path to the gradients.
// 64 lanes: past 65,535 workgroups the [6][N] covariances still fit one binding on
// devices with a 128 MiB maxStorageBufferRange (lavapipe).
#define LOCAL_SIZE_X 64u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "splat_common.glsl"

layout(binding = 0) readonly buffer Means { float means[]; };
layout(binding = 1) readonly buffer Covariances { float covariances[]; };
#ifdef PROJECT_BACKWARD
layout(binding = 2) readonly buffer Radii { ivec2 radii[]; };
layout(binding = 3) readonly buffer Means2dGrad { vec2 d_means2d[]; };
layout(binding = 4) readonly buffer ConicsGrad { float d_conics[]; };
layout(binding = 5) readonly buffer DepthsGrad { float d_depths[]; };
layout(binding = 6) writeonly buffer MeansGrad { float d_means[]; };
layout(binding = 7) writeonly buffer CovariancesGrad { float d_covariances[]; };
#ifdef PROJECT_ANTIALIASED
layout(binding = 8) readonly buffer CompensationsGrad { float d_compensations[]; };
#endif
#else
layout(binding = 2) writeonly buffer Means2d { vec2 means2d[]; };
layout(binding = 3) writeonly buffer Conics { float conics[]; };
layout(binding = 4) writeonly buffer Depths { float depths[]; };
layout(binding = 5) writeonly buffer Radii { ivec2 radii[]; };
#ifdef PROJECT_ANTIALIASED
layout(binding = 6) writeonly buffer Compensations { float compensations[]; };
#endif
#endif

void main() {
    uint g = linear_invocation_id();
    uint n = params.n;
    if (g >= n) {
        return;
    }
    vec3 mean = vec3(means[g], means[n + g], means[2u * n + g]);
    float c6[6];
    for (uint k = 0u; k < 6u; ++k) {
        c6[k] = covariances[k * n + g];
    }
    mat3 cov = symmetric(c6[0], c6[1], c6[2], c6[3], c6[4], c6[5]);
    mat3 rot = view_rotation();
    vec3 mean_c = rot * mean + view_translation();
    mat3 cov_c = rot * cov * transpose(rot);
    float z = mean_c.z;
    vec4 lim = jacobian_limits();
    float ratio_x = mean_c.x / z;
    float ratio_y = mean_c.y / z;
    bool clamped_x = ratio_x < -lim.x || ratio_x > lim.y;
    bool clamped_y = ratio_y < -lim.z || ratio_y > lim.w;
    float tx = z * clamp(ratio_x, -lim.x, lim.y);
    float ty = z * clamp(ratio_y, -lim.z, lim.w);
    float fx = params.fx;
    float fy = params.fy;
    // J is 2x3; as a GLSL mat3x2 its columns are J[.][k].
    mat3x2 jac = mat3x2(vec2(fx / z, 0.0), vec2(0.0, fy / z), vec2(-fx * tx / (z * z), -fy * ty / (z * z)));
    mat2 cov2 = jac * cov_c * transpose(jac);
    float a = cov2[0][0] + params.eps2d;
    float b = cov2[1][0];
    float c = cov2[1][1] + params.eps2d;
    float det = a * c - b * b;
#ifdef PROJECT_ANTIALIASED
    float det_undilated = cov2[0][0] * cov2[1][1] - b * b;
#endif
    vec2 mean2d = vec2(fx * mean_c.x / z + params.cx, fy * mean_c.y / z + params.cy);
    vec2 radius_f = ceil(3.33 * sqrt(vec2(a, c)));
    float width = float(params.width);
    float height = float(params.height);
    bool finite_inputs = all_finite3(mean) && all_finite3(vec3(c6[0], c6[1], c6[2])) && all_finite3(vec3(c6[3], c6[4], c6[5]));
    bool visible = finite_inputs && z > params.near_plane && z < params.far_plane && det > 0.0
        && all_finite3(vec3(a, b, c)) && all_finite3(vec3(mean2d, det))
        && radius_f.x >= 1.0 && radius_f.y >= 1.0 && radius_f.x < 1e9 && radius_f.y < 1e9
        && mean2d.x + radius_f.x > 0.0 && mean2d.x - radius_f.x < width
        && mean2d.y + radius_f.y > 0.0 && mean2d.y - radius_f.y < height;
#ifndef PROJECT_BACKWARD
    if (!visible) {
        means2d[g] = vec2(0.0);
        conics[3u * g] = 0.0;
        conics[3u * g + 1u] = 0.0;
        conics[3u * g + 2u] = 0.0;
        depths[g] = 0.0;
        radii[g] = ivec2(0);
#ifdef PROJECT_ANTIALIASED
        compensations[g] = 0.0;
#endif
        return;
    }
    means2d[g] = mean2d;
    conics[3u * g] = c / det;
    conics[3u * g + 1u] = -b / det;
    conics[3u * g + 2u] = a / det;
    depths[g] = z;
    radii[g] = ivec2(radius_f);
#ifdef PROJECT_ANTIALIASED
    compensations[g] = sqrt(max(0.0, det_undilated / det));
#endif
#else
    // The forward's decision is authoritative: it also saw the same inputs.
    if (radii[g].x <= 0 || radii[g].y <= 0 || !visible) {
        for (uint k = 0u; k < 3u; ++k) {
            d_means[k * n + g] = 0.0;
        }
        for (uint k = 0u; k < 6u; ++k) {
            d_covariances[k * n + g] = 0.0;
        }
        return;
    }
    vec2 g_mean2d = d_means2d[g];
    vec3 g_conic = vec3(d_conics[3u * g], d_conics[3u * g + 1u], d_conics[3u * g + 2u]);
    float g_depth = d_depths[g];
    // conic = inverse(cov2d); d cov2d = -inv * d inv * inv, the conic's b split over both
    // off-diagonal entries.
    mat2 inv = mat2(c, -b, -b, a) / det;
    mat2 g_inv = mat2(g_conic.x, 0.5 * g_conic.y, 0.5 * g_conic.y, g_conic.z);
    mat2 g_cov2 = -(inv * g_inv * inv);
#ifdef PROJECT_ANTIALIASED
    // comp = sqrt(det S / det(S + eps I)): d comp = comp / 2 · tr((S^-1 − (S + eps I)^-1) dS),
    // and d S = d(S + eps I). Zero where the max(0, ·) clamps (det S ≤ 0).
    if (det_undilated > 0.0) {
        float comp = sqrt(det_undilated / det);
        mat2 inv_undilated = mat2(cov2[1][1], -b, -b, cov2[0][0]) / det_undilated;
        g_cov2 += (0.5 * comp * d_compensations[g]) * (inv_undilated - inv);
    }
#endif
    // cov2 = J Sc J^T: dSc = J^T dcov2 J, dJ = 2 dcov2 J Sc.
    mat3 g_cov_c = transpose(jac) * g_cov2 * jac;
    mat3x2 g_jac = 2.0 * (g_cov2 * jac * cov_c);
    float z2 = z * z;
    float z3 = z2 * z;
    float g_tx = -fx / z2 * g_jac[2][0];
    float g_ty = -fy / z2 * g_jac[2][1];
    vec3 g_mean_c = vec3(0.0);
    g_mean_c.z += -fx / z2 * g_jac[0][0] - fy / z2 * g_jac[1][1] + 2.0 * fx * tx / z3 * g_jac[2][0] + 2.0 * fy * ty / z3 * g_jac[2][1];
    // Clamped: t = lim * z, so dt/dz = t / z and dt/dx = 0.
    if (clamped_x) {
        g_mean_c.z += g_tx * tx / z;
    } else {
        g_mean_c.x += g_tx;
    }
    if (clamped_y) {
        g_mean_c.z += g_ty * ty / z;
    } else {
        g_mean_c.y += g_ty;
    }
    g_mean_c.x += fx / z * g_mean2d.x;
    g_mean_c.y += fy / z * g_mean2d.y;
    g_mean_c.z += -fx * mean_c.x / z2 * g_mean2d.x - fy * mean_c.y / z2 * g_mean2d.y + g_depth;
    vec3 g_mean = transpose(rot) * g_mean_c;
    mat3 g_cov = transpose(rot) * g_cov_c * rot;
    d_means[g] = g_mean.x;
    d_means[n + g] = g_mean.y;
    d_means[2u * n + g] = g_mean.z;
    d_covariances[g] = g_cov[0][0];
    d_covariances[n + g] = g_cov[1][0] + g_cov[0][1];
    d_covariances[2u * n + g] = g_cov[2][0] + g_cov[0][2];
    d_covariances[3u * n + g] = g_cov[1][1];
    d_covariances[4u * n + g] = g_cov[2][1] + g_cov[1][2];
    d_covariances[5u * n + g] = g_cov[2][2];
#endif
}
