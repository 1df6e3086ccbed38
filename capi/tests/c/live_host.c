/* A live host of the TexAvatars C ABI: it owns its Vulkan device, queue, command buffer, images
 * and readback buffers; it reads an avatar's training camera through the getters, drives the
 * avatar by FLAME parameters at a placement, has the frames written into its own colour and
 * depth images, and renders behind its own depth given three ways (its depth image copied by
 * the library, values uploaded by the library, and its own copy into the host-depth buffer).
 *
 *   live_host AVATAR FLAME FOREIGN_FLAME INPUT OUTDIR
 *
 * INPUT (little endian): u32 camera index; u32 E, E f32 expression; f32 rotation[3], neck[3],
 * jaw[3], eyes[6], translation[3]; u32 M, M f32 emotion; f32 placement rotation[9],
 * translation[3], scale; f32 near, far (standard Z); W*H f32 depth values (W x H the training
 * size). OUTDIR gets the files named below (raw little-endian texels or floats). Prints the
 * getters' values and the messages of the calls refused on purpose
 * ("refused: <what> <status> <message>"). With TEXAVATARS_VALIDATION=1 the validation layer is
 * on (its messages go to stdout). */
#include <math.h>

#include "common.h"

static VkHost vk;
static const char *outdir;

/* Writes the first `bytes` of `b` to OUTDIR/name. */
static void save(const char *name, HostBuf *b, VkDeviceSize bytes) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", outdir, name);
    void *mapped;
    VK(vkMapMemory(vk.device, b->memory, 0, bytes, 0, &mapped));
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(mapped, 1, bytes, f) != bytes) { perror(path); exit(2); }
    fclose(f);
    vkUnmapMemory(vk.device, b->memory);
}

static void save_floats(const char *name, const float *values, size_t count) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", outdir, name);
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(values, 4, count, f) != count) { perror(path); exit(2); }
    fclose(f);
}

typedef struct {
    VkImage image;
    VkDeviceMemory memory;
} Img;

static Img make_image(VkFormat format, uint32_t w, uint32_t h) {
    Img m;
    VkImageCreateInfo ici = {VK_STRUCTURE_TYPE_IMAGE_CREATE_INFO};
    ici.imageType = VK_IMAGE_TYPE_2D;
    ici.format = format;
    ici.extent.width = w;
    ici.extent.height = h;
    ici.extent.depth = 1;
    ici.mipLevels = 1;
    ici.arrayLayers = 1;
    ici.samples = VK_SAMPLE_COUNT_1_BIT;
    ici.tiling = VK_IMAGE_TILING_OPTIMAL;
    ici.usage = VK_IMAGE_USAGE_TRANSFER_SRC_BIT | VK_IMAGE_USAGE_TRANSFER_DST_BIT;
    ici.sharingMode = VK_SHARING_MODE_EXCLUSIVE;
    ici.initialLayout = VK_IMAGE_LAYOUT_UNDEFINED;
    VK(vkCreateImage(vk.device, &ici, NULL, &m.image));
    VkMemoryRequirements req;
    vkGetImageMemoryRequirements(vk.device, m.image, &req);
    VkMemoryAllocateInfo mai = {VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO};
    mai.allocationSize = req.size;
    mai.memoryTypeIndex = memory_type(vk.pd, req.memoryTypeBits, 0);
    VK(vkAllocateMemory(vk.device, &mai, NULL, &m.memory));
    VK(vkBindImageMemory(vk.device, m.image, m.memory, 0));
    return m;
}

static void free_image(Img *m) {
    vkDestroyImage(vk.device, m->image, NULL);
    vkFreeMemory(vk.device, m->memory, NULL);
}

static void transition(VkImage image, VkImageAspectFlags aspect, VkImageLayout from, VkImageLayout to,
                       VkAccessFlags src_access, VkAccessFlags dst_access) {
    VkImageMemoryBarrier b = {VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER};
    b.srcAccessMask = src_access;
    b.dstAccessMask = dst_access;
    b.oldLayout = from;
    b.newLayout = to;
    b.srcQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
    b.dstQueueFamilyIndex = VK_QUEUE_FAMILY_IGNORED;
    b.image = image;
    b.subresourceRange.aspectMask = aspect;
    b.subresourceRange.levelCount = 1;
    b.subresourceRange.layerCount = 1;
    vkCmdPipelineBarrier(vk.cmd, VK_PIPELINE_STAGE_TRANSFER_BIT | VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT,
                         VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 0, NULL, 0, NULL, 1, &b);
}

static void memory_barrier(VkPipelineStageFlags src, VkPipelineStageFlags dst, VkAccessFlags src_access,
                           VkAccessFlags dst_access) {
    VkMemoryBarrier b = {VK_STRUCTURE_TYPE_MEMORY_BARRIER};
    b.srcAccessMask = src_access;
    b.dstAccessMask = dst_access;
    vkCmdPipelineBarrier(vk.cmd, src, dst, 0, 1, &b, 0, NULL, 0, NULL);
}

static VkBufferImageCopy region(VkImageAspectFlags aspect, uint32_t w, uint32_t h) {
    VkBufferImageCopy r;
    memset(&r, 0, sizeof r);
    r.imageSubresource.aspectMask = aspect;
    r.imageSubresource.layerCount = 1;
    r.imageExtent.width = w;
    r.imageExtent.height = h;
    r.imageExtent.depth = 1;
    return r;
}

/* One frame and what the host does around it. */
typedef struct {
    TxavRenderer *renderer;
    uint32_t w, h;
    VkImage color, depth;       /* targets set on the renderer (VK_NULL_HANDLE: none) */
    VkImageLayout color_layout; /* the layout the colour target was set with */
    VkImage own_depth;          /* a D32 image the host copies into the host-depth buffer itself */
    HostBuf image, rgba, depth_out, color_out, depth_image_out;
} Frame;

static void render(Frame *f) {
    const VkDeviceSize p = (VkDeviceSize)f->w * f->h;
    const VkImageAspectFlags colour = VK_IMAGE_ASPECT_COLOR_BIT;
    TxavStatus done = TXAV_INCOMPLETE;
    for (int attempt = 0; attempt < 2 && done == TXAV_INCOMPLETE; ++attempt) {
        host_begin(&vk);
        if (f->color)
            transition(f->color, colour, VK_IMAGE_LAYOUT_UNDEFINED, f->color_layout, 0, VK_ACCESS_TRANSFER_WRITE_BIT);
        if (f->depth)
            transition(f->depth, colour, VK_IMAGE_LAYOUT_UNDEFINED, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 0,
                       VK_ACCESS_TRANSFER_WRITE_BIT);
        if (f->own_depth) {
            /* No barrier of its own: the frame's commands open with a global one. */
            VkBufferImageCopy r = region(VK_IMAGE_ASPECT_DEPTH_BIT, f->w, f->h);
            vkCmdCopyImageToBuffer(vk.cmd, f->own_depth, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                                   (VkBuffer)txav_renderer_host_depth_buffer(f->renderer), 1, &r);
        }
        TXAV(txav_renderer_record(f->renderer, vk.cmd));
        memory_barrier(VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                       VK_PIPELINE_STAGE_TRANSFER_BIT, VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT,
                       VK_ACCESS_TRANSFER_READ_BIT);
        VkBufferCopy image = {0, 0, 12 * p}, rgba = {0, 0, 16 * p}, depth = {0, 0, 4 * p};
        vkCmdCopyBuffer(vk.cmd, (VkBuffer)txav_renderer_image_buffer(f->renderer), f->image.buffer, 1, &image);
        vkCmdCopyBuffer(vk.cmd, (VkBuffer)txav_renderer_rgba_buffer(f->renderer), f->rgba.buffer, 1, &rgba);
        vkCmdCopyBuffer(vk.cmd, (VkBuffer)txav_renderer_depth_buffer(f->renderer), f->depth_out.buffer, 1, &depth);
        VkBufferImageCopy r = region(colour, f->w, f->h);
        if (f->color) {
            transition(f->color, colour, f->color_layout, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                       VK_ACCESS_TRANSFER_WRITE_BIT, VK_ACCESS_TRANSFER_READ_BIT);
            vkCmdCopyImageToBuffer(vk.cmd, f->color, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, f->color_out.buffer, 1, &r);
        }
        if (f->depth) {
            transition(f->depth, colour, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL,
                       VK_ACCESS_TRANSFER_WRITE_BIT, VK_ACCESS_TRANSFER_READ_BIT);
            vkCmdCopyImageToBuffer(vk.cmd, f->depth, VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, f->depth_image_out.buffer, 1,
                                   &r);
        }
        memory_barrier(VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_HOST_BIT, VK_ACCESS_TRANSFER_WRITE_BIT,
                       VK_ACCESS_HOST_READ_BIT);
        host_submit_and_wait(&vk);
        done = txav_renderer_completed(f->renderer);
    }
    if (done != TXAV_OK) { fprintf(stderr, "completed: %d %s\n", (int)done, txav_last_error()); exit(3); }
}

static const uint8_t *at;
static uint32_t u32(void) {
    uint32_t v;
    memcpy(&v, at, 4);
    at += 4;
    return v;
}
static const float *floats(size_t n) {
    const float *p = (const float *)at;
    at += 4 * n;
    return p;
}

static uint32_t bits(float x) {
    uint32_t b;
    memcpy(&b, &x, 4);
    return b;
}

int main(int argc, char **argv) {
    if (argc != 6) { fprintf(stderr, "usage: live_host AVATAR FLAME FOREIGN_FLAME INPUT OUTDIR\n"); return 1; }
    outdir = argv[5];
    FILE *in = fopen(argv[4], "rb");
    if (!in) { perror(argv[4]); return 2; }
    fseek(in, 0, SEEK_END);
    size_t input_size = (size_t)ftell(in);
    fseek(in, 0, SEEK_SET);
    uint8_t *input = malloc(input_size);
    if (fread(input, 1, input_size, in) != input_size) { perror(argv[4]); return 2; }
    fclose(in);
    at = input;
    const uint32_t camera_index = u32();
    const uint32_t n_expr = u32();
    const float *expr = floats(n_expr), *rotation = floats(3), *neck = floats(3), *jaw = floats(3);
    const float *eyes = floats(6), *translation = floats(3);
    const uint32_t n_emotion = u32();
    const float *emotion = floats(n_emotion);
    const float *place_r = floats(9), *place_t = floats(3), *place_s = floats(1);
    const float *planes = floats(2), *depth_values = (const float *)at;

    vk = host_open();

    TxavHostVulkan host = host_vulkan(&vk);
    TxavContext *ctx;
    TXAV(txav_context_create(&host, &ctx));
    TxavAvatar *avatar;
    TXAV(txav_avatar_load(ctx, argv[1], &avatar));

    /* What the host reads of the avatar. */
    uint32_t w, h, e_len, p_len, m_len;
    TXAV(txav_avatar_training_size(avatar, &w, &h));
    TXAV(txav_avatar_code_sizes(avatar, &e_len, &p_len, &m_len));
    float background[3];
    TXAV(txav_avatar_background(avatar, background));
    printf("cameras %u\n", txav_avatar_camera_count(avatar));
    printf("camera %u id %s\n", camera_index, txav_avatar_camera_id(avatar, camera_index));
    printf("camera 99 id %s\n", txav_avatar_camera_id(avatar, 99) ? "?" : "(null)");
    printf("training %ux%u\n", w, h);
    printf("downscale %u\n", txav_avatar_downscale(avatar));
    printf("vertices %u gaussians %u\n", txav_avatar_vertex_count(avatar), txav_avatar_gaussian_count(avatar));
    printf("codes %u %u %u\n", e_len, p_len, m_len);
    printf("flame identity %d\n", (int)txav_avatar_has_flame_identity(avatar));
    printf("background %08x %08x %08x\n", bits(background[0]), bits(background[1]), bits(background[2]));
    float camera[25], other[25];
    TXAV(txav_avatar_camera(avatar, camera_index, w, h, camera, camera + 9));
    TXAV(txav_avatar_camera(avatar, camera_index, 100, 72, other, other + 9));
    save_floats("camera.bin", camera, 25);
    save_floats("camera_other.bin", other, 25);
    refused("camera index", txav_avatar_camera(avatar, 99, w, h, other, other + 9));
    refused("camera size", txav_avatar_camera(avatar, camera_index, 0, h, other, other + 9));

    TxavRenderer *renderer;
    TXAV(txav_renderer_create(avatar, w, h, &renderer));
    TXAV(txav_renderer_set_camera(renderer, camera, camera + 9));

    /* FLAME driving, with the refusals first: each leaves the renderer as it was. */
    refused("flame before load", txav_renderer_set_flame(renderer, expr, n_expr, rotation, neck, jaw, eyes,
                                                         translation, emotion, n_emotion));
    refused("missing flame", txav_context_load_flame(ctx, "/nonexistent/flame.safetensors"));
    TXAV(txav_context_load_flame(ctx, argv[3]));
    refused("foreign flame", txav_renderer_set_flame(renderer, expr, n_expr, rotation, neck, jaw, eyes, translation,
                                                     emotion, n_emotion));
    TXAV(txav_context_load_flame(ctx, argv[2]));
    TXAV(txav_renderer_set_flame(renderer, expr, n_expr, rotation, neck, jaw, eyes, translation, emotion,
                                 n_emotion));
    float bad_jaw[3] = {jaw[0], NAN, jaw[2]};
    refused("flame nan", txav_renderer_set_flame(renderer, expr, n_expr, rotation, neck, bad_jaw, eyes,
                                                 translation, emotion, n_emotion));
    float many[1000] = {0};
    refused("flame expr", txav_renderer_set_flame(renderer, many, 1000, rotation, neck, jaw, eyes, translation,
                                                  emotion, n_emotion));
    refused("flame emotion", txav_renderer_set_flame(renderer, expr, n_expr, rotation, neck, jaw, eyes,
                                                     translation, many, 129));

    /* Placement. */
    float bad_t[3] = {NAN, 0, 0}, doubled[9] = {2, 0, 0, 0, 2, 0, 0, 0, 2};
    refused("placement nan", txav_renderer_set_placement(renderer, place_r, bad_t, *place_s));
    refused("placement scale", txav_renderer_set_placement(renderer, place_r, place_t, 0.0f));
    refused("placement matrix", txav_renderer_set_placement(renderer, doubled, place_t, *place_s));
    TXAV(txav_renderer_set_placement(renderer, place_r, place_t, *place_s));

    /* Frame A: into a half-float colour image and a float depth image. */
    const VkDeviceSize p = (VkDeviceSize)w * h;
    Img color16 = make_image(VK_FORMAT_R16G16B16A16_SFLOAT, w, h), color8 = make_image(VK_FORMAT_R8G8B8A8_UNORM, w, h);
    Img depth32 = make_image(VK_FORMAT_R32_SFLOAT, w, h), host_d32 = make_image(VK_FORMAT_D32_SFLOAT, w, h);
    const int32_t dst = VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, src = VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL;
    uint64_t c16 = (uint64_t)color16.image, c8 = (uint64_t)color8.image, d32 = (uint64_t)depth32.image;
    uint64_t hd = (uint64_t)host_d32.image;
    refused("color size", txav_renderer_set_color_target(renderer, c16, VK_FORMAT_R16G16B16A16_SFLOAT, dst, w + 1, h));
    refused("color format", txav_renderer_set_color_target(renderer, d32, VK_FORMAT_R32_SFLOAT, dst, w, h));
    refused("color layout", txav_renderer_set_color_target(renderer, c16, VK_FORMAT_R16G16B16A16_SFLOAT, src, w, h));
    refused("depth target d32", txav_renderer_set_depth_target(renderer, hd, VK_FORMAT_D32_SFLOAT, dst, w, h));
    TXAV(txav_renderer_set_color_target(renderer, c16, VK_FORMAT_R16G16B16A16_SFLOAT, dst, w, h));
    TXAV(txav_renderer_set_depth_target(renderer, d32, VK_FORMAT_R32_SFLOAT, dst, w, h));
    Frame f;
    memset(&f, 0, sizeof f);
    f.renderer = renderer;
    f.w = w;
    f.h = h;
    f.image = host_buffer(&vk, 12 * p);
    f.rgba = host_buffer(&vk, 16 * p);
    f.depth_out = host_buffer(&vk, 4 * p);
    f.color_out = host_buffer(&vk, 8 * p);
    f.depth_image_out = host_buffer(&vk, 4 * p);
    f.color = color16.image;
    f.color_layout = VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL;
    f.depth = depth32.image;
    render(&f);
    save("a_image.bin", &f.image, 12 * p);
    save("a_rgba.bin", &f.rgba, 16 * p);
    save("a_depth.bin", &f.depth_out, 4 * p);
    save("a_color.bin", &f.color_out, 8 * p);
    save("a_depth_image.bin", &f.depth_image_out, 4 * p);

    /* Frame B: the same into an 8-bit colour image, no depth target. */
    TXAV(txav_renderer_set_color_target(renderer, c8, VK_FORMAT_R8G8B8A8_UNORM, VK_IMAGE_LAYOUT_GENERAL, w, h));
    TXAV(txav_renderer_set_depth_target(renderer, 0, 0, 0, 0, 0));
    f.color = color8.image;
    f.color_layout = VK_IMAGE_LAYOUT_GENERAL;
    f.depth = VK_NULL_HANDLE;
    render(&f);
    save("b_rgba.bin", &f.rgba, 16 * p);
    save("b_color.bin", &f.color_out, 4 * p);
    TXAV(txav_renderer_set_color_target(renderer, 0, 0, 0, 0, 0));
    f.color = VK_NULL_HANDLE;

    /* The host's depth as a D32 image, filled from the values. */
    HostBuf staging = host_buffer(&vk, 4 * p);
    void *mapped;
    VK(vkMapMemory(vk.device, staging.memory, 0, 4 * p, 0, &mapped));
    memcpy(mapped, depth_values, 4 * p);
    vkUnmapMemory(vk.device, staging.memory);
    host_begin(&vk);
    transition(host_d32.image, VK_IMAGE_ASPECT_DEPTH_BIT, VK_IMAGE_LAYOUT_UNDEFINED,
               VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 0, VK_ACCESS_TRANSFER_WRITE_BIT);
    VkBufferImageCopy fill = region(VK_IMAGE_ASPECT_DEPTH_BIT, w, h);
    vkCmdCopyBufferToImage(vk.cmd, staging.buffer, host_d32.image, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, 1, &fill);
    transition(host_d32.image, VK_IMAGE_ASPECT_DEPTH_BIT, VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL,
               VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, VK_ACCESS_TRANSFER_WRITE_BIT, VK_ACCESS_TRANSFER_READ_BIT);
    host_submit_and_wait(&vk);

    refused("convention", txav_renderer_set_depth_convention(renderer, 7, planes[0], planes[1]));
    refused("convention far", txav_renderer_set_depth_convention(renderer, TXAV_DEPTH_STANDARD, 1.0f, 0.5f));
    refused("depth values", txav_renderer_set_depth_values(renderer, depth_values, 7));
    refused("host depth size", txav_renderer_set_depth_image(renderer, hd, VK_FORMAT_D32_SFLOAT, src, w, h + 1));
    refused("host depth format", txav_renderer_set_depth_image(renderer, c8, VK_FORMAT_R8G8B8A8_UNORM, src, w, h));
    refused("host depth layout", txav_renderer_set_depth_image(renderer, hd, VK_FORMAT_D32_SFLOAT, dst, w, h));
    TXAV(txav_renderer_set_depth_convention(renderer, TXAV_DEPTH_STANDARD, planes[0], planes[1]));

    /* Frame C: the library copies the host's depth image. */
    TXAV(txav_renderer_set_depth_image(renderer, hd, VK_FORMAT_D32_SFLOAT, src, w, h));
    render(&f);
    save("c_image.bin", &f.image, 12 * p);
    save("c_rgba.bin", &f.rgba, 16 * p);

    /* Frame D: the library uploads the values. */
    TXAV(txav_renderer_set_depth_image(renderer, 0, 0, 0, 0, 0));
    TXAV(txav_renderer_set_depth_values(renderer, depth_values, (uint32_t)p));
    render(&f);
    save("d_image.bin", &f.image, 12 * p);
    save("d_rgba.bin", &f.rgba, 16 * p);

    /* Frame E0: everything at the far plane hides nothing; E: the host copies its depth image into
     * the host-depth buffer itself. */
    float *far_plane = malloc(4 * p);
    for (VkDeviceSize i = 0; i < p; ++i) far_plane[i] = 1.0f;
    TXAV(txav_renderer_set_depth_values(renderer, far_plane, (uint32_t)p));
    render(&f);
    save("e0_rgba.bin", &f.rgba, 16 * p);
    f.own_depth = host_d32.image;
    render(&f);
    save("e_image.bin", &f.image, 12 * p);
    save("e_rgba.bin", &f.rgba, 16 * p);

    txav_renderer_destroy(renderer);
    txav_avatar_destroy(avatar);
    txav_context_destroy(ctx);
    HostBuf *buffers[] = {&f.image, &f.rgba, &f.depth_out, &f.color_out, &f.depth_image_out, &staging};
    for (size_t i = 0; i < sizeof buffers / sizeof *buffers; ++i) free_buffer(&vk, buffers[i]);
    Img *images[] = {&color16, &color8, &depth32, &host_d32};
    for (size_t i = 0; i < sizeof images / sizeof *images; ++i) free_image(images[i]);
    host_close(&vk);
    free(far_plane);
    free(input);
    printf("done %ux%u\n", w, h);
    return 0;
}
