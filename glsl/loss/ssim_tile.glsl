// Shared by the photometric-loss tile kernels: the 11-tap Gaussian window (sigma 1.5,
// normalized to sum 1; the 2-D window is its outer product, so blurs are separable) and the
// tile geometry. One workgroup of 256 invocations owns a 16x16 tile of one channel plane and
// stages a 26x26 input span (5-pixel halo, zeros outside the image) in shared memory.
#ifndef TEXAVATARS_SSIM_TILE_GLSL
#define TEXAVATARS_SSIM_TILE_GLSL

#define TILE 16u
#define HALO 5u
#define SPAN 26u
#define SPAN_AREA 676u
// Rows of the span by columns of the tile: what the horizontal pass produces.
#define ROWS_AREA 416u
#define TAPS 11u

// exp(-(k - 5)^2 / 4.5) / sum, computed in float64 and rounded to float32.
const float WINDOW[TAPS] = float[TAPS](
    1.028380084e-03, 7.598758135e-03, 3.600077213e-02, 1.093606895e-01, 2.130055377e-01, 2.660117249e-01,
    2.130055377e-01, 1.093606895e-01, 3.600077213e-02, 7.598758135e-03, 1.028380084e-03);

// Tile of this workgroup: (tile column, tile row, channel). 1-D dispatches past 65,535
// workgroups arrive tiled in 2-D; the caller bounds work by the tile count.
uvec3 tile_of(uint group, uint tiles_x, uint tiles_y) {
    uint per_plane = tiles_x * tiles_y;
    uint c = group / per_plane;
    uint rest = group - c * per_plane;
    return uvec3(rest % tiles_x, rest / tiles_x, c);
}

#endif
