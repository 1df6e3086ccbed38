#version 450
// One pass of a stable LSD radix sort of (key, u32 value) pairs, reduce-then-scan, three
// dispatches per pass over tiles of RADIX_TILE = 2048 pairs:
//   RADIX_PASS 1 upsweep:   per tile, the histogram of the pass digit
//                           (key >> shift) & (2^bits - 1), tile-major:
//                           TileHistograms[tile * max(2^bits, 4) + digit]
//   RADIX_PASS 3 row scan:  one workgroup per four digits scans their counts over the tiles
//                           in place (exclusive; one uvec4 per tile) and writes their totals
//                           to DigitTotals[digit]
//   RADIX_PASS 2 downsweep: each tile sorts itself stably by the digit in shared memory and
//                           writes position p of digit d to
//                           (DigitTotals below d) + TileOffsets[tile][d] + (p - d's first p);
//                           d's count in the tile is the next tile's offset minus this one's
// Downsweep: invocation i holds the tile's positions [i * ITEMS, (i + 1) * ITEMS) ("blocked").
// A digit of up to 8 bits is ranked in rounds of at most ROUND_BITS (4; 5 in the variant for
// 9..10-bit digits, 32-bit keys only, so a 10-bit key sorts in one pass), low bits first. Per
// round, no shared-memory counters: each invocation counts its items per round digit in
// registers (8-bit fields, select chains rather than indexing), subgroup inclusive scans of the
// counts (two 16-bit fields per word) and one workgroup scan over (word, subgroup) give each
// (invocation, round digit) its first position, and the pairs move there (scattered stores,
// blocked uvec4 reloads). Every step keeps the order (invocation, item), so the sort is stable.
// No workgroup waits for another (no forward-progress assumption); no subgroup size is assumed
// (the scan order is the one workgroup_exclusive_scan defines; any number of subgroups);
// shared memory < 31 KiB. On CPU drivers, where every shared or buffer access is a per-lane
// loop and both sides of a branch run, this keeps the accesses per pair few: two loads, two
// reorder stores and a quarter reload per round, one offset load and two stores.
// With RADIX_INDIRECT the pair count is min(Count[0], n): dispatches are sized for the
// capacity n, tiles past the count write empty histograms and scatter nothing.
// With RADIX_KEY64 keys are 64-bit (uvec2: x = low word, y = high word), digits <= 8 bits,
// and a digit may straddle the two words.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_control_flow_attributes : require

// 64 invocations in every pass: on CPU drivers each barrier switches between fewer
// coroutines; on GPUs one or two subgroups with 32 items each.
#define LOCAL_SIZE_X 64u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "scan_common.glsl"

#define RADIX_TILE 2048u
#define ITEMS (RADIX_TILE / LOCAL_SIZE_X)
// Digit bits per downsweep round (4, or 5 for the variant that takes 9..10-bit digits).
#ifndef ROUND_BITS
#define ROUND_BITS 4
#endif
#define ROUND_BINS (1u << ROUND_BITS)
#define COUNT_WORDS (ROUND_BINS / 4u)
#define SCAN_WORDS (ROUND_BINS / 2u)

#ifdef RADIX_KEY64
#define KEY uvec2
#define PADDING_KEY uvec2(0xFFFFFFFFu)
#define MAX_BINS 256u
#else
#define KEY uint
#define PADDING_KEY 0xFFFFFFFFu
#if ROUND_BITS == 5 || RADIX_PASS != 2
#define MAX_BINS 1024u
#else
#define MAX_BINS 256u
#endif
#endif
#define MAX_PER ((MAX_BINS + LOCAL_SIZE_X - 1u) / LOCAL_SIZE_X)

#if RADIX_PASS == 1
layout(binding = 0) readonly buffer KeysIn { KEY keys_in[]; };
layout(binding = 1) writeonly buffer TileHistograms { uint tile_histograms[]; };
#elif RADIX_PASS == 3
layout(binding = 1) buffer TileHistograms { uvec4 tile_histograms[]; };
layout(binding = 6) writeonly buffer DigitTotals { uvec4 digit_totals[]; };
#else
layout(binding = 0) readonly buffer KeysIn { KEY keys_in[]; };
layout(binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(binding = 2) readonly buffer TileOffsets { uint tile_offsets[]; };
layout(binding = 3) writeonly buffer KeysOut { KEY keys_out[]; };
layout(binding = 5) writeonly buffer ValuesOut { uint values_out[]; };
layout(binding = 6) readonly buffer DigitTotals { uint digit_totals[]; };
#endif
#ifdef RADIX_INDIRECT
layout(binding = 4) readonly buffer Count { uint count_word[]; };
#endif

layout(push_constant) uniform RadixParams {
    uint n;         // pair count (direct) or capacity (indirect)
    uint shift;     // first key bit of this pass's digit
    uint bits;      // digit width: 1..10 (32-bit keys), 1..8 (64-bit keys)
    uint num_tiles; // tiles for the capacity: the histogram's stride
} params;

// The pass digit of a key.
uint digit_of(KEY key) {
    uint mask = (1u << params.bits) - 1u;
#ifdef RADIX_KEY64
    uint s = params.shift;
    if (s >= 32u) {
        return (key.y >> (s - 32u)) & mask;
    }
    // A digit straddling the words takes its high bits from y (s > 0 here keeps the shift < 32).
    uint low = key.x >> s;
    return (s == 0u ? low : low | (key.y << (32u - s))) & mask;
#else
    return (key >> params.shift) & mask;
#endif
}

// Histogram words per tile: the bins, at least 4 so the row scan takes whole uvec4s.
uint row_stride() {
    return max(1u << params.bits, 4u);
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
    for (uint d = t; d < bins; d += LOCAL_SIZE_X) {
        histogram[d] = 0u;
    }
    barrier();
    uint base = tile * RADIX_TILE;
    for (uint i = 0u; i < ITEMS; ++i) {
        uint index = base + i * LOCAL_SIZE_X + t;
        if (index < n) {
            atomicAdd(histogram[digit_of(keys_in[index])], 1u);
        }
    }
    barrier();
    for (uint d = t; d < row_stride(); d += LOCAL_SIZE_X) {
        tile_histograms[tile * row_stride() + d] = d < bins ? histogram[d] : 0u;
    }
}

#elif RADIX_PASS == 3

// workgroup_exclusive_scan of four values at once.
shared uvec4 scan4_subgroup_totals[LOCAL_SIZE_X + 1u];

uvec4 workgroup_exclusive_scan4(uvec4 value, out uvec4 workgroup_total) {
    uvec4 inclusive = subgroupInclusiveAdd(value);
    uvec4 subgroup_total = subgroupAdd(value);
    if (subgroupElect()) {
        scan4_subgroup_totals[gl_SubgroupID] = subgroup_total;
    }
    barrier();
    if (gl_SubgroupID == 0u) {
        uvec4 carry = uvec4(0u);
        for (uint base = 0u; base < gl_NumSubgroups; base += gl_SubgroupSize) {
            uint i = base + gl_SubgroupInvocationID;
            uvec4 v = i < gl_NumSubgroups ? scan4_subgroup_totals[i] : uvec4(0u);
            uvec4 v_inclusive = subgroupInclusiveAdd(v);
            if (i < gl_NumSubgroups) {
                scan4_subgroup_totals[i] = carry + v_inclusive - v;
            }
            carry += subgroupAdd(v);
        }
        if (subgroupElect()) {
            scan4_subgroup_totals[gl_NumSubgroups] = carry;
        }
    }
    barrier();
    workgroup_total = scan4_subgroup_totals[gl_NumSubgroups];
    uvec4 result = scan4_subgroup_totals[gl_SubgroupID] + inclusive - value;
    barrier();
    return result;
}

void main() {
    // Digits 4g .. 4g + 3 of every tile row: one uvec4 per tile.
    uint group = linear_workgroup_id();
    uint row_vectors = row_stride() / 4u;
    if (group >= row_vectors) {
        return;
    }
    uint ignored;
    // This invocation's place in the scan order (it owns SCAN_ITEMS consecutive tiles).
    uint me = workgroup_exclusive_scan(1u, ignored);
    uvec4 carry = uvec4(0u);
    for (uint chunk = 0u; chunk < params.num_tiles; chunk += LOCAL_SIZE_X * SCAN_ITEMS) {
        uint first = chunk + me * SCAN_ITEMS;
        uvec4 counts[SCAN_ITEMS];
        uvec4 sum = uvec4(0u);
        [[unroll]] for (uint i = 0u; i < SCAN_ITEMS; ++i) {
            counts[i] = first + i < params.num_tiles ? tile_histograms[(first + i) * row_vectors + group] : uvec4(0u);
            sum += counts[i];
        }
        uvec4 chunk_total;
        uvec4 running = carry + workgroup_exclusive_scan4(sum, chunk_total);
        [[unroll]] for (uint i = 0u; i < SCAN_ITEMS; ++i) {
            if (first + i < params.num_tiles) {
                tile_histograms[(first + i) * row_vectors + group] = running;
            }
            running += counts[i];
        }
        carry += chunk_total;
    }
    if (me == 0u) {
        digit_totals[group] = carry;
    }
}

#else

// The reorder buffers, as uvec4 so a thread reloads its ITEMS consecutive slots in ITEMS / 4
// loads; one pad uvec4 per 8 keeps those loads off one bank on a GPU. Scattered stores write
// single components.
#define PADQ(q) ((q) + ((q) >> 3u))
#define EXCHANGE_VECS PADQ(RADIX_TILE / 4u)
shared uvec4 exchange_keys[EXCHANGE_VECS];
#ifdef RADIX_KEY64
shared uvec4 exchange_keys_high[EXCHANGE_VECS];
#endif
shared uvec4 exchange_values[EXCHANGE_VECS];
// Per pass digit: its global first slot minus its first position in the sorted tile.
shared uint digit_base[MAX_BINS];
// Per (scan word, subgroup), word-major: subgroup totals of two 16-bit round-digit counts, then
// their exclusive scan; then per word the correction that makes them first positions.
shared uint subgroup_words[SCAN_WORDS * LOCAL_SIZE_X];
shared uint word_correction[SCAN_WORDS];

void store_pair(uint p, KEY key, uint value) {
    uint q = PADQ(p >> 2u);
    uint c = p & 3u;
#ifdef RADIX_KEY64
    exchange_keys[q][c] = key.x;
    exchange_keys_high[q][c] = key.y;
#else
    exchange_keys[q][c] = key;
#endif
    exchange_values[q][c] = value;
}

// Slots [first, first + ITEMS) of the reorder buffers.
void load_run(uint first, out KEY keys[ITEMS], out uint values[ITEMS]) {
    [[unroll]] for (uint v = 0u; v < ITEMS / 4u; ++v) {
        uint q = PADQ(first / 4u + v);
        uvec4 k = exchange_keys[q];
#ifdef RADIX_KEY64
        uvec4 h = exchange_keys_high[q];
#endif
        uvec4 w = exchange_values[q];
        [[unroll]] for (uint c = 0u; c < 4u; ++c) {
#ifdef RADIX_KEY64
            keys[4u * v + c] = uvec2(k[c], h[c]);
#else
            keys[4u * v + c] = k[c];
#endif
            values[4u * v + c] = w[c];
        }
    }
}

// First positions in the tile of this invocation's items by the round digit
// (digit_of(key) >> shift) & mask, stable in (invocation, item) order: counts per round digit
// in registers (8-bit fields, select chains rather than indexing), widened to pairs of 16-bit
// fields, subgroup inclusive scans, and one workgroup scan over (word, subgroup).
void rank(uint shift, uint mask, KEY keys[ITEMS], out uint position[ITEMS], uint me, bool highest_lane) {
    uint counts[COUNT_WORDS];
    [[unroll]] for (uint w = 0u; w < COUNT_WORDS; ++w) {
        counts[w] = 0u;
    }
    uint digit[ITEMS];
    [[unroll]] for (uint j = 0u; j < ITEMS; ++j) {
        uint d = (digit_of(keys[j]) >> shift) & mask;
        uint word_index = d >> 2u;
        uint field = (d & 3u) * 8u;
        uint word = counts[0];
        [[unroll]] for (uint w = 1u; w < COUNT_WORDS; ++w) {
            word = word_index == w ? counts[w] : word;
        }
        position[j] = (word >> field) & 0xFFu;
        [[unroll]] for (uint w = 0u; w < COUNT_WORDS; ++w) {
            counts[w] += word_index == w ? (1u << field) : 0u;
        }
        digit[j] = d;
    }
    uint subgroups = gl_NumSubgroups;
    uint first[SCAN_WORDS];
    [[unroll]] for (uint w = 0u; w < SCAN_WORDS; ++w) {
        uint half_word = (counts[w >> 1u] >> ((w & 1u) * 16u)) & 0xFFFFu;
        uint pair = (half_word & 0xFFu) | ((half_word >> 8u) << 16u);
        uint inclusive = subgroupInclusiveAdd(pair);
        first[w] = inclusive - pair;
        if (highest_lane) {
            subgroup_words[w * subgroups + gl_SubgroupID] = inclusive;
        }
    }
    barrier();
    // Exclusive scan of the packed subgroup totals in (word, subgroup) order: each field then
    // counts its digit in earlier subgroups plus the same-parity digits of earlier words.
    uint entries = SCAN_WORDS * subgroups;
    uint per_entry = (entries + LOCAL_SIZE_X - 1u) / LOCAL_SIZE_X;
    uint entry = me * per_entry;
    uint sum = 0u;
    for (uint e = 0u; e < per_entry; ++e) {
        sum += entry + e < entries ? subgroup_words[entry + e] : 0u;
    }
    uint total;
    uint running = workgroup_exclusive_scan(sum, total);
    for (uint e = 0u; e < per_entry; ++e) {
        if (entry + e < entries) {
            uint v = subgroup_words[entry + e];
            subgroup_words[entry + e] = running;
            running += v;
        }
    }
    barrier();
    // What the other parity adds: digit 2w comes after every odd digit below it, digit 2w + 1
    // after every even digit up to 2w.
    if (me < SCAN_WORDS) {
        uint odd_below = subgroup_words[me * subgroups] >> 16u;
        uint even_through = (me + 1u < SCAN_WORDS ? subgroup_words[(me + 1u) * subgroups] : total) & 0xFFFFu;
        word_correction[me] = odd_below | (even_through << 16u);
    }
    barrier();
    for (uint e = 0u; e < per_entry; ++e) {
        if (entry + e < entries) {
            subgroup_words[entry + e] += word_correction[(entry + e) / subgroups];
        }
    }
    barrier();
    [[unroll]] for (uint w = 0u; w < SCAN_WORDS; ++w) {
        first[w] += subgroup_words[w * subgroups + gl_SubgroupID];
    }
    [[unroll]] for (uint j = 0u; j < ITEMS; ++j) {
        uint d = digit[j];
        uint word_index = d >> 1u;
        uint word = first[0];
        [[unroll]] for (uint w = 1u; w < SCAN_WORDS; ++w) {
            word = word_index == w ? first[w] : word;
        }
        position[j] += (word >> ((d & 1u) * 16u)) & 0xFFFFu;
    }
}

void main() {
    uint tile = linear_workgroup_id();
    uint n = pair_count();
    uint base = tile * RADIX_TILE;
    if (tile >= params.num_tiles || base >= n) {
        return;
    }
    uint t = gl_LocalInvocationID.x;
    uint valid = min(RADIX_TILE, n - base);
    uint bins = 1u << params.bits;
    uint ignored;
    // This invocation's place in the order the workgroup and subgroup scans use: its items are
    // the tile's positions [me * ITEMS, (me + 1) * ITEMS).
    uint me = workgroup_exclusive_scan(1u, ignored);
    bool highest_lane = gl_SubgroupInvocationID == subgroupMax(gl_SubgroupInvocationID);

    // digit_base = global first slot of (digit, tile) minus the digit's first position in the
    // tile: the digit's count in this tile is the next tile's offset minus this one's.
    uint totals[MAX_PER];
    uint offsets[MAX_PER];
    uint here[MAX_PER];
    uint totals_sum = 0u;
    uint local_sum = 0u;
    [[unroll]] for (uint k = 0u; k < MAX_PER; ++k) {
        uint d = me * MAX_PER + k;
        totals[k] = 0u;
        offsets[k] = 0u;
        here[k] = 0u;
        if (d < bins) {
            totals[k] = digit_totals[d];
            offsets[k] = tile_offsets[tile * row_stride() + d];
            uint next = tile + 1u < params.num_tiles ? tile_offsets[(tile + 1u) * row_stride() + d] : totals[k];
            here[k] = next - offsets[k];
        }
        totals_sum += totals[k];
        local_sum += here[k];
    }
    uint global_start = workgroup_exclusive_scan(totals_sum, ignored);
    uint local_start = workgroup_exclusive_scan(local_sum, ignored);
    [[unroll]] for (uint k = 0u; k < MAX_PER; ++k) {
        uint d = me * MAX_PER + k;
        if (d < bins) {
            digit_base[d] = global_start + offsets[k] - local_start;
        }
        global_start += totals[k];
        local_start += here[k];
    }

    KEY keys[ITEMS];
    uint values[ITEMS];
    [[unroll]] for (uint j = 0u; j < ITEMS; ++j) {
        uint index = base + me * ITEMS + j;
        keys[j] = index < n ? keys_in[index] : PADDING_KEY;
        values[j] = index < n ? values_in[index] : 0u;
    }

    // Rounds of at most ROUND_BITS digit bits, low first: a two-round pass reorders the tile
    // after the first and reloads it in the new order.
    uint first_bits = min(params.bits, uint(ROUND_BITS));
    uint position[ITEMS];
    if (params.bits > uint(ROUND_BITS)) {
        rank(0u, (1u << first_bits) - 1u, keys, position, me, highest_lane);
        [[unroll]] for (uint j = 0u; j < ITEMS; ++j) {
            store_pair(position[j], keys[j], values[j]);
        }
        barrier();
        load_run(me * ITEMS, keys, values);
        barrier();
    }
    uint last_shift = params.bits > uint(ROUND_BITS) ? first_bits : 0u;
    rank(last_shift, (1u << (params.bits - last_shift)) - 1u, keys, position, me, highest_lane);
#ifdef RADIX_SCATTER
    // Straight from registers to the slots: position p of digit d goes to digit_base[d] + p.
    // Padding (all-ones keys, last in input order) ranks past `valid`.
    [[unroll]] for (uint j = 0u; j < ITEMS; ++j) {
        if (position[j] < valid) {
            uint slot = digit_base[digit_of(keys[j])] + position[j];
            keys_out[slot] = keys[j];
            values_out[slot] = values[j];
        }
    }
#else
    [[unroll]] for (uint j = 0u; j < ITEMS; ++j) {
        store_pair(position[j], keys[j], values[j]);
    }
    barrier();
#endif

#ifndef RADIX_SCATTER
    // The tile is sorted in shared memory. Invocations take consecutive positions (a subgroup's
    // stores hit few cache lines); position p of digit d goes to digit_base[d] + p. Padding
    // (all-ones keys, last in input order) sits past `valid`.
    [[unroll]] for (uint i = 0u; i < ITEMS; ++i) {
        uint p = i * LOCAL_SIZE_X + me;
        if (p < valid) {
            uint q = PADQ(p >> 2u);
            uint c = p & 3u;
#ifdef RADIX_KEY64
            KEY key = uvec2(exchange_keys[q][c], exchange_keys_high[q][c]);
#else
            KEY key = exchange_keys[q][c];
#endif
            uint slot = digit_base[digit_of(key)] + p;
            keys_out[slot] = key;
            values_out[slot] = exchange_values[q][c];
        }
    }
#endif
}

#endif
