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
#include "common.h"

/* A context on main's `host` with one field replaced must be refused. */
#define REFUSED_HOST(what, field, value)                         \
    do {                                                         \
        TxavHostVulkan bad = host;                               \
        bad.field = value;                                       \
        refused(what, txav_context_create(&bad, &ctx));          \
    } while (0)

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

    VkHost vk = host_open();

    TxavHostVulkan host = host_vulkan(&vk);
    TxavContext *ctx = NULL;
    REFUSED_HOST("null get_instance_proc_addr", get_instance_proc_addr, NULL);
    REFUSED_HOST("null instance", instance, NULL);
    REFUSED_HOST("null physical_device", physical_device, NULL);
    REFUSED_HOST("null device", device, NULL);
    REFUSED_HOST("null queue", queue, NULL);
    REFUSED_HOST("family", queue_family_index, vk.family_count);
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

    VkCommandBuffer cmd = vk.cmd;
    VkDeviceSize bytes = 4ull * 3 * width * height;
    HostBuf readback = host_buffer(&vk, bytes);

    TxavStatus done = TXAV_INCOMPLETE;
    for (int attempt = 0; attempt < 2 && done == TXAV_INCOMPLETE; ++attempt) {
        host_begin(&vk);
        TXAV(txav_renderer_record(renderer, cmd));
        refused("record twice", txav_renderer_record(renderer, cmd));
        VkMemoryBarrier to_copy = {VK_STRUCTURE_TYPE_MEMORY_BARRIER};
        to_copy.srcAccessMask = VK_ACCESS_SHADER_WRITE_BIT | VK_ACCESS_TRANSFER_WRITE_BIT;
        to_copy.dstAccessMask = VK_ACCESS_TRANSFER_READ_BIT;
        vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT | VK_PIPELINE_STAGE_TRANSFER_BIT,
                             VK_PIPELINE_STAGE_TRANSFER_BIT, 0, 1, &to_copy, 0, NULL, 0, NULL);
        VkBufferCopy region = {0, 0, bytes};
        vkCmdCopyBuffer(cmd, (VkBuffer)txav_renderer_image_buffer(renderer), readback.buffer, 1, &region);
        VkMemoryBarrier to_host = {VK_STRUCTURE_TYPE_MEMORY_BARRIER};
        to_host.srcAccessMask = VK_ACCESS_TRANSFER_WRITE_BIT;
        to_host.dstAccessMask = VK_ACCESS_HOST_READ_BIT;
        vkCmdPipelineBarrier(cmd, VK_PIPELINE_STAGE_TRANSFER_BIT, VK_PIPELINE_STAGE_HOST_BIT, 0, 1, &to_host, 0, NULL,
                             0, NULL);
        host_submit_and_wait(&vk);
        done = txav_renderer_completed(renderer);
    }
    if (done != TXAV_OK) { fprintf(stderr, "completed: %d %s\n", (int)done, txav_last_error()); return 3; }
    refused("completed twice", txav_renderer_completed(renderer));
    void *mapped;
    VK(vkMapMemory(vk.device, readback.memory, 0, bytes, 0, &mapped));
    FILE *out = fopen(argv[3], "wb");
    if (!out || fwrite(mapped, 1, bytes, out) != bytes) { perror(argv[3]); return 2; }
    fclose(out);
    vkUnmapMemory(vk.device, readback.memory);

    /* One more frame, finished on the GPU but never reported completed: destroying the renderer
     * releases its resources. */
    host_begin(&vk);
    TXAV(txav_renderer_record(renderer, cmd));
    host_submit_and_wait(&vk);

    txav_renderer_destroy(renderer);
    txav_avatar_destroy(avatar);
    txav_context_destroy(ctx);
    free_buffer(&vk, &readback);
    host_close(&vk);
    free(frame);
    printf("rendered %ux%u\n", width, height);
    return 0;
}
