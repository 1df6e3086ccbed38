#version 450
// Exclusive prefix sum of u32, reduce-then-scan (no inter-workgroup forward progress needed).
// Blocks of SCAN_BLOCK = 2048 elements (256 threads × 8). Passes, chosen by SCAN_PASS:
//   1 reduce:    Src (n) -> BlockSums (ceil(n / 2048)), one sum per block
//   2 downsweep: Src + scanned BlockOffsets -> Dst, exclusive within each block plus its offset
//   3 single:    one workgroup scans n <= 2048 elements: Src -> Dst, and writes Total[0];
//                with FLAG_CARRY_IN it first adds CarryIn[0] (the running total of the chunks
//                before this one, when the host splits an input past maxStorageBufferRange)
// With SCAN_INDIRECT this chunk's element count is clamp(Count[0] - chunk_base, 0, n), and
// this level counts ceil(that / 2^level_shift): the count stays on the GPU and the dispatch is
// sized for the capacity; surplus blocks exit.
// Src and Dst may alias (in place): every block reads all its input before writing.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"
#include "scan_common.glsl"
#include "flags_scan.glsl"

layout(binding = 0) readonly buffer Src { uint src[]; };
#if SCAN_PASS == 1
layout(binding = 1) writeonly buffer BlockSums { uint block_sums[]; };
#elif SCAN_PASS == 2
layout(binding = 1) readonly buffer BlockOffsets { uint block_offsets[]; };
layout(binding = 2) writeonly buffer Dst { uint dst[]; };
#else
layout(binding = 2) writeonly buffer Dst { uint dst[]; };
layout(binding = 3) writeonly buffer Total { uint total[]; };
layout(binding = 5) readonly buffer CarryIn { uint carry_in[]; };
#endif
#ifdef SCAN_INDIRECT
layout(binding = 4) readonly buffer Count { uint count_word[]; };
#endif

layout(push_constant) uniform ScanParams {
    uint n;           // this level's element count (direct), or this chunk's capacity (indirect)
    uint level_shift; // indirect only: this level counts ceil(count / 2^level_shift) elements
    uint chunk_base;  // indirect only: index of this chunk's first element
    uint flags;       // FLAG_CARRY_IN: single pass adds CarryIn[0]
} params;

uint element_count() {
#ifdef SCAN_INDIRECT
    uint count = count_word[0];
    count = count > params.chunk_base ? count - params.chunk_base : 0u;
    return ceil_shift(min(count, params.n), params.level_shift);
#else
    return params.n;
#endif
}

shared uint tile[SCAN_BLOCK];

void main() {
    uint n = element_count();
    uint block = linear_workgroup_id();
    uint base = block * SCAN_BLOCK;
    uint t = gl_LocalInvocationID.x;
#if SCAN_PASS == 3
    block = 0u;
    base = 0u;
#else
    if (base >= n) {
        return;
    }
#endif

#if SCAN_PASS == 1
    uint sum = 0u;
    for (uint i = 0u; i < SCAN_ITEMS; ++i) {
        uint index = base + i * SCAN_WG + t;
        sum += index < n ? src[index] : 0u;
    }
    uint block_total;
    workgroup_exclusive_scan(sum, block_total);
    if (t == 0u) {
        block_sums[block] = block_total;
    }
#else
    // Coalesced load into shared memory, then each thread scans 8 consecutive elements.
    for (uint i = 0u; i < SCAN_ITEMS; ++i) {
        uint index = base + i * SCAN_WG + t;
        tile[i * SCAN_WG + t] = index < n ? src[index] : 0u;
    }
    barrier();
    uint running = 0u;
    uint local_values[SCAN_ITEMS];
    for (uint j = 0u; j < SCAN_ITEMS; ++j) {
        local_values[j] = running;
        running += tile[t * SCAN_ITEMS + j];
    }
    uint block_total;
    uint offset = workgroup_exclusive_scan(running, block_total);
#if SCAN_PASS == 2
    offset += block_offsets[block];
#else
    uint carry = (params.flags & FLAG_CARRY_IN) != 0u ? carry_in[0] : 0u;
    offset += carry;
#endif
    for (uint j = 0u; j < SCAN_ITEMS; ++j) {
        tile[t * SCAN_ITEMS + j] = offset + local_values[j];
    }
    barrier();
    for (uint i = 0u; i < SCAN_ITEMS; ++i) {
        uint index = base + i * SCAN_WG + t;
        if (index < n) {
            dst[index] = tile[i * SCAN_WG + t];
        }
    }
#if SCAN_PASS == 3
    // Every invocation read CarryIn before the barrier above, so writing Total (which may
    // alias it) afterwards is safe.
    if (t == 0u) {
        total[0] = carry + block_total;
    }
#endif
#endif
}
