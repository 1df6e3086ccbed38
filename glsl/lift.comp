#version 450
// Lift texel-local Gaussians to global space, one texel per invocation; planar maps, channel
// c of texel i at [c * n + i]:
//   Local  [10][n]: mu_local 0..2, quat (w,x,y,z, unnormalized) 3..6, log_scale 7..9 — the
//                   first 10 channels of the geometry decoder's output
//   Frames [12][n]: J row-major 0..8 (J[r][c] at 3r + c), position T 9..11
//   Lifted  [9][n]: cov6 (xx,xy,xz,yy,yz,zz) 0..5, mu 6..8 — the first 9 payload channels
// mu = J mu_local + T; cov = J R S S^T R^T J^T with S = diag(exp(log_scale)).
// LIFT_BACKWARD: from d_Lifted (d_cov6 counts off-diagonals once, d_mu) to d_Local (d_mu_local,
// d_quat through the normalization, d_log_scale); J and T get no gradient.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "lift_math.glsl"

layout(binding = 0) readonly buffer Local { float local_map[]; };
layout(binding = 1) readonly buffer Frames { float frames[]; };
#ifdef LIFT_BACKWARD
layout(binding = 2) readonly buffer LiftedGrad { float d_lifted[]; };
layout(binding = 3) writeonly buffer LocalGrad { float d_local[]; };
#else
layout(binding = 2) writeonly buffer Lifted { float lifted[]; };
#endif

layout(push_constant) uniform LiftParams {
    uint n;
} params;

float channel(uint c, uint i) {
    return local_map[c * params.n + i];
}

void main() {
    uint i = linear_invocation_id();
    uint n = params.n;
    if (i >= n) {
        return;
    }
    mat3 J;
    for (uint r = 0u; r < 3u; ++r) {
        for (uint c = 0u; c < 3u; ++c) {
            J[c][r] = frames[(3u * r + c) * n + i];
        }
    }
    vec3 mu_local = vec3(channel(0u, i), channel(1u, i), channel(2u, i));
    vec4 q = vec4(channel(3u, i), channel(4u, i), channel(5u, i), channel(6u, i));
    vec3 log_scale = vec3(channel(7u, i), channel(8u, i), channel(9u, i));
    float q_norm = length(q);
    vec4 qn = q / q_norm;
    mat3 R = rotation_from_unit_quat(qn);
    vec3 d = exp(2.0 * log_scale);  // S S^T
#ifndef LIFT_BACKWARD
    mat3 M = R * mat3(d.x, 0.0, 0.0, 0.0, d.y, 0.0, 0.0, 0.0, d.z) * transpose(R);
    vec3 T = vec3(frames[9u * n + i], frames[10u * n + i], frames[11u * n + i]);
    vec3 mu = J * mu_local + T;
    mat3 cov = J * M * transpose(J);
    lifted[0u * n + i] = cov[0][0];
    lifted[1u * n + i] = cov[1][0];
    lifted[2u * n + i] = cov[2][0];
    lifted[3u * n + i] = cov[1][1];
    lifted[4u * n + i] = cov[2][1];
    lifted[5u * n + i] = cov[2][2];
    lifted[6u * n + i] = mu.x;
    lifted[7u * n + i] = mu.y;
    lifted[8u * n + i] = mu.z;
#else
    float g[9];
    for (uint c = 0u; c < 9u; ++c) {
        g[c] = d_lifted[c * n + i];
    }
    // Symmetric G with sum(G ∘ cov) equal to the loss: off-diagonals carry half each.
    mat3 G = mat3(g[0], 0.5 * g[1], 0.5 * g[2],
                  0.5 * g[1], g[3], 0.5 * g[4],
                  0.5 * g[2], 0.5 * g[4], g[5]);
    vec3 d_mu = vec3(g[6], g[7], g[8]);
    vec3 d_mu_local = transpose(J) * d_mu;
    mat3 dM = transpose(J) * G * J;
    // M = R D R^T: dR = 2 dM R D, dD = diag(R^T dM R), d log_scale = 2 D dD.
    mat3 D = mat3(d.x, 0.0, 0.0, 0.0, d.y, 0.0, 0.0, 0.0, d.z);
    mat3 dR = 2.0 * dM * R * D;
    mat3 RtdMR = transpose(R) * dM * R;
    vec3 d_log_scale = 2.0 * d * vec3(RtdMR[0][0], RtdMR[1][1], RtdMR[2][2]);
    float w = qn.x, x = qn.y, y = qn.z, z = qn.w;
    // dR[c][r] is the gradient of R's row r, column c.
    #define DR(r, c) dR[c][r]
    float dw = 2.0 * (-z * DR(0, 1) + y * DR(0, 2) + z * DR(1, 0) - x * DR(1, 2) - y * DR(2, 0) + x * DR(2, 1));
    float dx = 2.0 * (y * DR(0, 1) + z * DR(0, 2) + y * DR(1, 0) - 2.0 * x * DR(1, 1) - w * DR(1, 2)
                      + z * DR(2, 0) + w * DR(2, 1) - 2.0 * x * DR(2, 2));
    float dy = 2.0 * (-2.0 * y * DR(0, 0) + x * DR(0, 1) + w * DR(0, 2) + x * DR(1, 0) + z * DR(1, 2)
                      - w * DR(2, 0) + z * DR(2, 1) - 2.0 * y * DR(2, 2));
    float dz = 2.0 * (-2.0 * z * DR(0, 0) - w * DR(0, 1) + x * DR(0, 2) + w * DR(1, 0) - 2.0 * z * DR(1, 1)
                      + y * DR(1, 2) + x * DR(2, 0) + y * DR(2, 1));
    vec4 d_qn = vec4(dw, dx, dy, dz);
    vec4 d_q = (d_qn - qn * dot(qn, d_qn)) / q_norm;
    d_local[0u * n + i] = d_mu_local.x;
    d_local[1u * n + i] = d_mu_local.y;
    d_local[2u * n + i] = d_mu_local.z;
    d_local[3u * n + i] = d_q.x;
    d_local[4u * n + i] = d_q.y;
    d_local[5u * n + i] = d_q.z;
    d_local[6u * n + i] = d_q.w;
    d_local[7u * n + i] = d_log_scale.x;
    d_local[8u * n + i] = d_log_scale.y;
    d_local[9u * n + i] = d_log_scale.z;
#endif
}
