#version 450
// The records pack of the RASTER_FETCH rasterizer (rasterize.comp, rasterize_backward.comp):
// one invocation per Gaussian writes its Records (RecordsOut [N][3] vec4) with record(), the rule
// the staged kernels apply when they stage a Gaussian, so both load paths read the same floats:
// (x, y, conic a, conic b), (conic c, opacity, cull, value 0), (values 1..4, zero-padded).
// Inputs as in glsl/include/raster_common.glsl, less the per-tile ones (RASTER_PACK).
#define RASTER_PACK
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "raster_common.glsl"

layout(binding = 25) writeonly buffer RecordsOut { vec4 records_out[]; };

void main() {
    uint g = linear_invocation_id();
    if (g >= params.n) {
        return;
    }
    vec2 mean;
    vec3 conic;
    float opacity;
    float cull;
    float value[PLANES];
    record(g, mean, conic, opacity, cull, value);
    float rest[4] = float[4](0.0, 0.0, 0.0, 0.0);
    for (uint k = 1u; k < PLANES; ++k) {
        rest[k - 1u] = value[k];
    }
    records_out[3u * g] = vec4(mean, conic.xy);
    records_out[3u * g + 1u] = vec4(conic.z, opacity, cull, value[0]);
    records_out[3u * g + 2u] = vec4(rest[0], rest[1], rest[2], rest[3]);
}
