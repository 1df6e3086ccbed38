#version 450
// Tile binning of projected Gaussians (DESIGN §6), one source, four passes by BIN_PASS:
//   1 keys:   DepthKeys[g] = bits of depth (positive floats order as their bits; culled
//             Gaussians have depth 0 and touch no tile), Order[g] = g — the input of a stable
//             depth sort over N Gaussians.
//   2 count:  TouchedSorted[i] = tiles Gaussian Order[i] touches (tile_touched below), to be
//             exclusive-scanned into Offsets. Passes 2 and 3 share tile_rect() and
//             tile_touched(), so the emitted count is the counted one by construction, whoever
//             produced the 2D inputs.
//   3 emit:   for Gaussian g = Order[i], for each tile it touches (row-major),
//             TileKeys[Offsets[i] + k] = tile, EmitIds[Offsets[i] + k] = g and
//             Slots[Offsets[i] + k] = Offsets[i] + k (the slot itself: sorted along with the
//             keys, it leads each sorted entry back to where it was emitted), only below the
//             capacity. Emission follows depth order, so a stable sort by tile alone yields
//             (tile, depth, index) order, an overflow drops the farthest intersections, and a
//             Gaussian's intersections are contiguous in emission order — the rasterizer's
//             adjoint writes per-intersection partials there and reduces them per Gaussian.
//   4 ranges: from the tile-sorted keys and slots of the first min(Count[0], capacity)
//             intersections, TileRanges[tile] = [first, end) (zeroed by the caller beforehand)
//             and SortedIds[j] = EmitIds[SortedSlots[j]].
//
// Which tiles a Gaussian touches: those of its 3.33σ rectangle (the projection's radii, the
// gsplat contract) whose pixel centres come within the opacity-aware ellipse
// o·exp(−σ) ≥ 1/255, i.e. σ ≤ ln(255·o), where the rasterizer can give it a visible alpha. The
// least σ over a tile's rectangle of pixel centres is exact (a convex quadratic: 0 when the
// mean is inside, otherwise the least of the four edges' one-dimensional minima); the test
// allows the rasterizer's float32 rounding of σ at any pixel of the tile, so a dropped tile is
// one where every pixel skips the Gaussian and the image is the one the rectangle rule gives.
// A conic that is not positive definite keeps the whole rectangle; a non-finite mean, depth,
// conic or opacity, or an opacity below 1/255, touches no tile.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

#define SPLAT_TILE 16u

layout(push_constant) uniform BinParams {
    uint n;         // Gaussians (passes 1-3)
    uint capacity;  // intersection capacity (passes 3-4)
    uint tiles_x;
    uint tiles_y;
    uint width;     // image size in pixels (passes 2-3)
    uint height;
} params;

#if BIN_PASS == 1
layout(binding = 0) readonly buffer Depths { float depths[]; };
layout(binding = 1) writeonly buffer DepthKeys { uint depth_keys[]; };
layout(binding = 2) writeonly buffer Order { uint order[]; };
#elif BIN_PASS == 2 || BIN_PASS == 3
layout(binding = 0) readonly buffer Means2d { vec2 means2d[]; };
layout(binding = 1) readonly buffer Radii { ivec2 radii[]; };
layout(binding = 2) readonly buffer Order { uint order[]; };
layout(binding = 4) readonly buffer Depths { float depths[]; };
layout(binding = 5) readonly buffer Conics { float conics[]; };
layout(binding = 6) readonly buffer Opacities { float opacities[]; };
#if BIN_PASS == 2
layout(binding = 3) writeonly buffer TouchedSorted { uint touched_sorted[]; };
#else
layout(binding = 3) readonly buffer Offsets { uint offsets[]; };
layout(binding = 7) writeonly buffer TileKeys { uint tile_keys[]; };
layout(binding = 8) writeonly buffer EmitIds { uint emit_ids[]; };
layout(binding = 9) writeonly buffer Slots { uint slots[]; };
#endif
#elif BIN_PASS == 4
layout(binding = 0) readonly buffer Count { uint count_word[]; };
layout(binding = 1) readonly buffer TileKeys { uint tile_keys[]; };
layout(binding = 2) buffer TileRanges { uvec2 tile_ranges[]; };
layout(binding = 3) readonly buffer SortedSlots { uint sorted_slots[]; };
layout(binding = 4) readonly buffer EmitIds { uint emit_ids[]; };
layout(binding = 5) writeonly buffer SortedIds { uint sorted_ids[]; };
#endif

#if BIN_PASS == 2 || BIN_PASS == 3
bool finite(float v) {
    return !isinf(v) && !isnan(v);
}

// What a Gaussian needs for its tile test.
struct Footprint {
    uvec2 lo;      // tiles [lo, hi) of the 3.33σ rectangle; empty when it touches nothing
    uvec2 hi;
    vec2 mean;
    vec3 conic;    // (a, b, c): σ = ½(a·dx² + c·dy²) + b·dx·dy
    float limit;   // ln(255·o): the largest σ with a visible alpha
    bool ellipse;  // conic positive definite: test each tile; else keep the whole rectangle
};

// The footprint of Gaussian g: empty unless it is binnable (positive radii, finite mean,
// conic and opacity, a positive finite depth — the projection only emits those; other
// producers might not — and an opacity that can reach 1/255).
Footprint footprint(uint g) {
    Footprint f;
    ivec2 radius = radii[g];
    f.mean = means2d[g];
    f.conic = vec3(conics[3u * g], conics[3u * g + 1u], conics[3u * g + 2u]);
    float depth = depths[g];
    float opacity = opacities[g];
    f.lo = uvec2(0u);
    f.hi = uvec2(0u);
    f.limit = log(255.0 * opacity);
    f.ellipse = f.conic.x > 0.0 && f.conic.z > 0.0 && f.conic.x * f.conic.z - f.conic.y * f.conic.y > 0.0;
    bool binnable = radius.x > 0 && radius.y > 0 && finite(f.mean.x) && finite(f.mean.y) && depth > 0.0
        && finite(depth) && finite(f.conic.x) && finite(f.conic.y) && finite(f.conic.z) && finite(opacity)
        && opacity >= 1.0 / 255.0;
    if (!binnable) {
        return f;
    }
    vec2 r = vec2(radius);
    float tile = float(SPLAT_TILE);
    vec2 grid = vec2(params.tiles_x, params.tiles_y);
    f.lo = uvec2(clamp(floor((f.mean - r) / tile), vec2(0.0), grid));
    f.hi = uvec2(clamp(ceil((f.mean + r) / tile), vec2(0.0), grid));
    return f;
}

// Least of ½(p·u² + q·w²) + b·u·w over w in [w_lo, w_hi] at a fixed u (q > 0).
float edge_minimum(float p, float b, float q, float u, float w_lo, float w_hi) {
    float w = clamp(-b * u / q, w_lo, w_hi);
    return 0.5 * (p * u * u + q * w * w) + b * u * w;
}

// Whether tile (tx, ty) of f's rectangle holds a pixel centre where the Gaussian is visible.
bool tile_touched(Footprint f, uint tx, uint ty) {
    if (!f.ellipse) {
        return true;
    }
    // Pixel centres of the tile, relative to the mean.
    vec2 first = vec2(float(tx * SPLAT_TILE), float(ty * SPLAT_TILE)) + 0.5;
    vec2 last = vec2(float(min((tx + 1u) * SPLAT_TILE, params.width) - 1u),
                     float(min((ty + 1u) * SPLAT_TILE, params.height) - 1u)) + 0.5;
    vec2 lo = first - f.mean;
    vec2 hi = last - f.mean;
    float a = f.conic.x;
    float b = f.conic.y;
    float c = f.conic.z;
    float least = 0.0;
    if (lo.x > 0.0 || hi.x < 0.0 || lo.y > 0.0 || hi.y < 0.0) {
        least = min(min(edge_minimum(a, b, c, lo.x, lo.y, hi.y), edge_minimum(a, b, c, hi.x, lo.y, hi.y)),
                    min(edge_minimum(c, b, a, lo.y, lo.x, hi.x), edge_minimum(c, b, a, hi.y, lo.x, hi.x)));
    }
    // The rasterizer's σ at a pixel errs by a few ulps of the size of its terms, at most their
    // size at the tile's farthest corner; exp and the opacity product by a few ulps of α.
    vec2 far_corner = max(abs(lo), abs(hi));
    float terms = 0.5 * (abs(a) * far_corner.x * far_corner.x + abs(c) * far_corner.y * far_corner.y)
        + abs(b) * far_corner.x * far_corner.y;
    return least <= f.limit + 1e-3 + 1e-5 * terms;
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
    Footprint f = footprint(order[i]);
    uint touched = 0u;
    for (uint ty = f.lo.y; ty < f.hi.y; ++ty) {
        for (uint tx = f.lo.x; tx < f.hi.x; ++tx) {
            touched += tile_touched(f, tx, ty) ? 1u : 0u;
        }
    }
    touched_sorted[i] = touched;
#elif BIN_PASS == 3
    if (i >= params.n) {
        return;
    }
    uint g = order[i];
    Footprint f = footprint(g);
    uint slot = offsets[i];
    for (uint ty = f.lo.y; ty < f.hi.y; ++ty) {
        for (uint tx = f.lo.x; tx < f.hi.x; ++tx) {
            if (!tile_touched(f, tx, ty)) {
                continue;
            }
            if (slot >= params.capacity) {
                return;
            }
            tile_keys[slot] = ty * params.tiles_x + tx;
            emit_ids[slot] = g;
            slots[slot] = slot;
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
    sorted_ids[i] = emit_ids[sorted_slots[i]];
#endif
}
