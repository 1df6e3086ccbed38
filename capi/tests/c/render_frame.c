/* A native host of the TexAvatars C ABI: it owns its Vulkan instance, device, queue, command
 * buffer, fence and readback buffer, records an avatar's frame into its own command buffer
 * and writes the image it read back.
 *
 *   render_frame AVATAR FRAME IMAGE
 *
 * FRAME (little endian): u32 width, u32 height, u32 V, V*3 f32 vertices, 100 f32 expression,
 * 15 f32 pose, 128 f32 emotion, 9 f32 K (row-major), 16 f32 world_to_camera (row-major).
 * IMAGE: the planar [3][H][W] floats. With TEXAVATARS_VALIDATION=1 the Khronos validation
 * layer is enabled (its messages go to stdout). Also prints the messages of calls that must
 * be refused ("refused: <what> <status> <message>"). Last it records one more frame, waits for
 * its fence and destroys the renderer without txav_renderer_completed, which must release the
 * frame's resources (else the layer reports them when the device is destroyed). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <vulkan/vulkan.h>

#include "texavatars.h"

#define VK(call)                                                                  \
    do {                                                                          \
        VkResult r_ = (call);                                                     \
        if (r_ != VK_SUCCESS) {                                                   \
            fprintf(stderr, "%s failed: %d\n", #call, (int)r_);                   \
            exit(2);                                                              \
        }                                                                         \
    } while (0)
#define TXAV(call)                                                                \
    do {                                                                          \
        TxavStatus s_ = (call);                                                   \
        if (s_ != TXAV_OK) {                                                      \
            fprintf(stderr, "%s failed: %d %s\n", #call, (int)s_, txav_last_error()); \
            exit(3);                                                              \
        }                                                                         \
    } while (0)

static void *read_file(const char *path, size_t *size) {
    FILE *f = fopen(path, "rb");
    if (!f) { perror(path); exit(2); }
    fseek(f, 0, SEEK_END);
    *size = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    void *data = malloc(*size);
    if (fread(data, 1, *size, f) != *size) { perror(path); exit(2); }
    fclose(f);
    return data;
}

static uint32_t memory_type(VkPhysicalDevice pd, uint32_t bits, VkMemoryPropertyFlags flags) {
    VkPhysicalDeviceMemoryProperties props;
    vkGetPhysicalDeviceMemoryProperties(pd, &props);
    for (uint32_t i = 0; i < props.memoryTypeCount; ++i)
        if ((bits & (1u << i)) && (props.memoryTypes[i].propertyFlags & flags) == flags) return i;
    fprintf(stderr, "no host-visible memory\n");
    exit(2);
}

static void refused(const char *what, TxavStatus s) {
    printf("refused: %s %d %s\n", what, (int)s, txav_last_error());
    if (s == TXAV_OK) exit(4);
}

int main(int argc, char **argv) {
    if (argc != 4) { fprintf(stderr, "usage: render_frame AVATAR FRAME IMAGE\n"); return 1; }
    size_t frame_size;
    uint8_t *frame = read_file(argv[2], &frame_size);
    uint32_t width, height, v;
    memcpy(&width, frame, 4);
    memcpy(&height, frame + 4, 4);
    memcpy(&v, frame + 8, 4);
    const float *vertices = (const float *)(frame + 12);
    const float *expression = vertices + 3 * v, *pose = expression + 100, *emotion = pose + 15;
    const float *k = emotion + 128, *w2c = k + 9;

    const char *validation = "VK_LAYER_KHRONOS_validation";
    int validate = getenv("TEXAVATARS_VALIDATION") && !strcmp(getenv("TEXAVATARS_VALIDATION"), "1");
    VkApplicationInfo app = {VK_STRUCTURE_TYPE_APPLICATION_INFO};
    app.apiVersion = VK_API_VERSION_1_2;
    VkInstanceCreateInfo ici = {VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
    ici.pApplicationInfo = &app;
    ici.enabledLayerCount = validate ? 1 : 0;
    ici.ppEnabledLayerNames = &validation;
    VkInstance instance;
    VK(vkCreateInstance(&ici, NULL, &instance));
    uint32_t count = 0;
    VK(vkEnumeratePhysicalDevices(instance, &count, NULL));
    VkPhysicalDevice devices[16];
    count = count > 16 ? 16 : count;
    VK(vkEnumeratePhysicalDevices(instance, &count, devices));
    if (count == 0) { fprintf(stderr, "no Vulkan device\n"); return 2; }
    VkPhysicalDevice pd = devices[0];
    const char *want = getenv("TEXAVATARS_DEVICE");
    for (uint32_t i = 0; want && i < count; ++i) {
        VkPhysicalDeviceProperties p;
        vkGetPhysicalDeviceProperties(devices[i], &p);
        if (strstr(p.deviceName, want)) { pd = devices[i]; break; }
    }
    uint32_t families = 0;
    vkGetPhysicalDeviceQueueFamilyProperties(pd, &families, NULL);
    const uint32_t family_count = families;
    VkQueueFamilyProperties fp[16];
    families = families > 16 ? 16 : families;
    vkGetPhysicalDeviceQueueFamilyProperties(pd, &families, fp);
    uint32_t family = UINT32_MAX;
    for (uint32_t i = 0; i < families && family == UINT32_MAX; ++i)
        if ((fp[i].queueFlags & VK_QUEUE_COMPUTE_BIT) && fp[i].timestampValidBits > 0) family = i;
    if (family == UINT32_MAX) { fprintf(stderr, "no compute queue with timestamps\n"); return 2; }
    float priority = 1.0f;
    VkDeviceQueueCreateInfo qci = {VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
    qci.queueFamilyIndex = family;
    qci.queueCount = 1;
    qci.pQueuePriorities = &priority;
    VkDeviceCreateInfo dci = {VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
    dci.queueCreateInfoCount = 1;
    dci.pQueueCreateInfos = &qci;
    VkDevice device;
    VK(vkCreateDevice(pd, &dci, NULL, &device));
    VkQueue queue;
    vkGetDeviceQueue(device, family, 0, &queue);

    TxavHostVulkan host = {(const void *)vkGetInstanceProcAddr, instance, pd, device, family, queue};
    TxavContext *ctx = NULL;
    TxavHostVulkan bad = host;
    bad.get_instance_proc_addr = NULL;
    refused("null get_instance_proc_addr", txav_context_create(&bad, &ctx));
    bad = host;
    bad.instance = NULL;
    refused("null instance", txav_context_create(&bad, &ctx));
    bad = host;
    bad.physical_device = NULL;
    refused("null physical_device", txav_context_create(&bad, &ctx));
    bad = host;
    bad.device = NULL;
    refused("null device", txav_context_create(&bad, &ctx));
    bad = host;
    bad.queue = NULL;
    refused("null queue", txav_context_create(&bad, &ctx));
    bad = host;
    bad.queue_family_index = family_count;
    refused("family", txav_context_create(&bad, &ctx));
    if (ctx != NULL) { fprintf(stderr, "a refused txav_context_create wrote its out\n"); return 5; }
    TXAV(txav_context_create(&host, &ctx));
    TxavAvatar *avatar, *missing = NULL;
    refused("load", txav_avatar_load(ctx, "/nonexistent/avatar.safetensors", &missing));
    TXAV(txav_avatar_load(ctx, argv[1], &avatar));
    if (txav_avatar_vertex_count(avatar) != v) { fprintf(stderr, "vertex count\n"); return 5; }
    TxavRenderer *renderer;
    refused("renderer", txav_renderer_create(avatar, 0, height, &renderer));
    TXAV(txav_renderer_create(avatar, width, height, &renderer));
    refused("record before pose", txav_renderer_record(renderer, (void *)1));
    refused("pose", txav_renderer_set_pose(renderer, vertices, v - 1, expression, 100, pose, 15, emotion, 128));
    TXAV(txav_renderer_set_pose(renderer, vertices, v, expression, 100, pose, 15, emotion, 128));
    float skewed[9];
    memcpy(skewed, k, sizeof skewed);
    skewed[1] = 0.5f;
    refused("camera", txav_renderer_set_camera(renderer, skewed, w2c));
    float projective[16];
    memcpy(projective, w2c, sizeof projective);
    projective[14] = 0.25f;
    refused("camera row", txav_renderer_set_camera(renderer, k, projective));
    TXAV(txav_renderer_set_camera(renderer, k, w2c));

    VkCommandPoolCreateInfo pci = {VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    pci.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
    pci.queueFamilyIndex = family;
    VkCommandPool pool;
    VK(vkCreateCommandPool(device, &pci, NULL, &pool));
    VkCommandBufferAllocateInfo cai = {VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    cai.commandPool = pool;
    cai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    cai.commandBufferCount = 1;
    VkCommandBuffer cmd;
    VK(vkAllocateCommandBuffers(device, &cai, &cmd));
    VkFenceCreateInfo fci = {VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    VkFence fence;
    VK(vkCreateFence(device, &fci, NULL, &fence));
    VkDeviceSize bytes = 4ull * 3 * width * height;
    VkBufferCreateInfo bci = {VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
    bci.size = bytes;
    bci.usage = VK_BUFFER_USAGE_TRANSFER_DST_BIT;
    VkBuffer readback;
    VK(vkCreateBuffer(device, &bci, NULL, &readback));
    VkMemoryRequirements req;
    vkGetBufferMemoryRequirements(device, readback, &req);
    VkMemoryAllocateInfo mai = {VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    mai.allocationSize = req.size;
    mai.memoryTypeIndex = memory_type(pd, req.memoryTypeBits,
                                      VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT);
    VkDeviceMemory memory;
    VK(vkAllocateMemory(device, &mai, NULL, &memory));
    VK(vkBindBufferMemory(device, readback, memory, 0));

    TxavStatus done = TXAV_INCOMPLETE;
    for (int attempt = 0; attempt < 2 && done == TXAV_INCOMPLETE; ++attempt) {
        VkCommandBufferBeginInfo cbi = {VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
        VK(vkBeginCommandBuffer(cmd, &cbi));
        TXAV(txav_renderer_record(renderer, cmd));
        refused("record twice", txav_renderer_record(renderer, cmd));
        VkMemoryBarrier to_copy = {VK_STRUCTURE_TYPE_MEMORY_BARRIER};
        to_copy.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
        to_copy.dstAccessMask = VK_ACCESS_TRANSFER_READ_BIT;
        vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                             VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 1, &to_copy, 0, NULL, 0, NULL);
        VkBufferCopy region = {0, 0, bytes};
        vkCmdCopyBuffer(cmd, (VkBuffer)txav_renderer_image_buffer(renderer), readback, 1, &region);
        VkMemoryBarrier to_host = {VK_STRUCTURE_TYPE_MEMORY_BARRIER};
        to_host.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
        to_host.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
        vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &to_host, 0, NULL,
                             0, NULL);
        VK(vkEndCommandBuffer(cmd));
        VkSubmitInfo si = {VK_STRUCTURE_TYPE_SUBMIT_INFO};
        si.commandBufferCount = 1;
        si.pCommandBuffers = &cmd;
        VK(vkQueueSubmit(queue, 1, &si, fence));
        VK(vkWaitForFences(device, 1, &fence, VK_TRUE, UINT64_MAX));
        VK(vkResetFences(device, 1, &fence));
        done = txav_renderer_completed(renderer);
    }
    if (done != TXAV_OK) { fprintf(stderr, "completed: %d %s\n", (int)done, txav_last_error()); return 3; }
    refused("completed twice", txav_renderer_completed(renderer));
    void *mapped;
    VK(vkMapMemory(device, memory, 0, bytes, 0, &mapped));
    FILE *out = fopen(argv[3], "wb");
    if (!out || fwrite(mapped, 1, bytes, out) != bytes) { perror(argv[3]); return 2; }
    fclose(out);
    vkUnmapMemory(device, memory);

    /* One more frame, finished on the GPU but never reported completed: destroying the renderer
     * releases its resources. */
    VkCommandBufferBeginInfo cbi = {VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
    VK(vkBeginCommandBuffer(cmd, &cbi));
    TXAV(txav_renderer_record(renderer, cmd));
    VK(vkEndCommandBuffer(cmd));
    VkSubmitInfo si = {VK_STRUCTURE_TYPE_SUBMIT_INFO};
    si.commandBufferCount = 1;
    si.pCommandBuffers = &cmd;
    VK(vkQueueSubmit(queue, 1, &si, fence));
    VK(vkWaitForFences(device, 1, &fence, VK_TRUE, UINT64_MAX));

    txav_renderer_destroy(renderer);
    txav_avatar_destroy(avatar);
    txav_context_destroy(ctx);
    vkDestroyBuffer(device, readback, NULL);
    vkFreeMemory(device, memory, NULL);
    vkDestroyFence(device, fence, NULL);
    vkDestroyCommandPool(device, pool, NULL);
    vkDestroyDevice(device, NULL);
    vkDestroyInstance(instance, NULL);
    free(frame);
    printf("rendered %ux%u\n", width, height);
    return 0;
}
