#version 450
// Face frames, written row-major: Jacobians[9 f + 3 r + c] = J_f[r][c].
// Default (the paper's Jacobian): J_f = [v1 - v0, v2 - v0, n / sqrt(max(|n|, 1e-20))] as columns,
// n = (v1 - v0) x (v2 - v0). A zero-area face gets a finite frame (the clamp keeps the third
// column at zero, not NaN).
// FACE_FRAME_SCALED_ROTATION (GaussianAvatars' frame, the deformation ablation): J_f = k R with
// R = [t, b, n_hat] (t = e1 / |e1|, n_hat = n / |n|, b = n_hat x t: orthonormal, right-handed) and
// k = (|e1| + |b . e2|) / 2, the mean of one edge and the height over it. A degenerate face
// (|e1| or |n| below 1e-20) gets the frame k I, finite.
// A face with a vertex index >= vertices is a caller bug; it gets a NaN frame instead of reading
// out of bounds.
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
#ifdef FACE_FRAME_SCALED_ROTATION
    float e1_len = length(e1);
    float n_len = length(n);
    mat3 J;
    if (e1_len < 1e-20 || n_len < 1e-20) {
        float k = 0.5 * (e1_len + length(e2));
        J = mat3(k);
    } else {
        vec3 t = e1 / e1_len;
        vec3 n_hat = n / n_len;
        vec3 b = cross(n_hat, t);
        float k = 0.5 * (e1_len + abs(dot(b, e2)));
        J = mat3(k * t, k * b, k * n_hat);
    }
    for (uint r = 0u; r < 3u; ++r) {
        for (uint c = 0u; c < 3u; ++c) {
            jacobians[9u * f + 3u * r + c] = J[c][r];
        }
    }
#else
    vec3 e3 = n / sqrt(max(length(n), 1e-20));
    for (uint r = 0u; r < 3u; ++r) {
        jacobians[9u * f + 3u * r] = e1[r];
        jacobians[9u * f + 3u * r + 1u] = e2[r];
        jacobians[9u * f + 3u * r + 2u] = e3[r];
    }
#endif
}
