#version 450
// FLAME per-frame transforms, one workgroup (contract: engine/src/kernels/flame.rs). Rest
// joints J = JointBase + JointExprDirs . expr, one row of the 15 per invocation; then one
// invocation does Rodrigues for the five rotations, the 36 pose features, the kinematic chain
// (parents [-1, 0, 1, 1, 1], joint-relative translations) and the rest-relative transforms
// x -> R_world (x - J) + t_world, all written to Scratch (layout in flame_common.glsl).
#define LOCAL_SIZE_X 16u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "flame_common.glsl"

layout(binding = 0) readonly buffer Frame { float frame[]; };
layout(binding = 1) readonly buffer JointBase { float joint_base[]; };          // [5][3]
layout(binding = 2) readonly buffer JointExprDirs { float joint_expr_dirs[]; }; // [5][3][E]
layout(binding = 3) writeonly buffer Scratch { float scratch[]; };

layout(push_constant) uniform FlameTransformsParams {
    uint n_expr;
} params;

shared float rest_joints[3u * FLAME_JOINTS];

// (sin a, cos a). Vulkan promises GLSL's sin/cos only an absolute error of 2^-11 (on
// [-pi, pi]), far from the float32 contract, so: Cody-Waite reduction by pi/2 (a three-part
// constant, exact for |a| < 2^15 quarter turns) and Cephes' minimax polynomials on
// [-pi/4, pi/4], a few ulp on any device.
vec2 sin_cos(float a) {
    float k = round(a * 0.63661977236758134);
    precise float r = a - k * 1.5703125;
    r = r - k * 4.837512969970703125e-4;
    r = r - k * 7.54978995489188216e-8;
    float z = r * r;
    float s = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * -1.9515295891e-4));
    float c = 1.0 - 0.5 * z + z * z * (4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5));
    switch (int(k) & 3) {
        case 0: return vec2(s, c);
        case 1: return vec2(c, -s);
        case 2: return vec2(-s, -c);
        default: return vec2(-c, s);
    }
}

// Rodrigues' R - I = sin(t) K + (1 - cos(t)) K^2 (K the cross-product matrix of the unit
// axis), kept without the identity so the pose features R - I do not lose their low bits
// to a float32 "1 + small - 1". Half-angle forms avoid 1 - cos(t)'s cancellation. No
// epsilon is added to the angle: a zero rotation is the identity exactly.
mat3 rotation_minus_identity(vec3 axis_angle) {
    float theta = length(axis_angle);
    if (theta == 0.0) {
        return mat3(0.0);
    }
    vec3 n = axis_angle / theta;
    vec2 half_angle = sin_cos(0.5 * theta);
    float sin_theta = 2.0 * half_angle.x * half_angle.y;
    float versine = 2.0 * half_angle.x * half_angle.x;
    mat3 k = mat3(0.0, n.z, -n.y, -n.z, 0.0, n.x, n.y, -n.x, 0.0);  // columns
    return sin_theta * k + versine * (k * k);
}

vec3 frame_vec3(uint at) {
    return vec3(frame[at], frame[at + 1u], frame[at + 2u]);
}

void main() {
    uint row = gl_LocalInvocationID.x;
    uint n_expr = params.n_expr;
    if (row < 3u * FLAME_JOINTS) {
        float acc = joint_base[row];
        for (uint e = 0u; e < n_expr; ++e) {
            acc += joint_expr_dirs[row * n_expr + e] * frame[e];
        }
        rest_joints[row] = acc;
    }
    barrier();
    if (row != 0u) {
        return;
    }
    vec3 rest[FLAME_JOINTS];
    mat3 world_r[FLAME_JOINTS];
    vec3 world_t[FLAME_JOINTS];
    for (uint j = 0u; j < FLAME_JOINTS; ++j) {
        rest[j] = vec3(rest_joints[3u * j], rest_joints[3u * j + 1u], rest_joints[3u * j + 2u]);
        mat3 a = rotation_minus_identity(frame_vec3(n_expr + 3u * j));
        if (j > 0u) {
            for (uint r = 0u; r < 3u; ++r) {
                for (uint c = 0u; c < 3u; ++c) {
                    scratch[FLAME_FEATURES_AT + 9u * (j - 1u) + 3u * r + c] = a[c][r];
                }
            }
        }
        mat3 local_r = a + mat3(1.0);
        if (j == 0u) {
            world_r[0] = local_r;
            world_t[0] = rest[0];
        } else {
            uint p = j == 1u ? 0u : 1u;
            world_r[j] = world_r[p] * local_r;
            world_t[j] = world_t[p] + world_r[p] * (rest[j] - rest[p]);
        }
        vec3 t = world_t[j] - world_r[j] * rest[j];
        for (uint r = 0u; r < 3u; ++r) {
            for (uint c = 0u; c < 3u; ++c) {
                scratch[FLAME_TRANSFORM_FLOATS * j + 3u * r + c] = world_r[j][c][r];
            }
            scratch[FLAME_TRANSFORM_FLOATS * j + 9u + r] = t[r];
        }
    }
}
