#version 450
// Present pack: planar RGB float [3][H][W] -> one 8-bit RGBA or BGRA word per pixel [H][W]
// (byte 0 first in memory), for a copy into a swapchain image. Each channel is
// uint(clamp(x, 0, 1) * 255 + 0.5), NaN as 0 (the PNG writers' rounding); alpha is 255.
// One pixel per invocation, 256 per workgroup, tiled past 65,535 workgroups.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

// The three planes are bound separately (one binding of a whole large image can pass
// maxStorageBufferRange); a plane starts `*_offset` elements into its binding, whose own offset
// is rounded down to the device's storage-buffer offset alignment.
layout(binding = 0) readonly buffer Red { float red[]; };
layout(binding = 1) readonly buffer Green { float green[]; };
layout(binding = 2) readonly buffer Blue { float blue[]; };
layout(binding = 3) writeonly buffer Pixels { uint pixels[]; };

layout(push_constant) uniform PackParams {
    uint pixel_count;
    // 1: blue in byte 0 (B8G8R8A8 formats), 0: red in byte 0.
    uint blue_first;
    uint green_offset;
    uint blue_offset;
} params;

#include "unorm8.glsl"

void main() {
    uint p = linear_invocation_id();
    uint n = params.pixel_count;
    if (p >= n) {
        return;
    }
    uint r = to_byte(red[p]);
    uint g = to_byte(green[params.green_offset + p]);
    uint b = to_byte(blue[params.blue_offset + p]);
    uint first = params.blue_first != 0u ? b : r;
    uint third = params.blue_first != 0u ? r : b;
    pixels[p] = first | (g << 8) | (third << 16) | (255u << 24);
}
