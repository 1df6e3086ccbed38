#version 450
// Pack of a planar premultiplied RGBA float image [4][P] (the composite's Rgba) into the texels
// of a host's image, row-major, tightly packed, for a buffer-to-image copy. One pixel per
// invocation, 256 per workgroup, tiled past 65,535 workgroups.
// PACK_RGBA8 (R8G8B8A8_UNORM): one word per pixel, byte 0 red, each channel
// uint(clamp(x, 0, 1) · 255 + 0.5), NaN as 0 (the PNG writers' rounding).
// PACK_RGBA16F (R16G16B16A16_SFLOAT): two words per pixel, packHalf2x16(r, g), packHalf2x16(b, a).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

// Each plane is bound on its own (see splat/composite.comp), plane k starting `*_offset`
// elements into its binding.
layout(binding = 0) readonly buffer Red { float red[]; };
layout(binding = 1) readonly buffer Green { float green[]; };
layout(binding = 2) readonly buffer Blue { float blue[]; };
layout(binding = 3) readonly buffer Alpha { float alpha[]; };
layout(binding = 4) writeonly buffer Texels { uint texels[]; };

layout(push_constant) uniform PackRgbaParams {
    uint pixel_count;
    uint green_offset;
    uint blue_offset;
    uint alpha_offset;
} params;

#include "unorm8.glsl"

void main() {
    uint p = linear_invocation_id();
    uint n = params.pixel_count;
    if (p >= n) {
        return;
    }
    vec4 v = vec4(red[p], green[params.green_offset + p], blue[params.blue_offset + p], alpha[params.alpha_offset + p]);
#ifdef PACK_RGBA8
    texels[p] = to_byte(v.r) | (to_byte(v.g) << 8) | (to_byte(v.b) << 16) | (to_byte(v.a) << 24);
#elif defined(PACK_RGBA16F)
    texels[2u * p] = packHalf2x16(v.rg);
    texels[2u * p + 1u] = packHalf2x16(v.ba);
#else
#error "define PACK_RGBA8 or PACK_RGBA16F"
#endif
}
