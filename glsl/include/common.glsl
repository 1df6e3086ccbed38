// Shared helpers for every kernel. See engine/src/recorder.rs for the dispatch-tiling contract:
// 1-D dispatches past 65,535 workgroups arrive as a 2-D grid whose last row is padded, so
// kernels bound their work by their own element count, never by gl_NumWorkGroups.
#ifndef TEXAVATARS_COMMON_GLSL
#define TEXAVATARS_COMMON_GLSL

// gl_WorkGroupSize read before the layout declaration silently evaluates to 1, so kernels
// state their size as LOCAL_SIZE_X, declare the layout with it, and only then include this.
#ifndef LOCAL_SIZE_X
#error "define LOCAL_SIZE_X and declare layout(local_size_x = LOCAL_SIZE_X) before including common.glsl"
#endif

uint linear_workgroup_id() {
    return gl_WorkGroupID.x + gl_WorkGroupID.y * gl_NumWorkGroups.x;
}

uint linear_invocation_id() {
    return linear_workgroup_id() * LOCAL_SIZE_X + gl_LocalInvocationID.x;
}

// ceil(n / 2^shift) without overflow for n near 2^32.
uint ceil_shift(uint n, uint shift) {
    return n == 0u ? 0u : ((n - 1u) >> shift) + 1u;
}

#endif
