// Workgroup-wide exclusive scan built from subgroup scans, for any subgroup size: subgroup
// totals go to shared memory and the first subgroup scans them in chunks of its own size.
// Requires GL_KHR_shader_subgroup_basic and _arithmetic, a 1-D workgroup of SCAN_WG threads.
#ifndef TEXAVATARS_SCAN_COMMON_GLSL
#define TEXAVATARS_SCAN_COMMON_GLSL

#define SCAN_WG LOCAL_SIZE_X
#define SCAN_ITEMS 8u
#define SCAN_BLOCK 2048u
#define SCAN_BLOCK_SHIFT 11u

// One slot per subgroup (at most SCAN_WG of them) plus the workgroup total.
shared uint scan_subgroup_totals[SCAN_WG + 1u];

uint workgroup_exclusive_scan(uint value, out uint workgroup_total) {
    uint inclusive = subgroupInclusiveAdd(value);
    uint subgroup_total = subgroupAdd(value);
    if (subgroupElect()) {
        scan_subgroup_totals[gl_SubgroupID] = subgroup_total;
    }
    barrier();
    if (gl_SubgroupID == 0u) {
        uint carry = 0u;
        for (uint base = 0u; base < gl_NumSubgroups; base += gl_SubgroupSize) {
            uint i = base + gl_SubgroupInvocationID;
            uint v = i < gl_NumSubgroups ? scan_subgroup_totals[i] : 0u;
            uint v_inclusive = subgroupInclusiveAdd(v);
            if (i < gl_NumSubgroups) {
                scan_subgroup_totals[i] = carry + v_inclusive - v;
            }
            carry += subgroupAdd(v);
        }
        if (subgroupElect()) {
            scan_subgroup_totals[gl_NumSubgroups] = carry;
        }
    }
    barrier();
    workgroup_total = scan_subgroup_totals[gl_NumSubgroups];
    uint result = scan_subgroup_totals[gl_SubgroupID] + inclusive - value;
    barrier();
    return result;
}

#endif
