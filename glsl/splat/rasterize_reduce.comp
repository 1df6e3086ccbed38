#version 450
// The rasterizer adjoint's second pass (see rasterize_backward.comp): per Gaussian, the sum of
// its per-intersection partials in emission order — a Gaussian's intersections are the contiguous
// emission slots [Offsets[i], Offsets[i] + TouchedSorted[i]) of its depth-order position i
// (splat/bin.comp), the ones past the capacity were never rendered — one invocation per
// Gaussian, so every gradient is summed in the same order on every run. An intersection's
// partial is the sum, in order and from zero, of its PartialsPerSlot entries at slot ·
// PartialsPerSlot (one per subgroup of the fetch kernels, one for the staged ones).
// Writes Means2dGrad [N][2], ConicsGrad [N][3], OpacitiesGrad [N], ColorsGrad [CHANNELS][N]
// and, with RASTER_DEPTH, DepthsGrad [N]; zero for a Gaussian without intersections.
#define LOCAL_SIZE_X 256u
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

layout(push_constant) uniform RasterReduceParams {
    uint n;         // Gaussians (the colour gradients' plane stride)
    uint capacity;  // intersection capacity of the bins
    uint partials_per_slot;
} params;

// RASTER_FETCH (CPU drivers, see raster_common.glsl): every input is read as texels.
#ifdef RASTER_FETCH
layout(binding = 0) uniform utextureBuffer Order;
layout(binding = 1) uniform utextureBuffer Offsets;
layout(binding = 2) uniform utextureBuffer TouchedSorted;
layout(binding = 3) uniform textureBuffer PartialMeanX;
layout(binding = 4) uniform textureBuffer PartialMeanY;
layout(binding = 5) uniform textureBuffer PartialConicA;
layout(binding = 6) uniform textureBuffer PartialConicB;
layout(binding = 7) uniform textureBuffer PartialConicC;
layout(binding = 8) uniform textureBuffer PartialOpacity;
layout(binding = 9) uniform textureBuffer PartialValue0;
layout(binding = 10) uniform textureBuffer PartialValue1;
layout(binding = 11) uniform textureBuffer PartialValue2;
#if PLANES > 3
layout(binding = 12) uniform textureBuffer PartialValue3;
#endif
#if PLANES > 4
layout(binding = 13) uniform textureBuffer PartialValue4;
#endif
#define READ_U32(Block, array, i) texelFetch(Block, int(i)).x
#define PARTIAL(Block, array, at) texelFetch(Block, int(at)).x
#else
layout(binding = 0) readonly buffer Order { uint order[]; };
layout(binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(binding = 2) readonly buffer TouchedSorted { uint touched_sorted[]; };
layout(binding = 3) readonly buffer PartialMeanX { float partial_mean_x[]; };
layout(binding = 4) readonly buffer PartialMeanY { float partial_mean_y[]; };
layout(binding = 5) readonly buffer PartialConicA { float partial_conic_a[]; };
layout(binding = 6) readonly buffer PartialConicB { float partial_conic_b[]; };
layout(binding = 7) readonly buffer PartialConicC { float partial_conic_c[]; };
layout(binding = 8) readonly buffer PartialOpacity { float partial_opacity[]; };
layout(binding = 9) readonly buffer PartialValue0 { float partial_value0[]; };
layout(binding = 10) readonly buffer PartialValue1 { float partial_value1[]; };
layout(binding = 11) readonly buffer PartialValue2 { float partial_value2[]; };
#if PLANES > 3
layout(binding = 12) readonly buffer PartialValue3 { float partial_value3[]; };
#endif
#if PLANES > 4
layout(binding = 13) readonly buffer PartialValue4 { float partial_value4[]; };
#endif
#define READ_U32(Block, array, i) array[i]
#define PARTIAL(Block, array, at) array[at]
#endif
layout(binding = 14) writeonly buffer Means2dGrad { float d_means2d[]; };
layout(binding = 15) writeonly buffer ConicsGrad { float d_conics[]; };
layout(binding = 16) writeonly buffer OpacitiesGrad { float d_opacities[]; };
layout(binding = 17) writeonly buffer ColorsGrad { float d_colors[]; };
#ifdef RASTER_DEPTH
layout(binding = 18) writeonly buffer DepthsGrad { float d_depths[]; };
#endif

void main() {
    uint i = linear_invocation_id();
    if (i >= params.n) {
        return;
    }
    uint g = READ_U32(Order, order, i);
    uint offset = READ_U32(Offsets, offsets, i);
    uint first = min(offset, params.capacity);
    uint end = min(offset + READ_U32(TouchedSorted, touched_sorted, i), params.capacity);
    float sum[6 + PLANES];
    for (uint p = 0u; p < 6u + PLANES; ++p) {
        sum[p] = 0.0;
    }
    for (uint slot = first; slot < end; ++slot) {
        float part[6 + PLANES];
        for (uint p = 0u; p < 6u + PLANES; ++p) {
            part[p] = 0.0;
        }
        for (uint at = slot * params.partials_per_slot; at < (slot + 1u) * params.partials_per_slot; ++at) {
            part[0] += PARTIAL(PartialMeanX, partial_mean_x, at);
            part[1] += PARTIAL(PartialMeanY, partial_mean_y, at);
            part[2] += PARTIAL(PartialConicA, partial_conic_a, at);
            part[3] += PARTIAL(PartialConicB, partial_conic_b, at);
            part[4] += PARTIAL(PartialConicC, partial_conic_c, at);
            part[5] += PARTIAL(PartialOpacity, partial_opacity, at);
            part[6] += PARTIAL(PartialValue0, partial_value0, at);
            part[7] += PARTIAL(PartialValue1, partial_value1, at);
            part[8] += PARTIAL(PartialValue2, partial_value2, at);
#if PLANES > 3
            part[9] += PARTIAL(PartialValue3, partial_value3, at);
#endif
#if PLANES > 4
            part[10] += PARTIAL(PartialValue4, partial_value4, at);
#endif
        }
        for (uint p = 0u; p < 6u + PLANES; ++p) {
            sum[p] += part[p];
        }
    }
    d_means2d[2u * g] = sum[0];
    d_means2d[2u * g + 1u] = sum[1];
    d_conics[3u * g] = sum[2];
    d_conics[3u * g + 1u] = sum[3];
    d_conics[3u * g + 2u] = sum[4];
    d_opacities[g] = sum[5];
    for (uint c = 0u; c < CHANNELS; ++c) {
        d_colors[c * params.n + g] = sum[6u + c];
    }
#ifdef RASTER_DEPTH
    d_depths[g] = sum[6u + CHANNELS];
#endif
}
