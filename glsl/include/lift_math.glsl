// Rotation from a normalized quaternion (w, x, y, z), gsplat's convention, and the symmetric
// 3x3 helpers the lift and its adjoint share. Matrices are GLSL column-major: m[c][r].
#ifndef TEXAVATARS_LIFT_MATH_GLSL
#define TEXAVATARS_LIFT_MATH_GLSL

mat3 rotation_from_unit_quat(vec4 q) {
    float w = q.x, x = q.y, y = q.z, z = q.w;
    // Rows as written in gsplat, transposed into GLSL's column constructor.
    return transpose(mat3(
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)));
}

#endif
