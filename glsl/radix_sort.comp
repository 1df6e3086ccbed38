#version 450
// One pass of a stable LSD radix sort of (u32 key, u32 value) pairs, reduce-then-scan:
//   RADIX_PASS 1 upsweep:   per tile of 2048 pairs, the histogram of the digit
//                           (key >> shift) & (2^bits - 1), written digit-major:
//                           TileHistograms[digit * num_tiles + tile]
//   (host)                  an exclusive scan of those 2^bits * num_tiles counts gives every
//                           (digit, tile) its first output slot: stability across tiles
//   RADIX_PASS 2 downsweep: each tile sorts itself stably by the digit in shared memory
//                           (rounds of <= 4 bits: per-thread bucket counts, a workgroup
//                           scan in bucket-major order, an exchange), then scatters
//                           pair p of digit d to TileOffsets[d * num_tiles + tile] + rank
// No subgroup size is assumed (the workgroup scan is built for any), no workgroup waits on
// another, and shared memory stays under 19 KiB.
// With RADIX_INDIRECT the pair count is min(Count[0], n): the dispatch is sized for the
// capacity n, tiles past the count write empty histograms and scatter nothing.
// With RADIX_KEY64 keys are 64-bit (uvec2: x = low word, y = high word) and shift runs to 56;
// digits are 8-bit aligned, so one never straddles the two words.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "scan_common.glsl"

#define RADIX_ITEMS 8u
#define RADIX_TILE 2048u
#define MAX_BINS 256u

#ifdef RADIX_KEY64
#define KEY uvec2
#define PADDING_KEY uvec2(0xFFFFFFFFu)
#else
#define KEY uint
#define PADDING_KEY 0xFFFFFFFFu
#endif

layout(binding = 0) readonly buffer KeysIn { KEY keys_in[]; };
#if RADIX_PASS == 1
layout(binding = 1) writeonly buffer TileHistograms { uint tile_histograms[]; };
#else
layout(binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(binding = 2) readonly buffer TileOffsets { uint tile_offsets[]; };
layout(binding = 3) writeonly buffer KeysOut { KEY keys_out[]; };
layout(binding = 5) writeonly buffer ValuesOut { uint values_out[]; };
#endif
#ifdef RADIX_INDIRECT
layout(binding = 4) readonly buffer Count { uint count_word[]; };
#endif

layout(push_constant) uniform RadixParams {
    uint n;         // pair count (direct) or capacity (indirect)
    uint shift;     // first key bit of this pass's digit
    uint bits;      // digit width, 1..8
    uint num_tiles; // tiles for the capacity: the histogram's stride
} params;

// The digit of this pass, before masking.
uint shifted(KEY key) {
#ifdef RADIX_KEY64
    return params.shift >= 32u ? key.y >> (params.shift - 32u) : key.x >> params.shift;
#else
    return key >> params.shift;
#endif
}

uint pair_count() {
#ifdef RADIX_INDIRECT
    return min(count_word[0], params.n);
#else
    return params.n;
#endif
}

#if RADIX_PASS == 1

shared uint histogram[MAX_BINS];

void main() {
    uint tile = linear_workgroup_id();
    if (tile >= params.num_tiles) {
        return;
    }
    uint t = gl_LocalInvocationID.x;
    uint n = pair_count();
    uint bins = 1u << params.bits;
    uint mask = bins - 1u;
    histogram[t] = 0u;
    barrier();
    uint base = tile * RADIX_TILE;
    for (uint i = 0u; i < RADIX_ITEMS; ++i) {
        uint index = base + i * LOCAL_SIZE_X + t;
        if (index < n) {
            atomicAdd(histogram[shifted(keys_in[index]) & mask], 1u);
        }
    }
    barrier();
    if (t < bins) {
        tile_histograms[t * params.num_tiles + tile] = histogram[t];
    }
}

#else

// Bucket counters [16][256] while ranking; the key/value exchange buffer otherwise.
shared uint exchange[16u * LOCAL_SIZE_X];
// Per digit: the tile's first global slot minus the digit's first local position.
shared uint digit_base[MAX_BINS];

void main() {
    uint tile = linear_workgroup_id();
    uint n = pair_count();
    uint base = tile * RADIX_TILE;
    if (tile >= params.num_tiles || base >= n) {
        return;
    }
    uint t = gl_LocalInvocationID.x;
    uint valid = min(RADIX_TILE, n - base);
    uint mask = (1u << params.bits) - 1u;

    // Coalesced loads, then each thread holds pairs t*8 .. t*8+7 ("blocked"), so the tile's
    // order is (thread, item) and every step below preserves it. Padding keys are all ones:
    // they carry the largest digit and, being last, stay behind every real pair.
    KEY keys[RADIX_ITEMS];
    uint values[RADIX_ITEMS];
    for (uint i = 0u; i < RADIX_ITEMS; ++i) {
        uint index = base + i * LOCAL_SIZE_X + t;
        KEY key = index < n ? keys_in[index] : PADDING_KEY;
#ifdef RADIX_KEY64
        exchange[i * LOCAL_SIZE_X + t] = key.x;
        exchange[RADIX_TILE + i * LOCAL_SIZE_X + t] = key.y;
#else
        exchange[i * LOCAL_SIZE_X + t] = key;
#endif
    }
    barrier();
    for (uint j = 0u; j < RADIX_ITEMS; ++j) {
#ifdef RADIX_KEY64
        keys[j] = uvec2(exchange[t * RADIX_ITEMS + j], exchange[RADIX_TILE + t * RADIX_ITEMS + j]);
#else
        keys[j] = exchange[t * RADIX_ITEMS + j];
#endif
    }
    barrier();
    for (uint i = 0u; i < RADIX_ITEMS; ++i) {
        uint index = base + i * LOCAL_SIZE_X + t;
        exchange[i * LOCAL_SIZE_X + t] = index < n ? values_in[index] : 0u;
    }
    barrier();
    for (uint j = 0u; j < RADIX_ITEMS; ++j) {
        values[j] = exchange[t * RADIX_ITEMS + j];
    }
    barrier();

    for (uint round_shift = 0u; round_shift < params.bits; round_shift += 4u) {
        uint round_bits = min(4u, params.bits - round_shift);
        uint buckets = 1u << round_bits;
        uint bucket_mask = buckets - 1u;
        // Thread t owns column t of the counters: no barrier needed to count its own pairs.
        for (uint b = 0u; b < buckets; ++b) {
            exchange[b * LOCAL_SIZE_X + t] = 0u;
        }
        uint rank[RADIX_ITEMS];
        uint bucket[RADIX_ITEMS];
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            bucket[j] = ((shifted(keys[j]) & mask) >> round_shift) & bucket_mask;
            uint slot = bucket[j] * LOCAL_SIZE_X + t;
            rank[j] = exchange[slot];
            exchange[slot] = rank[j] + 1u;
        }
        barrier();
        // Exclusive scan of the counters in bucket-major order: thread t scans entries
        // [t * buckets, (t + 1) * buckets) serially, the workgroup scan joins the threads.
        uint first = t * buckets;
        uint sum = 0u;
        for (uint e = 0u; e < buckets; ++e) {
            sum += exchange[first + e];
        }
        uint workgroup_total;
        uint running = workgroup_exclusive_scan(sum, workgroup_total);
        for (uint e = 0u; e < buckets; ++e) {
            uint count = exchange[first + e];
            exchange[first + e] = running;
            running += count;
        }
        barrier();
        uint destination[RADIX_ITEMS];
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            destination[j] = exchange[bucket[j] * LOCAL_SIZE_X + t] + rank[j];
        }
        barrier();
#ifdef RADIX_KEY64
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            exchange[destination[j]] = keys[j].x;
            exchange[RADIX_TILE + destination[j]] = keys[j].y;
        }
        barrier();
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            keys[j] = uvec2(exchange[t * RADIX_ITEMS + j], exchange[RADIX_TILE + t * RADIX_ITEMS + j]);
        }
#else
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            exchange[destination[j]] = keys[j];
        }
        barrier();
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            keys[j] = exchange[t * RADIX_ITEMS + j];
        }
#endif
        barrier();
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            exchange[destination[j]] = values[j];
        }
        barrier();
        for (uint j = 0u; j < RADIX_ITEMS; ++j) {
            values[j] = exchange[t * RADIX_ITEMS + j];
        }
        barrier();
    }

    // The tile is sorted by digit. A digit's first local position is where the digit
    // changes; its global slot comes from the scanned histograms.
    if (t <= mask) {
        digit_base[t] = tile_offsets[t * params.num_tiles + tile];
    }
    uint digit[RADIX_ITEMS];
    for (uint j = 0u; j < RADIX_ITEMS; ++j) {
        digit[j] = shifted(keys[j]) & mask;
        exchange[t * RADIX_ITEMS + j] = digit[j];
    }
    barrier();
    for (uint j = 0u; j < RADIX_ITEMS; ++j) {
        uint p = t * RADIX_ITEMS + j;
        if (p < valid && (p == 0u || exchange[p - 1u] != digit[j])) {
            digit_base[digit[j]] -= p;
        }
    }
    barrier();
    for (uint j = 0u; j < RADIX_ITEMS; ++j) {
        uint p = t * RADIX_ITEMS + j;
        if (p < valid) {
            uint slot = digit_base[digit[j]] + p;
            keys_out[slot] = keys[j];
            values_out[slot] = values[j];
        }
    }
}

#endif
