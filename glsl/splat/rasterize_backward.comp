#version 450
// Tile rasterizer, adjoint partials (DESIGN §6): from ImageGrad, AlphaGrad (and DepthImageGrad)
// and the forward's FinalT and LastIndex (rasterize.comp), back to front over each tile's list,
// the tile's gradient of every entry — summed over the tile's pixels — is written as partials
// at the intersection's emission slot (SortedSlots[j]) in the planes PartialMeanX, PartialMeanY,
// PartialConicA/B/C, PartialOpacity, PartialValue0.. (colours, then depth): no atomics, so the
// gradients rasterize_reduce.comp sums per Gaussian in emission order are the same bytes on
// every run. Entries no pixel of the tile reaches get zero partials. Inputs, loads and the
// pixel layout: glsl/include/raster_common.glsl.
// Staged kernels: each subgroup's sum (subgroupAdd) goes to shared memory and the workgroup adds
// the subgroups in order: one partial per intersection, at slot j.
// RASTER_FETCH: no shared memory and no barrier (on a CPU driver a barrier turns the kernel into
// coroutines whose state lives in memory): each subgroup writes its own sum, at
// j · partials_per_slot + gl_SubgroupID, and the reduce adds a slot's subgroups in order first:
// the staged kernels' float operations in their order. The host zeroes the partials
// first (vkCmdFillBuffer) and only entries some pixel of the subgroup reaches are written.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#ifndef ROWS
#error "ROWS (pixels per invocation, a power of two up to 256) must be defined"
#endif
#define LOCAL_SIZE_X (256u / ROWS)
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "raster_common.glsl"

layout(binding = 8) readonly buffer FinalT { float final_t[]; };
layout(binding = 9) readonly buffer LastIndex { uint last_index[]; };
layout(binding = 10) readonly buffer ImageGrad { float d_image[]; };
layout(binding = 11) readonly buffer AlphaGrad { float d_alpha_image[]; };
#ifdef RASTER_DEPTH
layout(binding = 12) readonly buffer DepthImageGrad { float d_depth_image[]; };
#endif
#ifdef RASTER_FETCH
layout(binding = 13) uniform utextureBuffer SortedSlots;
#else
layout(binding = 13) readonly buffer SortedSlots { uint sorted_slots[]; };
#endif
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

// One intersection's partials, each plane written by its own statement: a store whose plane
// varied across the lanes would run every plane's store on a CPU driver.
void write_partials(uint at, float v[PARTS]) {
    partial_mean_x[at] = v[0];
    partial_mean_y[at] = v[1];
    partial_conic_a[at] = v[2];
    partial_conic_b[at] = v[3];
    partial_conic_c[at] = v[4];
    partial_opacity[at] = v[5];
    partial_value0[at] = v[6];
    partial_value1[at] = v[7];
    partial_value2[at] = v[8];
#if PLANES > 3
    partial_value3[at] = v[9];
#endif
#if PLANES > 4
    partial_value4[at] = v[10];
#endif
}

#ifndef RASTER_FETCH
// Per-subgroup sums of a chunk of entries, [entry][part][subgroup]; the chunk is as long as
// this holds for the device's subgroup count.
#define PART_FLOATS 4096u
shared float s_part[PART_FLOATS];
shared uint s_count;
#endif

void main() {
    uint tile = gl_WorkGroupID.y * params.tiles_x + gl_WorkGroupID.x;
    uint lid = gl_LocalInvocationIndex;
    uint plane = params.width * params.height;
    uvec2 range = tile_ranges[tile];
    bool inside[ROWS];
    uint pixel[ROWS];
    vec2 centre[ROWS];
    pixel_layout(lid, inside, pixel, centre);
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
#ifdef RASTER_FETCH
    // Entries at or past the subgroup's furthest last contributor reach none of its pixels.
    uint reach = subgroupMax(furthest);
    uint lane = gl_SubgroupInvocationID;
    // Each chunk has an entry per active lane, whose partials that lane keeps and writes.
    uint chunk = min(gl_SubgroupSize, LOCAL_SIZE_X - gl_SubgroupID * gl_SubgroupSize);
#else
    // The tile's furthest last contributor bounds the entries worth visiting.
    if (lid == 0u) {
        s_count = 0u;
    }
    barrier();
    atomicMax(s_count, furthest);
    barrier();
    uint reach = s_count;
    // Control flow is uniform from here to every reduction below, so the elected invocation stays
    // the same: elect it once (CPU drivers elect by a loop over the lanes).
    bool elect = subgroupElect();
    uint subgroups = gl_NumSubgroups;
    uint chunk = clamp(PART_FLOATS / (subgroups * uint(PARTS)), 1u, BATCH);
#endif
    uint batches = (range.y - range.x + BATCH - 1u) / BATCH;
    for (uint b = batches; b > 0u; --b) {
        uint base = range.x + (b - 1u) * BATCH;
        uint in_batch = min(BATCH, range.y - base);
        if (base >= reach) {
            // No pixel reaches these entries: their partials are zero (RASTER_FETCH: the host zeroed
            // the partials, so nothing is written).
#ifndef RASTER_FETCH
            float zero[PARTS];
            for (uint p = 0u; p < uint(PARTS); ++p) {
                zero[p] = 0.0;
            }
            for (uint e = lid; e < in_batch; e += LOCAL_SIZE_X) {
                write_partials(sorted_slots[base + e], zero);
            }
#endif
            continue;
        }
#ifndef RASTER_FETCH
        barrier();
        for (uint e = lid; e < BATCH; e += LOCAL_SIZE_X) {
            if (base + e < range.y) {
                stage(e, base + e);
            }
        }
        barrier();
#endif
        // Back to front in chunks: each invocation adds its pixels' gradients of an entry and
        // each subgroup some pixel of which the entry reaches sums them. Staged: the sums go to
        // s_part (zeroed first, so the other subgroups need not write), then the workgroup adds
        // the subgroups in order and writes the chunk's partials. RASTER_FETCH: the lane of the
        // entry's place in the chunk keeps the sums and the chunk's lanes write them.
        for (uint end = in_batch; end > 0u;) {
            uint first = end > chunk ? end - chunk : 0u;
#ifdef RASTER_FETCH
            if (base + first >= reach) {
                end = first;
                continue;
            }
            float mine[PARTS];
            for (uint p = 0u; p < uint(PARTS); ++p) {
                mine[p] = 0.0;
            }
#else
            for (uint q = lid; q < (end - first) * uint(PARTS) * subgroups; q += LOCAL_SIZE_X) {
                s_part[q] = 0.0;
            }
            barrier();
#endif
            for (uint kk = end; kk > first; --kk) {
                uint k = kk - 1u;
                if (base + k >= reach) {
                    continue;
                }
                vec2 mean;
                vec3 conic;
                float opacity;
                float cull;
                float value[PLANES];
                entry(STAGED_OR_FETCH(k), mean, conic, opacity, cull, value);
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
                if (subgroupAny(any)) {
#ifdef RASTER_FETCH
                    bool keep = lane == k - first;
                    for (uint p = 0u; p < uint(PARTS); ++p) {
                        float sum = subgroupAdd(g[p]);
                        mine[p] = keep ? sum : mine[p];
                    }
#else
                    uint at = ((k - first) * uint(PARTS)) * subgroups + gl_SubgroupID;
                    for (uint p = 0u; p < uint(PARTS); ++p) {
                        float sum = subgroupAdd(g[p]);
                        if (elect) {
                            s_part[at + p * subgroups] = sum;
                        }
                    }
#endif
                }
            }
#ifdef RASTER_FETCH
            if (first + lane < end) {
                uint slot = texelFetch(SortedSlots, int(base + first + lane)).x;
                write_partials(slot * params.partials_per_slot + gl_SubgroupID, mine);
            }
#else
            barrier();
            for (uint e = first + lid; e < end; e += LOCAL_SIZE_X) {
                uint at = (e - first) * uint(PARTS) * subgroups;
                float sum[PARTS];
                for (uint p = 0u; p < uint(PARTS); ++p) {
                    sum[p] = 0.0;
                    for (uint w = 0u; w < subgroups; ++w) {
                        sum[p] += s_part[at + p * subgroups + w];
                    }
                }
                write_partials(sorted_slots[base + e], sum);
            }
            barrier();
#endif
            end = first;
        }
    }
}
