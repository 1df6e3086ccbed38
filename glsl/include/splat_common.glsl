// Shared by the splatting kernels: the EWA projection's camera parameters and its forward
// math (DESIGN §6), kept in one place so forward and adjoint cannot drift apart.
#ifndef TEXAVATARS_SPLAT_COMMON_GLSL
#define TEXAVATARS_SPLAT_COMMON_GLSL

#define SPLAT_TILE 16u

layout(push_constant) uniform ProjectParams {
    vec4 view_row0;
    vec4 view_row1;
    vec4 view_row2;
    float fx;
    float fy;
    float cx;
    float cy;
    float near_plane;
    float far_plane;
    float eps2d;
    uint n;
    uint width;
    uint height;
    uint tiles_x;
    uint tiles_y;
} params;

bool all_finite3(vec3 v) {
    return !any(isnan(v)) && !any(isinf(v));
}

mat3 view_rotation() {
    // GLSL matrices are column-major: column j holds R[.][j].
    return mat3(vec3(params.view_row0.x, params.view_row1.x, params.view_row2.x),
                vec3(params.view_row0.y, params.view_row1.y, params.view_row2.y),
                vec3(params.view_row0.z, params.view_row1.z, params.view_row2.z));
}

vec3 view_translation() {
    return vec3(params.view_row0.w, params.view_row1.w, params.view_row2.w);
}

// x/z limits of the Jacobian clamp: (negative x, positive x, negative y, positive y).
vec4 jacobian_limits() {
    float tan_x = 0.5 * float(params.width) / params.fx;
    float tan_y = 0.5 * float(params.height) / params.fy;
    return vec4(params.cx / params.fx + 0.3 * tan_x, (float(params.width) - params.cx) / params.fx + 0.3 * tan_x,
                params.cy / params.fy + 0.3 * tan_y, (float(params.height) - params.cy) / params.fy + 0.3 * tan_y);
}

mat3 symmetric(float xx, float xy, float xz, float yy, float yz, float zz) {
    return mat3(vec3(xx, xy, xz), vec3(xy, yy, yz), vec3(xz, yz, zz));
}

#endif
