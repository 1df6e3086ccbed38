#version 450
// FMA throughput probe (benchmarks only): every invocation runs `rounds` rounds of 8
// independent vec4 FMAs (64 FLOP per round) on registers, then stores one value so the work
// is kept. No memory traffic inside the loop, so the rate it reaches is the device's achievable
// float32 FMA throughput: the ceiling the decoder kernels' GFLOP/s are reported against.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) writeonly buffer Sink { float sink[]; };

layout(push_constant) uniform FmaPeakParams {
    uint n;
    uint rounds;
    // x ← x·scale + offset converges (|scale| < 1) instead of overflowing or going subnormal,
    // and, being push constants, the two cannot be folded away at compile time.
    float scale;
    float offset;
} params;

void main() {
    uint i = linear_invocation_id();
    if (i >= params.n) {
        return;
    }
    float seed = float(i & 1023u) * 1e-3;
    vec4 acc[8];
    for (int k = 0; k < 8; ++k) {
        acc[k] = vec4(seed + float(k), seed - float(k), seed * float(k), seed + 0.5);
    }
    vec4 s = vec4(params.scale);
    vec4 o = vec4(params.offset);
    for (uint r = 0u; r < params.rounds; ++r) {
        for (int k = 0; k < 8; ++k) {
            acc[k] = fma(acc[k], s, o);
        }
    }
    vec4 total = vec4(0.0);
    for (int k = 0; k < 8; ++k) {
        total += acc[k];
    }
    sink[i] = total.x + total.y + total.z + total.w;
}
