#version 450
// Face frames: J_f = [v1 - v0, v2 - v0, n / sqrt(max(|n|, 1e-20))] as columns, n = (v1 - v0) x
// (v2 - v0), written row-major: Jacobians[9 f + 3 r + c] = J_f[r][c]. A zero-area face gets
// a finite frame (the clamp keeps the third column at zero, not NaN). A face with a vertex
// index >= vertices is a caller bug; it gets a NaN frame instead of reading out of bounds.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Vertices { float vertices[]; };  // [V][3]
layout(binding = 1) readonly buffer Faces { uint faces[]; };         // [F][3]
layout(binding = 2) writeonly buffer Jacobians { float jacobians[]; };

layout(push_constant) uniform FaceJacobianParams {
    uint faces;
    uint vertices;
} params;

vec3 vertex(uint i) {
    return vec3(vertices[3u * i], vertices[3u * i + 1u], vertices[3u * i + 2u]);
}

void main() {
    uint f = linear_invocation_id();
    if (f >= params.faces) {
        return;
    }
    uvec3 corner = uvec3(faces[3u * f], faces[3u * f + 1u], faces[3u * f + 2u]);
    if (any(greaterThanEqual(corner, uvec3(params.vertices)))) {
        for (uint k = 0u; k < 9u; ++k) {
            jacobians[9u * f + k] = uintBitsToFloat(0x7FC00000u);
        }
        return;
    }
    vec3 v0 = vertex(corner.x);
    vec3 e1 = vertex(corner.y) - v0;
    vec3 e2 = vertex(corner.z) - v0;
    vec3 n = cross(e1, e2);
    vec3 e3 = n / sqrt(max(length(n), 1e-20));
    for (uint r = 0u; r < 3u; ++r) {
        jacobians[9u * f + 3u * r] = e1[r];
        jacobians[9u * f + 3u * r + 1u] = e2[r];
        jacobians[9u * f + 3u * r + 2u] = e3[r];
    }
}
