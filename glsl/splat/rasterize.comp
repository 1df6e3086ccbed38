#version 450
// Tile rasterizer (DESIGN §6): one workgroup per 16x16 tile, one invocation per column of ROWS
// pixels, the tile's Gaussians (sorted by depth) staged through shared memory in batches of 128.
// Inputs: TileRanges [tiles] = [first, end) into Values (sorted Gaussian ids); per Gaussian
// Means2d [N] (vec2), Conics [N][3], Opacities [N], Colors planar [CHANNELS][N] and, with
// RASTER_DEPTH, Depths [N]; Background [CHANNELS].
// A Gaussian with any non-finite input is skipped (never reaches the image or the gradients).
// Forward outputs: Image planar [CHANNELS][H][W] = sum w c + T bg, Alpha [H][W] = 1 - T,
// DepthImage [H][W] = sum w z (RASTER_DEPTH), and for the adjoint FinalT [H][W] and
// LastIndex [H][W] (one past the last contributing entry of Values; 0 = none).
// RASTER_BACKWARD: from ImageGrad, AlphaGrad (and DepthImageGrad), the tile's gradient of every
// Gaussian in its list — summed over the tile's pixels, per subgroup with subgroupAdd, then
// across subgroups in a fixed order through shared memory — is written as one partial per
// intersection at its emission slot (SortedSlots[j]) in the planes PartialMeanX, PartialMeanY,
// PartialConicA/B/C, PartialOpacity, PartialValue0.. (colours, then depth): no atomics, so the
// gradients that rasterize_reduce.comp sums per Gaussian in emission order are the same bytes
// on every run. Entries no pixel of the tile reaches get zero partials.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_arithmetic : require
// 256 / ROWS invocations of ROWS pixels each (lid, lid + 256/ROWS, ...): an invocation adds its
// own pixels' gradients before any subgroup reduction and reads each staged Gaussian once for
// ROWS pixels. Many pixels per invocation suit devices whose subgroup reductions are costly
// (CPU drivers); few keep more invocations in flight on GPUs. The host picks the variant.
// Per staged Gaussian its values are read once, not once per row: CPU drivers run every
// shared-memory load lane by lane. (Unrolling the row loops gained about 5 % there, within the
// noise, and made GPU-assisted validation's compile of the variants take over 15 minutes.)
#ifndef ROWS
#error "ROWS (pixels per invocation, a power of two up to 256) must be defined"
#endif
#define LOCAL_SIZE_X (256u / ROWS)
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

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
} params;

layout(binding = 0) readonly buffer TileRanges { uvec2 tile_ranges[]; };
layout(binding = 1) readonly buffer Values { uint sorted_ids[]; };
layout(binding = 2) readonly buffer Means2d { vec2 means2d[]; };
layout(binding = 3) readonly buffer Conics { float conics[]; };
layout(binding = 4) readonly buffer Opacities { float opacities[]; };
layout(binding = 5) readonly buffer Colors { float colors[]; };
layout(binding = 6) readonly buffer Background { float background[]; };
#ifdef RASTER_DEPTH
layout(binding = 7) readonly buffer Depths { float depths[]; };
#endif

#ifndef RASTER_BACKWARD
layout(binding = 8) writeonly buffer Image { float image[]; };
layout(binding = 9) writeonly buffer Alpha { float alpha_image[]; };
layout(binding = 10) writeonly buffer FinalT { float final_t[]; };
layout(binding = 11) writeonly buffer LastIndex { uint last_index[]; };
#ifdef RASTER_DEPTH
layout(binding = 12) writeonly buffer DepthImage { float depth_image[]; };
#endif
#else
layout(binding = 8) readonly buffer FinalT { float final_t[]; };
layout(binding = 9) readonly buffer LastIndex { uint last_index[]; };
layout(binding = 10) readonly buffer ImageGrad { float d_image[]; };
layout(binding = 11) readonly buffer AlphaGrad { float d_alpha_image[]; };
#ifdef RASTER_DEPTH
layout(binding = 12) readonly buffer DepthImageGrad { float d_depth_image[]; };
#endif
layout(binding = 13) readonly buffer SortedSlots { uint sorted_slots[]; };
layout(binding = 14) writeonly buffer PartialMeanX { float partial_mean_x[]; };
layout(binding = 15) writeonly buffer PartialMeanY { float partial_mean_y[]; };
layout(binding = 16) writeonly buffer PartialConicA { float partial_conic_a[]; };
layout(binding = 17) writeonly buffer PartialConicB { float partial_conic_b[]; };
layout(binding = 18) writeonly buffer PartialConicC { float partial_conic_c[]; };
layout(binding = 19) writeonly buffer PartialOpacity { float partial_opacity[]; };
layout(binding = 20) writeonly buffer PartialValue0 { float partial_value0[]; };
layout(binding = 21) writeonly buffer PartialValue1 { float partial_value1[]; };
layout(binding = 22) writeonly buffer PartialValue2 { float partial_value2[]; };
#if PLANES > 3
layout(binding = 23) writeonly buffer PartialValue3 { float partial_value3[]; };
#endif
#if PLANES > 4
layout(binding = 24) writeonly buffer PartialValue4 { float partial_value4[]; };
#endif
// Per entry: d mean (2), d conic (3), d opacity (1), d value per plane.
#define PARTS (6 + PLANES)
// Per-subgroup sums of a chunk of entries, [entry][part][subgroup]; the chunk is as long as
// this holds for the device's subgroup count.
#define PART_FLOATS 4096u
shared float s_part[PART_FLOATS];

void write_partial(uint part, uint slot, float value) {
    switch (part) {
    case 0u: partial_mean_x[slot] = value; break;
    case 1u: partial_mean_y[slot] = value; break;
    case 2u: partial_conic_a[slot] = value; break;
    case 3u: partial_conic_b[slot] = value; break;
    case 4u: partial_conic_c[slot] = value; break;
    case 5u: partial_opacity[slot] = value; break;
    case 6u: partial_value0[slot] = value; break;
    case 7u: partial_value1[slot] = value; break;
    case 8u: partial_value2[slot] = value; break;
#if PLANES > 3
    case 9u: partial_value3[slot] = value; break;
#endif
#if PLANES > 4
    case 10u: partial_value4[slot] = value; break;
#endif
    }
}
#endif

shared vec2 s_xy[BATCH];
shared vec3 s_conic[BATCH];
shared float s_opacity[BATCH];
// ln(255·o) + 1e-3: past this σ the alpha is below 1/255 whatever float32's rounding of exp,
// so a pixel can skip the exact test (and its exp) without changing any result.
shared float s_cull[BATCH];
shared float s_value[PLANES * BATCH];
shared uint s_count;

bool finite_scalar(float v) {
    return !isnan(v) && !isinf(v);
}

// Stages entry `index` of Values into slot `slot`; a Gaussian with a non-finite input is
// staged as transparent and centred at the origin, which every pixel skips.
void stage(uint slot, uint index) {
    uint g = sorted_ids[index];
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
    s_xy[slot] = finite ? xy : vec2(0.0);
    s_conic[slot] = finite ? conic : vec3(0.0);
    s_opacity[slot] = finite ? opacity : 0.0;
    s_cull[slot] = finite && opacity > 0.0 ? log(255.0 * opacity) + 1e-3 : -1.0;
    for (uint k = 0u; k < PLANES; ++k) {
        s_value[k * BATCH + slot] = finite ? value[k] : 0.0;
    }
}

void main() {
    uint tile = gl_WorkGroupID.y * params.tiles_x + gl_WorkGroupID.x;
    uint lid = gl_LocalInvocationIndex;
    // Invocation lid owns ROWS pixels of one column: with ROWS <= 16, column lid % 8 + 8·(lid / 8 % 2),
    // rows ROWS·(lid / 16) + r, so 8 consecutive invocations (a subgroup on CPU drivers, a quarter
    // or half of one on GPUs) own a compact 8 × ROWS block and a Gaussian that misses the block
    // skips its reduction there; with more rows, pixels lid + r·LOCAL_SIZE_X (row-major).
    uvec2 tile_origin = gl_WorkGroupID.xy * SPLAT_TILE;
    uint plane = params.width * params.height;
    uvec2 range = tile_ranges[tile];
    uint batches = (range.y - range.x + BATCH - 1u) / BATCH;
    bool inside[ROWS];
    uint pixel[ROWS];
    vec2 centre[ROWS];
    for (uint r = 0u; r < ROWS; ++r) {
        uint at = lid + r * LOCAL_SIZE_X;
        uvec2 xy = tile_origin
            + (ROWS <= 16u ? uvec2(lid % 8u + 8u * (lid / 8u % 2u), ROWS * (lid / 16u) + r)
                           : uvec2(at % SPLAT_TILE, at / SPLAT_TILE));
        inside[r] = xy.x < params.width && xy.y < params.height;
        pixel[r] = xy.y * params.width + xy.x;
        centre[r] = vec2(xy) + 0.5;
    }

#ifndef RASTER_BACKWARD
    float t[ROWS];
    float acc[ROWS * PLANES];
    bool done[ROWS];
    uint last[ROWS];
    uint running = 0u;
    for (uint r = 0u; r < ROWS; ++r) {
        t[r] = 1.0;
        done[r] = !inside[r];
        running += inside[r] ? 1u : 0u;
        last[r] = 0u;
        for (uint c = 0u; c < PLANES; ++c) {
            acc[r * PLANES + c] = 0.0;
        }
    }
    for (uint b = 0u; b < batches; ++b) {
        uint base = range.x + b * BATCH;
        // Stop once every pixel of the tile is saturated; the count also fences the
        // previous batch's reads of shared memory.
        if (lid == 0u) {
            s_count = 0u;
        }
        barrier();
        if (running == 0u) {
            atomicAdd(s_count, 1u);
        }
        barrier();
        if (s_count == LOCAL_SIZE_X) {
            break;
        }
        for (uint e = lid; e < BATCH; e += LOCAL_SIZE_X) {
            if (base + e < range.y) {
                stage(e, base + e);
            }
        }
        barrier();
        uint in_batch = min(BATCH, range.y - base);
        for (uint k = 0u; k < in_batch && running > 0u; ++k) {
            vec2 mean = s_xy[k];
            vec3 conic = s_conic[k];
            float opacity = s_opacity[k];
            float cull = s_cull[k];
            float value[PLANES];
            for (uint c = 0u; c < PLANES; ++c) {
                value[c] = s_value[c * BATCH + k];
            }
            for (uint r = 0u; r < ROWS; ++r) {
                if (done[r]) {
                    continue;
                }
                float dx = mean.x - centre[r].x;
                float dy = mean.y - centre[r].y;
                float sigma = 0.5 * (conic.x * dx * dx + conic.z * dy * dy) + conic.y * dx * dy;
                if (sigma > cull) {
                    continue;
                }
                float alpha = min(MAX_ALPHA, opacity * exp(-sigma));
                if (sigma < 0.0 || alpha < MIN_ALPHA) {
                    continue;
                }
                float t_next = t[r] * (1.0 - alpha);
                if (t_next <= MIN_TRANSMITTANCE) {
                    done[r] = true;
                    running -= 1u;
                    continue;
                }
                float w = alpha * t[r];
                for (uint c = 0u; c < PLANES; ++c) {
                    acc[r * PLANES + c] += w * value[c];
                }
                t[r] = t_next;
                last[r] = base + k + 1u;
            }
        }
    }
    for (uint r = 0u; r < ROWS; ++r) {
        if (!inside[r]) {
            continue;
        }
        uint at = pixel[r];
        for (uint c = 0u; c < CHANNELS; ++c) {
            image[c * plane + at] = acc[r * PLANES + c] + t[r] * background[c];
        }
#ifdef RASTER_DEPTH
        depth_image[at] = acc[r * PLANES + CHANNELS];
#endif
        alpha_image[at] = 1.0 - t[r];
        final_t[at] = t[r];
        last_index[at] = last[r];
    }
#else
    float t_final[ROWS];
    float t[ROWS];
    uint last[ROWS];
    float upstream[ROWS * PLANES];
    float behind[ROWS * PLANES];
    float bg_term[ROWS];
    float d_alpha_pixel[ROWS];
    uint furthest = 0u;
    for (uint r = 0u; r < ROWS; ++r) {
        uint at = inside[r] ? pixel[r] : 0u;
        t_final[r] = inside[r] ? final_t[at] : 1.0;
        t[r] = t_final[r];
        last[r] = inside[r] ? last_index[at] : 0u;
        furthest = max(furthest, last[r]);
        bg_term[r] = 0.0;
        for (uint c = 0u; c < CHANNELS; ++c) {
            upstream[r * PLANES + c] = inside[r] ? d_image[c * plane + at] : 0.0;
            bg_term[r] += background[c] * upstream[r * PLANES + c];
        }
#ifdef RASTER_DEPTH
        upstream[r * PLANES + CHANNELS] = inside[r] ? d_depth_image[at] : 0.0;
#endif
        d_alpha_pixel[r] = inside[r] ? d_alpha_image[at] : 0.0;
        for (uint c = 0u; c < PLANES; ++c) {
            behind[r * PLANES + c] = 0.0;
        }
    }
    // The tile's furthest last contributor bounds the batches worth visiting.
    if (lid == 0u) {
        s_count = 0u;
    }
    barrier();
    atomicMax(s_count, furthest);
    barrier();
    uint tile_last = s_count;
    // Control flow is uniform from here to every reduction below, so the elected invocation stays
    // the same: elect it once (CPU drivers elect by a loop over the lanes).
    bool elect = subgroupElect();
    uint subgroups = gl_NumSubgroups;
    uint chunk = clamp(PART_FLOATS / (subgroups * uint(PARTS)), 1u, BATCH);
    for (uint b = batches; b > 0u; --b) {
        uint base = range.x + (b - 1u) * BATCH;
        uint in_batch = min(BATCH, range.y - base);
        if (base >= tile_last) {
            // No pixel reaches these entries: their partials are zero.
            for (uint e = lid; e < in_batch; e += LOCAL_SIZE_X) {
                uint slot = sorted_slots[base + e];
                for (uint part = 0u; part < uint(PARTS); ++part) {
                    write_partial(part, slot, 0.0);
                }
            }
            continue;
        }
        barrier();
        for (uint e = lid; e < BATCH; e += LOCAL_SIZE_X) {
            if (base + e < range.y) {
                stage(e, base + e);
            }
        }
        barrier();
        // Back to front in chunks: each invocation adds its pixels' gradients of an entry, each
        // subgroup leaves its sum of them in s_part, then the workgroup adds the subgroups in
        // order and writes the chunk's partials.
        for (uint end = in_batch; end > 0u;) {
            uint first = end > chunk ? end - chunk : 0u;
            for (uint kk = end; kk > first; --kk) {
                uint k = kk - 1u;
                vec2 mean = s_xy[k];
                vec3 conic = s_conic[k];
                float opacity = s_opacity[k];
                float cull = s_cull[k];
                float value[PLANES];
                for (uint c = 0u; c < PLANES; ++c) {
                    value[c] = s_value[c * BATCH + k];
                }
                float g[PARTS];
                for (uint p = 0u; p < uint(PARTS); ++p) {
                    g[p] = 0.0;
                }
                bool any = false;
                for (uint r = 0u; r < ROWS; ++r) {
                    float dx = mean.x - centre[r].x;
                    float dy = mean.y - centre[r].y;
                    float sigma = 0.5 * (conic.x * dx * dx + conic.z * dy * dy) + conic.y * dx * dy;
                    if (base + k >= last[r] || sigma > cull) {
                        continue;
                    }
                    float vis = exp(-sigma);
                    float alpha = min(MAX_ALPHA, opacity * vis);
                    if (sigma < 0.0 || alpha < MIN_ALPHA) {
                        continue;
                    }
                    any = true;
                    float ra = 1.0 / (1.0 - alpha);
                    t[r] *= ra;
                    float fac = alpha * t[r];
                    float g_alpha = 0.0;
                    for (uint c = 0u; c < PLANES; ++c) {
                        float up = upstream[r * PLANES + c];
                        g[6u + c] += fac * up;
                        g_alpha += (value[c] * t[r] - behind[r * PLANES + c] * ra) * up;
                        behind[r * PLANES + c] += fac * value[c];
                    }
                    g_alpha += t_final[r] * ra * (d_alpha_pixel[r] - bg_term[r]);
                    if (opacity * vis <= MAX_ALPHA) {
                        float g_sigma = -opacity * vis * g_alpha;
                        g[0] += g_sigma * (conic.x * dx + conic.y * dy);
                        g[1] += g_sigma * (conic.y * dx + conic.z * dy);
                        g[2] += 0.5 * g_sigma * dx * dx;
                        g[3] += g_sigma * dx * dy;
                        g[4] += 0.5 * g_sigma * dy * dy;
                        g[5] += vis * g_alpha;
                    }
                }
                uint at = ((k - first) * uint(PARTS)) * subgroups + gl_SubgroupID;
                if (subgroupAny(any)) {
                    for (uint p = 0u; p < uint(PARTS); ++p) {
                        float sum = subgroupAdd(g[p]);
                        if (elect) {
                            s_part[at + p * subgroups] = sum;
                        }
                    }
                } else if (elect) {
                    for (uint p = 0u; p < uint(PARTS); ++p) {
                        s_part[at + p * subgroups] = 0.0;
                    }
                }
            }
            barrier();
            uint entries = (end - first) * uint(PARTS);
            for (uint q = lid; q < entries; q += LOCAL_SIZE_X) {
                float sum = 0.0;
                for (uint w = 0u; w < subgroups; ++w) {
                    sum += s_part[q * subgroups + w];
                }
                write_partial(q % uint(PARTS), sorted_slots[base + first + q / uint(PARTS)], sum);
            }
            barrier();
            end = first;
        }
    }
#endif
}
