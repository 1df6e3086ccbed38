// Layouts shared by flame/transforms.comp and flame/skin.comp, mirrored by the constants of
// engine/src/kernels/flame.rs (which states the whole contract).
#ifndef TEXAVATARS_FLAME_COMMON_GLSL
#define TEXAVATARS_FLAME_COMMON_GLSL

#define FLAME_JOINTS 5u
// Scratch: per joint k, the rest-relative transform x -> R_k x + t_k as R_k row-major (9) then
// t_k (3); then the 36 pose features flatten(R_1..4 - I), row-major per joint.
#define FLAME_TRANSFORM_FLOATS 12u
#define FLAME_FEATURES_AT 60u
#define FLAME_FEATURES 36u
// Packed frame: expression (n_expr), then five axis-angle rotations in joint order (global,
// neck, jaw, left eye, right eye), then the translation.
#define FLAME_FRAME_TRANSLATION_AT 15u

#endif
