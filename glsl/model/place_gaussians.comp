#version 450
// Places Gaussians in the world by a similarity M = [s·R | t] (3×4 row-major, push constants),
// in place: mean' = s·R·mean + t, covariance' = (s·R)·Σ·(s·R)ᵀ, for i < n; means planar [3][n],
// covariances planar [6][n] (xx, xy, xz, yy, yz, zz). Every plane is its own binding (plane k
// starts `*_offset` elements into its binding: see splat/composite.comp). Each sum runs in a
// fixed order, `precise` (no fused multiply-adds), as the CPU reference computes it. One Gaussian
// per invocation, 256 per workgroup, tiled past 65,535 workgroups.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) buffer MeanX { float mean_x[]; };
layout(binding = 1) buffer MeanY { float mean_y[]; };
layout(binding = 2) buffer MeanZ { float mean_z[]; };
layout(binding = 3) buffer CovXX { float cov_xx[]; };
layout(binding = 4) buffer CovXY { float cov_xy[]; };
layout(binding = 5) buffer CovXZ { float cov_xz[]; };
layout(binding = 6) buffer CovYY { float cov_yy[]; };
layout(binding = 7) buffer CovYZ { float cov_yz[]; };
layout(binding = 8) buffer CovZZ { float cov_zz[]; };

layout(push_constant) uniform PlaceParams {
    uint n;
    uint mean_y_offset;
    uint mean_z_offset;
    uint cov_xy_offset;
    uint cov_xz_offset;
    uint cov_yy_offset;
    uint cov_yz_offset;
    uint cov_zz_offset;
    float m[12];
} params;

// Row r of M's 3×3 part times v.
float row_dot(uint r, vec3 v) {
    precise float x = params.m[4u * r] * v.x;
    x += params.m[4u * r + 1u] * v.y;
    x += params.m[4u * r + 2u] * v.z;
    return x;
}

void main() {
    uint i = linear_invocation_id();
    if (i >= params.n) {
        return;
    }
    vec3 p = vec3(mean_x[i], mean_y[params.mean_y_offset + i], mean_z[params.mean_z_offset + i]);
    precise float px = row_dot(0u, p) + params.m[3];
    precise float py = row_dot(1u, p) + params.m[7];
    precise float pz = row_dot(2u, p) + params.m[11];
    mean_x[i] = px;
    mean_y[params.mean_y_offset + i] = py;
    mean_z[params.mean_z_offset + i] = pz;
    float xx = cov_xx[i];
    float xy = cov_xy[params.cov_xy_offset + i];
    float xz = cov_xz[params.cov_xz_offset + i];
    float yy = cov_yy[params.cov_yy_offset + i];
    float yz = cov_yz[params.cov_yz_offset + i];
    float zz = cov_zz[params.cov_zz_offset + i];
    // A = Σ·Mᵀ column by column (Σ symmetric: row r of M times Σ's columns), then M·A.
    vec3 a0 = vec3(row_dot(0u, vec3(xx, xy, xz)), row_dot(0u, vec3(xy, yy, yz)), row_dot(0u, vec3(xz, yz, zz)));
    vec3 a1 = vec3(row_dot(1u, vec3(xx, xy, xz)), row_dot(1u, vec3(xy, yy, yz)), row_dot(1u, vec3(xz, yz, zz)));
    vec3 a2 = vec3(row_dot(2u, vec3(xx, xy, xz)), row_dot(2u, vec3(xy, yy, yz)), row_dot(2u, vec3(xz, yz, zz)));
    cov_xx[i] = row_dot(0u, a0);
    cov_xy[params.cov_xy_offset + i] = row_dot(0u, a1);
    cov_xz[params.cov_xz_offset + i] = row_dot(0u, a2);
    cov_yy[params.cov_yy_offset + i] = row_dot(1u, a1);
    cov_yz[params.cov_yz_offset + i] = row_dot(1u, a2);
    cov_zz[params.cov_zz_offset + i] = row_dot(2u, a2);
}
