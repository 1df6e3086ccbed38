#version 450
// Bilinear grid sample, PyTorch semantics (align_corners = False, zeros padding). Map planar
// [C][H][W]; Points [N][2] (x, y) in [-1, 1], x along W; Samples planar [C][N].
// x_pix = ((x + 1) W - 1) / 2, corners outside the map count as zero.
// GRID_SAMPLE_PASS selects the kernel (one invocation per point unless said otherwise):
//   1 forward:        Samples = grid_sample(Map, Points).
//   2 inverse keys:   for entry e = 4s + k (corner k of point s, k = 2·dy + dx), Keys[e] = the
//                     corner's texel y·W + x, or H·W when it lies outside the map, and
//                     Entries[e] = e; one invocation per entry. Sorted stably by key, these
//                     list per texel the (point, corner) pairs that read it, in point order.
//   3 inverse ranges: from the sorted keys of the 4N entries, TexelRanges[texel] = [first, end)
//                     (zeroed by the caller); one invocation per entry.
//   4 points adjoint: PointsGrad [N][2] from SamplesGrad [C][N].
//   5 map adjoint:    MapGrad [C][H][W] as a gather over the inverse map, one invocation per
//                     texel: d_map[c][t] = sum over its entries, in order, of d_samples[c][s]·w_k
//                     with the forward's own weights. No atomics: every run gives the same bytes.
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(push_constant) uniform GridSampleParams {
    uint n;
    uint channels;
    uint height;
    uint width;
} params;

#if GRID_SAMPLE_PASS == 1
layout(binding = 0) readonly buffer Map { float map_values[]; };
layout(binding = 1) readonly buffer Points { vec2 points[]; };
layout(binding = 2) writeonly buffer Samples { float samples[]; };
#elif GRID_SAMPLE_PASS == 2
layout(binding = 1) readonly buffer Points { vec2 points[]; };
layout(binding = 3) writeonly buffer Keys { uint keys[]; };
layout(binding = 4) writeonly buffer Entries { uint entries[]; };
#elif GRID_SAMPLE_PASS == 3
layout(binding = 3) readonly buffer Keys { uint keys[]; };
layout(binding = 5) buffer TexelRanges { uvec2 texel_ranges[]; };
#elif GRID_SAMPLE_PASS == 4
layout(binding = 0) readonly buffer Map { float map_values[]; };
layout(binding = 1) readonly buffer Points { vec2 points[]; };
layout(binding = 6) readonly buffer SamplesGrad { float d_samples[]; };
layout(binding = 7) writeonly buffer PointsGrad { vec2 d_points[]; };
#elif GRID_SAMPLE_PASS == 5
#define CHANNEL_GROUP 16u
layout(binding = 1) readonly buffer Points { vec2 points[]; };
layout(binding = 4) readonly buffer Entries { uint entries[]; };
layout(binding = 5) readonly buffer TexelRanges { uvec2 texel_ranges[]; };
layout(binding = 6) readonly buffer SamplesGrad { float d_samples[]; };
layout(binding = 8) writeonly buffer MapGrad { float d_map[]; };
#endif

#if GRID_SAMPLE_PASS != 3
// The four corners of point p: their texel offsets, whether each is inside the map, their
// bilinear weights (order: (x0, y0), (x1, y0), (x0, y1), (x1, y1)), and the fractions.
struct Corners {
    bool inside[4];
    int offset[4];
    float weight[4];
    float fx;
    float fy;
};

Corners corners(vec2 p) {
    int w = int(params.width);
    int h = int(params.height);
    float xp = ((p.x + 1.0) * float(w) - 1.0) * 0.5;
    float yp = ((p.y + 1.0) * float(h) - 1.0) * 0.5;
    float x0f = floor(xp);
    float y0f = floor(yp);
    Corners q;
    q.fx = xp - x0f;
    q.fy = yp - y0f;
    // Points far outside would overflow int; their corners are all outside anyway.
    ivec2 c0 = ivec2(clamp(x0f, -2.0, float(w) + 1.0), clamp(y0f, -2.0, float(h) + 1.0));
    bool in_x0 = c0.x >= 0 && c0.x < w;
    bool in_x1 = c0.x + 1 >= 0 && c0.x + 1 < w;
    bool in_y0 = c0.y >= 0 && c0.y < h;
    bool in_y1 = c0.y + 1 >= 0 && c0.y + 1 < h;
    q.inside = bool[4](in_y0 && in_x0, in_y0 && in_x1, in_y1 && in_x0, in_y1 && in_x1);
    q.offset = int[4](c0.y * w + c0.x, c0.y * w + c0.x + 1, (c0.y + 1) * w + c0.x, (c0.y + 1) * w + c0.x + 1);
    q.weight = float[4]((1.0 - q.fx) * (1.0 - q.fy), q.fx * (1.0 - q.fy), (1.0 - q.fx) * q.fy, q.fx * q.fy);
    return q;
}
#endif

void main() {
    uint i = linear_invocation_id();
    uint plane = params.height * params.width;
#if GRID_SAMPLE_PASS == 1
    if (i >= params.n) {
        return;
    }
    Corners q = corners(points[i]);
    for (uint c = 0u; c < params.channels; ++c) {
        float value = 0.0;
        for (int k = 0; k < 4; ++k) {
            if (q.inside[k]) {
                value += q.weight[k] * map_values[c * plane + uint(q.offset[k])];
            }
        }
        samples[c * params.n + i] = value;
    }
#elif GRID_SAMPLE_PASS == 2
    if (i >= 4u * params.n) {
        return;
    }
    Corners q = corners(points[i / 4u]);
    uint k = i % 4u;
    keys[i] = q.inside[k] ? uint(q.offset[k]) : plane;
    entries[i] = i;
#elif GRID_SAMPLE_PASS == 3
    uint count = 4u * params.n;
    if (i >= count) {
        return;
    }
    uint texel = keys[i];
    if (texel >= plane) {
        return;
    }
    if (i == 0u || keys[i - 1u] != texel) {
        texel_ranges[texel].x = i;
    }
    if (i + 1u == count || keys[i + 1u] != texel) {
        texel_ranges[texel].y = i + 1u;
    }
#elif GRID_SAMPLE_PASS == 4
    if (i >= params.n) {
        return;
    }
    Corners q = corners(points[i]);
    vec2 d_p = vec2(0.0);
    for (uint c = 0u; c < params.channels; ++c) {
        float g = d_samples[c * params.n + i];
        float v[4];
        for (int k = 0; k < 4; ++k) {
            v[k] = q.inside[k] ? map_values[c * plane + uint(q.offset[k])] : 0.0;
        }
        d_p.x += g * ((1.0 - q.fy) * (v[1] - v[0]) + q.fy * (v[3] - v[2]));
        d_p.y += g * ((1.0 - q.fx) * (v[2] - v[0]) + q.fx * (v[3] - v[1]));
    }
    d_points[i] = d_p * vec2(float(params.width), float(params.height)) * 0.5;
#elif GRID_SAMPLE_PASS == 5
    if (i >= plane) {
        return;
    }
    uvec2 range = texel_ranges[i];
    // Channels in groups, so each entry's weight is computed once per group.
    for (uint c0 = 0u; c0 < params.channels; c0 += CHANNEL_GROUP) {
        uint group = min(CHANNEL_GROUP, params.channels - c0);
        float sum[CHANNEL_GROUP];
        for (uint c = 0u; c < CHANNEL_GROUP; ++c) {
            sum[c] = 0.0;
        }
        for (uint j = range.x; j < range.y; ++j) {
            uint e = entries[j];
            uint s = e / 4u;
            float weight = corners(points[s]).weight[e % 4u];
            for (uint c = 0u; c < group; ++c) {
                sum[c] += d_samples[(c0 + c) * params.n + s] * weight;
            }
        }
        for (uint c = 0u; c < group; ++c) {
            d_map[(c0 + c) * plane + i] = sum[c];
        }
    }
#endif
}
