#version 450
// Tile binning of projected Gaussians (DESIGN §6), one source, four passes by BIN_PASS:
//   1 keys:   DepthKeys[g] = bits of depth (positive floats order as their bits; culled
//             Gaussians have depth 0 and touch no tile), Order[g] = g — the input of a stable
//             depth sort over N Gaussians.
//   2 count:  TouchedSorted[i] = tiles covered by Gaussian Order[i], to be exclusive-scanned
//             into Offsets (0 for a culled Gaussian, a non-finite mean, or a depth that is not
//             positive and finite). Passes 2 and 3 share tile_rect(), so the emitted count is
//             the counted one by construction, whoever produced the 2D inputs.
//   3 emit:   for Gaussian g = Order[i], for each tile of its rectangle (row-major),
//             TileKeys[Offsets[i] + k] = tile, Values[Offsets[i] + k] = g, only below the
//             capacity. Emission follows depth order, so a stable sort by tile alone yields
//             (tile, depth, index) order, and an overflow drops the farthest intersections.
//   4 ranges: from the tile-sorted keys of the first min(Count[0], capacity) intersections,
//             TileRanges[tile] = [first, end) (zeroed by the caller beforehand).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#define SPLAT_TILE 16u

layout(push_constant) uniform BinParams {
    uint n;         // Gaussians (passes 1-3)
    uint capacity;  // intersection capacity (passes 3-4)
    uint tiles_x;
    uint tiles_y;
} params;

#if BIN_PASS == 1
layout(binding = 0) readonly buffer Depths { float depths[]; };
layout(binding = 1) writeonly buffer DepthKeys { uint depth_keys[]; };
layout(binding = 2) writeonly buffer Order { uint order[]; };
#elif BIN_PASS == 2
layout(binding = 0) readonly buffer Means2d { vec2 means2d[]; };
layout(binding = 1) readonly buffer Radii { ivec2 radii[]; };
layout(binding = 2) readonly buffer Order { uint order[]; };
layout(binding = 3) writeonly buffer TouchedSorted { uint touched_sorted[]; };
layout(binding = 4) readonly buffer Depths { float depths[]; };
#elif BIN_PASS == 3
layout(binding = 0) readonly buffer Means2d { vec2 means2d[]; };
layout(binding = 1) readonly buffer Radii { ivec2 radii[]; };
layout(binding = 2) readonly buffer Order { uint order[]; };
layout(binding = 3) readonly buffer Offsets { uint offsets[]; };
layout(binding = 4) writeonly buffer TileKeys { uint tile_keys[]; };
layout(binding = 5) writeonly buffer Values { uint values[]; };
layout(binding = 6) readonly buffer Depths { float depths[]; };
#elif BIN_PASS == 4
layout(binding = 0) readonly buffer Count { uint count_word[]; };
layout(binding = 1) readonly buffer TileKeys { uint tile_keys[]; };
layout(binding = 2) buffer TileRanges { uvec2 tile_ranges[]; };
#endif

#if BIN_PASS == 2 || BIN_PASS == 3
bool finite(float v) {
    return !isinf(v) && !isnan(v);
}

// Tiles [lo, hi) of Gaussian g per axis, empty unless it is binnable: positive radii, a finite
// mean, a positive finite depth (the projection only emits those; other producers might not).
void tile_rect(uint g, out uvec2 lo, out uvec2 hi) {
    ivec2 radius = radii[g];
    vec2 mean = means2d[g];
    float depth = depths[g];
    lo = uvec2(0u);
    hi = uvec2(0u);
    if (radius.x <= 0 || radius.y <= 0 || !finite(mean.x) || !finite(mean.y) || !(depth > 0.0) || !finite(depth)) {
        return;
    }
    vec2 r = vec2(radius);
    float tile = float(SPLAT_TILE);
    vec2 grid = vec2(params.tiles_x, params.tiles_y);
    lo = uvec2(clamp(floor((mean - r) / tile), vec2(0.0), grid));
    hi = uvec2(clamp(ceil((mean + r) / tile), vec2(0.0), grid));
}
#endif

void main() {
    uint i = linear_invocation_id();
#if BIN_PASS == 1
    if (i >= params.n) {
        return;
    }
    float depth = depths[i];
    depth_keys[i] = depth > 0.0 ? floatBitsToUint(depth) : 0u;
    order[i] = i;
#elif BIN_PASS == 2
    if (i >= params.n) {
        return;
    }
    uvec2 lo;
    uvec2 hi;
    tile_rect(order[i], lo, hi);
    uvec2 extent = hi - lo;
    touched_sorted[i] = extent.x * extent.y;
#elif BIN_PASS == 3
    if (i >= params.n) {
        return;
    }
    uint g = order[i];
    uvec2 lo;
    uvec2 hi;
    tile_rect(g, lo, hi);
    uint slot = offsets[i];
    for (uint ty = lo.y; ty < hi.y; ++ty) {
        for (uint tx = lo.x; tx < hi.x; ++tx) {
            if (slot >= params.capacity) {
                return;
            }
            tile_keys[slot] = ty * params.tiles_x + tx;
            values[slot] = g;
            ++slot;
        }
    }
#elif BIN_PASS == 4
    uint count = min(count_word[0], params.capacity);
    if (i >= count) {
        return;
    }
    uint tile = tile_keys[i];
    if (i == 0u || tile_keys[i - 1u] != tile) {
        tile_ranges[tile].x = i;
    }
    if (i + 1u == count || tile_keys[i + 1u] != tile) {
        tile_ranges[tile].y = i + 1u;
    }
#endif
}
