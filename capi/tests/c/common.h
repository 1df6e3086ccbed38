/* What the C test hosts share: their error macros and the Vulkan a host of the library owns
 * (instance, device, one compute queue with timestamps, a command buffer and a fence), made the
 * same way for each so that a host differs only in what it asks of the library.
 *
 * Each host is one program (one .c file), so the definitions live here as static inline. */
#ifndef TEXAVATARS_TEST_COMMON_H
#define TEXAVATARS_TEST_COMMON_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <vulkan/vulkan.h>

#include "texavatars.h"

#define VK(call)                                                                      \
    do {                                                                              \
        VkResult r_ = (call);                                                         \
        if (r_ != VK_SUCCESS) {                                                       \
            fprintf(stderr, "%s failed: %d\n", #call, (int)r_);                       \
            exit(2);                                                                  \
        }                                                                             \
    } while (0)
#define TXAV(call)                                                                    \
    do {                                                                              \
        TxavStatus s_ = (call);                                                       \
        if (s_ != TXAV_OK) {                                                          \
            fprintf(stderr, "%s failed: %d %s\n", #call, (int)s_, txav_last_error()); \
            exit(3);                                                                  \
        }                                                                             \
    } while (0)

/* The Vulkan objects a test host owns and hands the library. */
typedef struct {
    VkInstance instance;
    VkPhysicalDevice pd;
    uint32_t family;       /* the compute queue's family */
    uint32_t family_count; /* the device's queue families (one past the last valid index) */
    VkDevice device;
    VkQueue queue;
    VkCommandPool pool;
    VkCommandBuffer cmd;
    VkFence fence;
} VkHost;

/* Prints a call's refusal; a call that had to be refused and was not ends the program. */
static inline void refused(const char *what, TxavStatus s) {
    printf("refused: %s %d %s\n", what, (int)s, txav_last_error());
    if (s == TXAV_OK) exit(4);
}

/* The whole of the file at `path` (malloc'd), its length in `size`. */
static inline void *read_file(const char *path, size_t *size) {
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

static inline uint32_t memory_type(VkPhysicalDevice pd, uint32_t bits, VkMemoryPropertyFlags flags) {
    VkPhysicalDeviceMemoryProperties props;
    vkGetPhysicalDeviceMemoryProperties(pd, &props);
    for (uint32_t i = 0; i < props.memoryTypeCount; ++i)
        if ((bits & (1u << i)) && (props.memoryTypes[i].propertyFlags & flags) == flags) return i;
    fprintf(stderr, "no memory type\n");
    exit(2);
}

/* A host-visible, coherent buffer of `bytes` a frame's outputs are copied into (or staged from). */
typedef struct {
    VkBuffer buffer;
    VkDeviceMemory memory;
    VkDeviceSize bytes;
} HostBuf;

static inline HostBuf host_buffer(const VkHost *h, VkDeviceSize bytes) {
    HostBuf b = {VK_NULL_HANDLE, VK_NULL_HANDLE, bytes};
    VkBufferCreateInfo bci = {VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO};
    bci.size = bytes;
    bci.usage = VK_BUFFER_USAGE_TRANSFER_DST_BIT | VK_BUFFER_USAGE_TRANSFER_SRC_BIT;
    VK(vkCreateBuffer(h->device, &bci, NULL, &b.buffer));
    VkMemoryRequirements req;
    vkGetBufferMemoryRequirements(h->device, b.buffer, &req);
    VkMemoryAllocateInfo mai = {VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    mai.allocationSize = req.size;
    const VkMemoryPropertyFlags visible = VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | VK_MEMORY_PROPERTY_HOST_COHERENT_BIT;
    mai.memoryTypeIndex = memory_type(h->pd, req.memoryTypeBits, visible);
    VK(vkAllocateMemory(h->device, &mai, NULL, &b.memory));
    VK(vkBindBufferMemory(h->device, b.buffer, b.memory, 0));
    return b;
}

static inline void free_buffer(const VkHost *h, HostBuf *b) {
    vkDestroyBuffer(h->device, b->buffer, NULL);
    vkFreeMemory(h->device, b->memory, NULL);
}

/* The instance (with the validation layer when TEXAVATARS_VALIDATION=1, its messages on stdout),
 * the device whose name contains TEXAVATARS_DEVICE (else the first), its first compute queue
 * with timestamps, a resettable command buffer and a fence. */
static inline VkHost host_open(void) {
    VkHost h;
    memset(&h, 0, sizeof h);
    const char *validation = "VK_LAYER_KHRONOS_validation";
    int validate = getenv("TEXAVATARS_VALIDATION") && !strcmp(getenv("TEXAVATARS_VALIDATION"), "1");
    VkApplicationInfo app = {VK_STRUCTURE_TYPE_APPLICATION_INFO};
    app.apiVersion = VK_API_VERSION_1_2;
    VkInstanceCreateInfo ici = {VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO};
    ici.pApplicationInfo = &app;
    ici.enabledLayerCount = validate ? 1 : 0;
    ici.ppEnabledLayerNames = &validation;
    VK(vkCreateInstance(&ici, NULL, &h.instance));
    uint32_t count = 16;
    VkPhysicalDevice devices[16];
    VkResult listed = vkEnumeratePhysicalDevices(h.instance, &count, devices);
    if ((listed != VK_SUCCESS && listed != VK_INCOMPLETE) || count == 0) {
        fprintf(stderr, "no Vulkan device\n");
        exit(2);
    }
    h.pd = devices[0];
    const char *want = getenv("TEXAVATARS_DEVICE");
    for (uint32_t i = 0; want && i < count; ++i) {
        VkPhysicalDeviceProperties p;
        vkGetPhysicalDeviceProperties(devices[i], &p);
        if (strstr(p.deviceName, want)) { h.pd = devices[i]; break; }
    }
    vkGetPhysicalDeviceQueueFamilyProperties(h.pd, &h.family_count, NULL);
    uint32_t families = h.family_count > 16 ? 16 : h.family_count;
    VkQueueFamilyProperties fp[16];
    vkGetPhysicalDeviceQueueFamilyProperties(h.pd, &families, fp);
    h.family = UINT32_MAX;
    for (uint32_t i = 0; i < families && h.family == UINT32_MAX; ++i)
        if ((fp[i].queueFlags & VK_QUEUE_COMPUTE_BIT) && fp[i].timestampValidBits > 0) h.family = i;
    if (h.family == UINT32_MAX) { fprintf(stderr, "no compute queue with timestamps\n"); exit(2); }
    float priority = 1.0f;
    VkDeviceQueueCreateInfo qci = {VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO};
    qci.queueFamilyIndex = h.family;
    qci.queueCount = 1;
    qci.pQueuePriorities = &priority;
    VkDeviceCreateInfo dci = {VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO};
    dci.queueCreateInfoCount = 1;
    dci.pQueueCreateInfos = &qci;
    VK(vkCreateDevice(h.pd, &dci, NULL, &h.device));
    vkGetDeviceQueue(h.device, h.family, 0, &h.queue);
    VkCommandPoolCreateInfo pci = {VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO};
    pci.flags = VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT;
    pci.queueFamilyIndex = h.family;
    VK(vkCreateCommandPool(h.device, &pci, NULL, &h.pool));
    VkCommandBufferAllocateInfo cai = {VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO};
    cai.commandPool = h.pool;
    cai.level = VK_COMMAND_BUFFER_LEVEL_PRIMARY;
    cai.commandBufferCount = 1;
    VK(vkAllocateCommandBuffers(h.device, &cai, &h.cmd));
    VkFenceCreateInfo fci = {VK_STRUCTURE_TYPE_FENCE_CREATE_INFO};
    VK(vkCreateFence(h.device, &fci, NULL, &h.fence));
    return h;
}

/* What the library is handed of the host. */
static inline TxavHostVulkan host_vulkan(const VkHost *h) {
    TxavHostVulkan v = {(const void *)vkGetInstanceProcAddr, h->instance, h->pd, h->device, h->family, h->queue};
    return v;
}

static inline void host_begin(const VkHost *h) {
    VkCommandBufferBeginInfo cbi = {VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO};
    VK(vkBeginCommandBuffer(h->cmd, &cbi));
}

/* Ends the command buffer, submits it and waits for its fence (reset for the next submit). */
static inline void host_submit_and_wait(const VkHost *h) {
    VK(vkEndCommandBuffer(h->cmd));
    VkSubmitInfo si = {VK_STRUCTURE_TYPE_SUBMIT_INFO};
    si.commandBufferCount = 1;
    si.pCommandBuffers = &h->cmd;
    VK(vkQueueSubmit(h->queue, 1, &si, h->fence));
    VK(vkWaitForFences(h->device, 1, &h->fence, VK_TRUE, UINT64_MAX));
    VK(vkResetFences(h->device, 1, &h->fence));
}

/* Destroys what host_open made (the host's own buffers and images first). */
static inline void host_close(VkHost *h) {
    vkDestroyFence(h->device, h->fence, NULL);
    vkDestroyCommandPool(h->device, h->pool, NULL);
    vkDestroyDevice(h->device, NULL);
    vkDestroyInstance(h->instance, NULL);
}

#endif
