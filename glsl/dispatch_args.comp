#version 450
// Indirect dispatch arguments from a GPU-side count: groups = ceil(min(Count[0], capacity) /
// items_per_group), tiled like the recorder's 1-D dispatches: (min(groups, 65535),
// ceil(groups / 65535), 1). Zero groups gives (0, 1, 1), a legal empty dispatch.
layout(local_size_x = 1) in;

layout(binding = 0) readonly buffer Count { uint count_word[]; };
layout(binding = 1) writeonly buffer Args { uint args[]; };

layout(push_constant) uniform DispatchArgsParams {
    uint capacity;
    uint items_per_group;
} params;

void main() {
    uint count = min(count_word[0], params.capacity);
    uint groups = count == 0u ? 0u : (count - 1u) / params.items_per_group + 1u;
    uint x = min(groups, 65535u);
    uint y = groups == 0u ? 1u : (groups - 1u) / 65535u + 1u;
    args[0] = x;
    args[1] = y;
    args[2] = 1u;
}
