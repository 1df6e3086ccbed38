#version 450
// Tile rasterizer, forward (DESIGN §6): one workgroup per 16x16 tile, one invocation per column
// of ROWS pixels, front to back over the tile's Gaussians (sorted by depth). Inputs, loads and
// the pixel layout: glsl/include/raster_common.glsl.
// Outputs: Image planar [CHANNELS][H][W] = sum w c + T bg, Alpha [H][W] = 1 - T, DepthImage
// [H][W] = sum w z (RASTER_DEPTH), and for the adjoint (rasterize_backward.comp) FinalT [H][W]
// and LastIndex [H][W] (one past the last contributing entry of Values; 0 = none). A pixel stops
// once its transmittance would fall to 1e-4; the staged kernel stops the tile when all have.
// HOST_DEPTH (forward only, with RASTER_DEPTH): HostDepth [H][W] is the host's depth buffer; a
// Gaussian whose view depth exceeds the host's view depth at a pixel (push constants) is skipped
// there, as if an opaque surface hid it. A NaN host depth hides nothing.
// RASTER_FETCH reads the Records that rasterize_pack.comp writes per Gaussian.
// 256 / ROWS invocations of ROWS pixels each: each staged Gaussian is read once for ROWS pixels.
// Many pixels per invocation suit devices whose subgroup reductions and shared-memory loads are
// costly (CPU drivers); few keep more invocations in flight on GPUs. The host picks the variant.
// (Unrolling the row loops gained about 5 % on lavapipe, within the noise, and made GPU-assisted
// validation's compile of the variants take over 15 minutes.)
#ifndef ROWS
#error "ROWS (pixels per invocation, a power of two up to 256) must be defined"
#endif
#define LOCAL_SIZE_X (256u / ROWS)
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "raster_common.glsl"

layout(binding = 8) writeonly buffer Image { float image[]; };
layout(binding = 9) writeonly buffer Alpha { float alpha_image[]; };
layout(binding = 10) writeonly buffer FinalT { float final_t[]; };
layout(binding = 11) writeonly buffer LastIndex { uint last_index[]; };
#ifdef RASTER_DEPTH
layout(binding = 12) writeonly buffer DepthImage { float depth_image[]; };
#endif
#ifdef HOST_DEPTH
#ifndef RASTER_DEPTH
#error "HOST_DEPTH compares each Gaussian's depth: define RASTER_DEPTH too"
#endif
layout(binding = 13) readonly buffer HostDepth { float host_depth[]; };

// The host's view depth at pixel `at` (push constants); +inf where its perspective depth is at
// the far end of an infinite projection (a cleared buffer hides nothing).
float host_view_depth(uint at) {
    float d = host_depth[at];
    return params.host_linear != 0u ? d : params.host_a / (params.host_b + params.host_c * d);
}
#endif
#ifndef RASTER_FETCH
shared uint s_count;
#endif

void main() {
    uint tile = gl_WorkGroupID.y * params.tiles_x + gl_WorkGroupID.x;
    uint lid = gl_LocalInvocationIndex;
    uint plane = params.width * params.height;
    uvec2 range = tile_ranges[tile];
    uint batches = (range.y - range.x + BATCH - 1u) / BATCH;
    bool inside[ROWS];
    uint pixel[ROWS];
    vec2 centre[ROWS];
    pixel_layout(lid, inside, pixel, centre);
    float t[ROWS];
    float acc[ROWS * PLANES];
    bool done[ROWS];
    uint last[ROWS];
#ifdef HOST_DEPTH
    float limit[ROWS];
#endif
    uint running = 0u;
    for (uint r = 0u; r < ROWS; ++r) {
#ifdef HOST_DEPTH
        limit[r] = inside[r] ? host_view_depth(pixel[r]) : 0.0;
#endif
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
#ifdef RASTER_FETCH
        if (running == 0u) {
            break;
        }
#else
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
#endif
        uint in_batch = min(BATCH, range.y - base);
        for (uint k = 0u; k < in_batch && running > 0u; ++k) {
            vec2 mean;
            vec3 conic;
            float opacity;
            float cull;
            float value[PLANES];
            entry(STAGED_OR_FETCH(k), mean, conic, opacity, cull, value);
            for (uint r = 0u; r < ROWS; ++r) {
                if (done[r]) {
                    continue;
                }
#ifdef HOST_DEPTH
                if (value[CHANNELS] > limit[r]) {
                    continue;
                }
#endif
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
}
