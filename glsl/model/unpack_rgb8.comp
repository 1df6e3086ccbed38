#version 450
// Interleaved RGB8 (3 bytes per pixel, little-endian packed into uint words, row-major) to a
// planar float image [3][pixels] in [0, 1]: Image[c * pixels + i] = byte(3 i + c) / 255.
// Training targets stay resident as bytes (4x less memory than floats) and are unpacked into
// one float image per iteration.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer Packed { uint packed_bytes[]; };
layout(binding = 1) writeonly buffer Image { float image[]; };

layout(push_constant) uniform UnpackParams {
    uint pixels;
} params;

float byte_at(uint b) {
    return float((packed_bytes[b >> 2u] >> ((b & 3u) * 8u)) & 0xFFu) * (1.0 / 255.0);
}

void main() {
    uint i = linear_invocation_id();
    uint n = params.pixels;
    if (i >= n) {
        return;
    }
    for (uint c = 0u; c < 3u; ++c) {
        image[c * n + i] = byte_at(3u * i + c);
    }
}
