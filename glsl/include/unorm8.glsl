// A float channel as an 8-bit UNORM byte, the rounding the PNG writers use:
// uint(clamp(x, 0, 1) * 255 + 0.5), NaN as 0. Shared by present_pack.comp and
// splat/pack_rgba.comp, mirrored by to_byte in engine/src/kernels/present.rs and
// engine/src/kernels/splat/pack_rgba.rs.
#ifndef TEXAVATARS_UNORM8_GLSL
#define TEXAVATARS_UNORM8_GLSL

uint to_byte(float x) {
    // isnan first: clamp(NaN) is undefined in GLSL.
    return isnan(x) ? 0u : uint(clamp(x, 0.0, 1.0) * 255.0 + 0.5);
}

#endif
