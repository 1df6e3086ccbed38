#version 450
// Per-texel frames from the deformed mesh: for texel i covered by face f with barycentrics b,
// Frames[k][i] = J_f row-major (k < 9) and T = b0 v0 + b1 v1 + b2 v2 (k = 9..11); planar
// [12][n]. Uncovered texels (TexelFaces[i] = 0xFFFFFFFF) get the identity frame and T = 0.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Jacobians { float jacobians[]; };          // [F][9]
layout(binding = 1) readonly buffer Vertices { float vertices[]; };            // [V][3]
layout(binding = 2) readonly buffer Faces { uint faces[]; };                   // [F][3]
layout(binding = 3) readonly buffer TexelFaces { uint texel_faces[]; };        // [n]
layout(binding = 4) readonly buffer TexelBarycentrics { float texel_bary[]; }; // [n][3]
layout(binding = 5) writeonly buffer Frames { float frames[]; };               // [12][n]

layout(push_constant) uniform TexelFrameParams {
    uint n;
} params;

vec3 vertex(uint v) {
    return vec3(vertices[3u * v], vertices[3u * v + 1u], vertices[3u * v + 2u]);
}

void main() {
    uint i = linear_invocation_id();
    uint n = params.n;
    if (i >= n) {
        return;
    }
    uint f = texel_faces[i];
    if (f == 0xFFFFFFFFu) {
        for (uint k = 0u; k < 12u; ++k) {
            frames[k * n + i] = (k == 0u || k == 4u || k == 8u) ? 1.0 : 0.0;
        }
        return;
    }
    for (uint k = 0u; k < 9u; ++k) {
        frames[k * n + i] = jacobians[9u * f + k];
    }
    vec3 b = vec3(texel_bary[3u * i], texel_bary[3u * i + 1u], texel_bary[3u * i + 2u]);
    vec3 t = b.x * vertex(faces[3u * f]) + b.y * vertex(faces[3u * f + 1u]) + b.z * vertex(faces[3u * f + 2u]);
    frames[9u * n + i] = t.x;
    frames[10u * n + i] = t.y;
    frames[11u * n + i] = t.z;
}
