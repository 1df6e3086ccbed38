#version 450
// Compositing outputs of a render over background 0 (one invocation per pixel, 256 per
// workgroup, tiled past 65,535 workgroups). Inputs: the premultiplied colour planes (the
// rasterizer's image, Σ w c), FinalT [P], DepthSum [P] (Σ w z) and Background [3].
// Outputs: the baked planes = premultiplied + T·background (the rasterizer's own expression
// acc + t·bg); the RGBA planes (premultiplied, then alpha 1 − T); Depth [P] = Σ w z / (1 − T),
// the expected view depth of what the pixel shows, +inf where nothing reaches it (1 − T = 0).
// Every plane is bound on its own (the planes of one large image together can pass
// maxStorageBufferRange); a plane starts `*_offset` elements into its binding, whose own offset
// is rounded down to the device's storage-buffer offset alignment.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer PremultipliedR { float premultiplied_r[]; };
layout(binding = 1) readonly buffer PremultipliedG { float premultiplied_g[]; };
layout(binding = 2) readonly buffer PremultipliedB { float premultiplied_b[]; };
layout(binding = 3) readonly buffer FinalT { float final_t[]; };
layout(binding = 4) readonly buffer DepthSum { float depth_sum[]; };
layout(binding = 5) readonly buffer Background { float background[]; };
layout(binding = 6) writeonly buffer BakedR { float baked_r[]; };
layout(binding = 7) writeonly buffer BakedG { float baked_g[]; };
layout(binding = 8) writeonly buffer BakedB { float baked_b[]; };
layout(binding = 9) writeonly buffer RgbaR { float rgba_r[]; };
layout(binding = 10) writeonly buffer RgbaG { float rgba_g[]; };
layout(binding = 11) writeonly buffer RgbaB { float rgba_b[]; };
layout(binding = 12) writeonly buffer RgbaA { float rgba_a[]; };
layout(binding = 13) writeonly buffer Depth { float depth[]; };

layout(push_constant) uniform CompositeParams {
    uint pixel_count;
    // Element offsets of planes 1.. of the three-plane and four-plane buffers in their bindings.
    uint premultiplied_g_offset;
    uint premultiplied_b_offset;
    uint baked_g_offset;
    uint baked_b_offset;
    uint rgba_g_offset;
    uint rgba_b_offset;
    uint rgba_a_offset;
} params;

void main() {
    uint p = linear_invocation_id();
    uint n = params.pixel_count;
    if (p >= n) {
        return;
    }
    float t = final_t[p];
    vec3 v = vec3(premultiplied_r[p], premultiplied_g[params.premultiplied_g_offset + p],
                  premultiplied_b[params.premultiplied_b_offset + p]);
    baked_r[p] = v.r + t * background[0];
    baked_g[params.baked_g_offset + p] = v.g + t * background[1];
    baked_b[params.baked_b_offset + p] = v.b + t * background[2];
    rgba_r[p] = v.r;
    rgba_g[params.rgba_g_offset + p] = v.g;
    rgba_b[params.rgba_b_offset + p] = v.b;
    float alpha = 1.0 - t;
    rgba_a[params.rgba_a_offset + p] = alpha;
    depth[p] = alpha > 0.0 ? depth_sum[p] / alpha : uintBitsToFloat(0x7f800000u);
}
