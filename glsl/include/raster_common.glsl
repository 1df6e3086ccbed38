// What splat/rasterize.comp and splat/rasterize_backward.comp share (DESIGN §6): push constants,
// the per-Gaussian inputs, the rule by which a pixel reads a Gaussian, and the pixel layout.
// Inputs: TileRanges [tiles] = [first, end) into Values (sorted Gaussian ids); per Gaussian
// Means2d [N] (vec2), Conics [N][3], Opacities [N], Colors planar [CHANNELS][N] and, with
// RASTER_DEPTH, Depths [N]; Background [CHANNELS].
// A Gaussian with any non-finite input reads as transparent (never reaches an image or a gradient).
// Loads: the staged kernels copy each batch of a tile's Gaussians into shared memory (stage()).
// RASTER_FETCH (devices whose storage and shared-memory loads run lane by lane, i.e. CPU
// drivers: on llvmpipe such a load is a loop over the lanes with a branch each unless the
// compiler proves its address constant; a texel fetch is one gather): nothing is staged; each
// entry's Gaussian is three RGBA32F texels of Records at the id read from Values as an R32UI
// texel. rasterize_pack.comp (RASTER_PACK) writes Records per Gaussian with record(), the rule
// the staging applies, so both paths read the same floats.
#ifndef TEXAVATARS_RASTER_COMMON_GLSL
#define TEXAVATARS_RASTER_COMMON_GLSL

#ifndef CHANNELS
#error "CHANNELS must be defined"
#endif
#ifdef RASTER_DEPTH
#define PLANES (CHANNELS + 1)
#else
#define PLANES CHANNELS
#endif
#define SPLAT_TILE 16u
#define BATCH 128u
#define MAX_ALPHA 0.99
#define MIN_ALPHA (1.0 / 255.0)
#define MIN_TRANSMITTANCE 1e-4

layout(push_constant) uniform RasterizeParams {
    uint n;        // Gaussians: the stride of the planar colours
    uint width;
    uint height;
    uint tiles_x;
    uint partials_per_slot;  // the fetch adjoint's partials per intersection (one per subgroup)
#ifdef HOST_DEPTH
    // The host's depth value d at a pixel is view depth z = d when host_linear is 1, else
    // z = host_a / (host_b + host_c * d): every perspective convention (standard or reversed Z,
    // finite or infinite far plane) in one form, the constants computed on the host in float64.
    uint host_linear;
    float host_a;
    float host_b;
    float host_c;
#endif
} params;

#ifndef RASTER_PACK
layout(binding = 0) readonly buffer TileRanges { uvec2 tile_ranges[]; };
layout(binding = 6) readonly buffer Background { float background[]; };
#endif
#ifdef RASTER_FETCH
layout(binding = 1) uniform utextureBuffer Values;
layout(binding = 2) uniform textureBuffer Records;
#else
#ifndef RASTER_PACK
layout(binding = 1) readonly buffer Values { uint sorted_ids[]; };
#endif
layout(binding = 2) readonly buffer Means2d { vec2 means2d[]; };
layout(binding = 3) readonly buffer Conics { float conics[]; };
layout(binding = 4) readonly buffer Opacities { float opacities[]; };
layout(binding = 5) readonly buffer Colors { float colors[]; };
#ifdef RASTER_DEPTH
layout(binding = 7) readonly buffer Depths { float depths[]; };
#endif
#endif

bool finite_scalar(float v) {
    return !isnan(v) && !isinf(v);
}

#ifndef RASTER_FETCH
// What a pixel reads of Gaussian g; one with a non-finite input reads as transparent and
// centred at the origin, which every pixel skips. `cull` is ln(255·o) + 1e-3: past this σ the
// alpha is below 1/255 whatever float32's rounding of exp, so a pixel can skip the exact test
// (and its exp) without changing any result.
void record(uint g, out vec2 mean, out vec3 conic_out, out float opacity_out, out float cull,
            out float value_out[PLANES]) {
    vec2 xy = means2d[g];
    vec3 conic = vec3(conics[3u * g], conics[3u * g + 1u], conics[3u * g + 2u]);
    float opacity = opacities[g];
    float value[PLANES];
    bool finite = finite_scalar(xy.x) && finite_scalar(xy.y) && finite_scalar(conic.x) && finite_scalar(conic.y)
        && finite_scalar(conic.z) && finite_scalar(opacity);
    for (uint k = 0u; k < CHANNELS; ++k) {
        value[k] = colors[k * params.n + g];
        finite = finite && finite_scalar(value[k]);
    }
#ifdef RASTER_DEPTH
    value[CHANNELS] = depths[g];
    finite = finite && finite_scalar(value[CHANNELS]);
#endif
    mean = finite ? xy : vec2(0.0);
    conic_out = finite ? conic : vec3(0.0);
    opacity_out = finite ? opacity : 0.0;
    cull = finite && opacity > 0.0 ? log(255.0 * opacity) + 1e-3 : -1.0;
    for (uint k = 0u; k < PLANES; ++k) {
        value_out[k] = finite ? value[k] : 0.0;
    }
}
#endif

#ifndef RASTER_PACK
#ifdef RASTER_FETCH
// Entry `index` of Values, as record() gave it to RASTER_PACK.
void entry(uint index, out vec2 mean, out vec3 conic, out float opacity, out float cull, out float value[PLANES]) {
    int at = 3 * int(texelFetch(Values, int(index)).x);
    vec4 a = texelFetch(Records, at);
    vec4 b = texelFetch(Records, at + 1);
    vec4 c = texelFetch(Records, at + 2);
    mean = a.xy;
    conic = vec3(a.zw, b.x);
    opacity = b.y;
    cull = b.z;
    value[0] = b.w;
    value[1] = c.x;
    value[2] = c.y;
#if PLANES > 3
    value[3] = c.z;
#endif
#if PLANES > 4
    value[4] = c.w;
#endif
}
#else
shared vec2 s_xy[BATCH];
shared vec3 s_conic[BATCH];
shared float s_opacity[BATCH];
shared float s_cull[BATCH];
shared float s_value[PLANES * BATCH];

// Stages entry `index` of Values into slot `slot`.
void stage(uint slot, uint index) {
    float value[PLANES];
    record(sorted_ids[index], s_xy[slot], s_conic[slot], s_opacity[slot], s_cull[slot], value);
    for (uint k = 0u; k < PLANES; ++k) {
        s_value[k * BATCH + slot] = value[k];
    }
}

// The staged entry in slot `slot`.
void entry(uint slot, out vec2 mean, out vec3 conic, out float opacity, out float cull, out float value[PLANES]) {
    mean = s_xy[slot];
    conic = s_conic[slot];
    opacity = s_opacity[slot];
    cull = s_cull[slot];
    for (uint c = 0u; c < PLANES; ++c) {
        value[c] = s_value[c * BATCH + slot];
    }
}
#endif

// entry()'s argument for entry k of the batch at `base`: its staged slot, or its index in Values.
#ifdef RASTER_FETCH
#define STAGED_OR_FETCH(k) (base + (k))
#else
#define STAGED_OR_FETCH(k) (k)
#endif

// Invocation lid's ROWS pixels, one column of them: with ROWS <= 16, column lid % 8 + 8·(lid / 8
// % 2), rows ROWS·(lid / 16) + r, so 8 consecutive invocations (a subgroup on CPU drivers, a
// quarter or half of one on GPUs) own a compact 8 × ROWS block and a Gaussian that misses the
// block skips its reduction there; with more rows, pixels lid + r·LOCAL_SIZE_X (row-major).
void pixel_layout(uint lid, out bool inside[ROWS], out uint pixel[ROWS], out vec2 centre[ROWS]) {
    uvec2 tile_origin = gl_WorkGroupID.xy * SPLAT_TILE;
    for (uint r = 0u; r < ROWS; ++r) {
        uint at = lid + r * LOCAL_SIZE_X;
        uvec2 xy = tile_origin
            + (ROWS <= 16u ? uvec2(lid % 8u + 8u * (lid / 8u % 2u), ROWS * (lid / 16u) + r)
                           : uvec2(at % SPLAT_TILE, at / SPLAT_TILE));
        inside[r] = xy.x < params.width && xy.y < params.height;
        pixel[r] = xy.y * params.width + xy.x;
        centre[r] = vec2(xy) + 0.5;
    }
}
#endif

#endif
