#version 450
// FLAME linear blend skinning, one vertex per invocation (contract:
// engine/src/kernels/flame.rs): x = Base[v] + ExprDirs[:, v]^T . expr + PoseDirs[:, v]^T . features,
// then sum_k w[v][k] (R_k x + t_k) + translation, with the transforms and features that
// flame/transforms.comp left in Scratch. Output Vertices [V][3], tight.
// 64 lanes: FLAME's 5,023 vertices still spread over ~80 workgroups.
#define LOCAL_SIZE_X 64u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "flame_common.glsl"

layout(binding = 0) readonly buffer Base { float base[]; };          // [V][3]
layout(binding = 1) readonly buffer ExprDirs { float expr_dirs[]; }; // [V][3][E] or [E][V*3]
layout(binding = 2) readonly buffer PoseDirs { float pose_dirs[]; }; // [36][V*3]
layout(binding = 3) readonly buffer Weights { float weights[]; };    // [V][5]
layout(binding = 4) readonly buffer Frame { float frame[]; };
layout(binding = 5) readonly buffer Scratch { float scratch[]; };
layout(binding = 6) writeonly buffer Vertices { float vertices[]; }; // [V][3]

layout(push_constant) uniform FlameSkinParams {
    uint vertices;
    uint n_expr;
    // ExprDirs[e][v*3 + c] is at e * expr_stride_e + (3v + c) * expr_stride_vc: (1, E) as given
    // ([V][3][E]: one contiguous row per invocation, for CPU drivers), (3V, 1) transposed
    // ([E][V*3]: a subgroup reads contiguous floats, for GPUs).
    uint expr_stride_e;
    uint expr_stride_vc;
} params;

void main() {
    uint v = linear_invocation_id();
    if (v >= params.vertices) {
        return;
    }
    uint n_expr = params.n_expr;
    vec3 x = vec3(base[3u * v], base[3u * v + 1u], base[3u * v + 2u]);
    uint se = params.expr_stride_e;
    uint svc = params.expr_stride_vc;
    uint row = 3u * v * svc;
    for (uint e = 0u; e < n_expr; ++e) {
        uint at = row + e * se;
        x += frame[e] * vec3(expr_dirs[at], expr_dirs[at + svc], expr_dirs[at + 2u * svc]);
    }
    uint stride = 3u * params.vertices;
    for (uint f = 0u; f < FLAME_FEATURES; ++f) {
        uint at = f * stride + 3u * v;
        x += scratch[FLAME_FEATURES_AT + f] * vec3(pose_dirs[at], pose_dirs[at + 1u], pose_dirs[at + 2u]);
    }
    // Blend the transforms, then apply once: the same sum as blending the transformed points.
    mat3 m = mat3(0.0);
    vec3 t = vec3(0.0);
    for (uint k = 0u; k < FLAME_JOINTS; ++k) {
        uint at = FLAME_TRANSFORM_FLOATS * k;
        float w = weights[FLAME_JOINTS * v + k];
        // Scratch is row-major; mat3() takes columns.
        m += w * mat3(scratch[at], scratch[at + 3u], scratch[at + 6u], scratch[at + 1u], scratch[at + 4u],
                      scratch[at + 7u], scratch[at + 2u], scratch[at + 5u], scratch[at + 8u]);
        t += w * vec3(scratch[at + 9u], scratch[at + 10u], scratch[at + 11u]);
    }
    uint at = n_expr + FLAME_FRAME_TRANSLATION_AT;
    vec3 y = m * x + t + vec3(frame[at], frame[at + 1u], frame[at + 2u]);
    vertices[3u * v] = y.x;
    vertices[3u * v + 1u] = y.y;
    vertices[3u * v + 2u] = y.z;
}
