// Order-preserving maps from f32 to u32, for sorting float keys with an unsigned radix sort.
// Mirror of engine::kernels::radix_sort::{f32_to_ordered_u32, positive_f32_to_u32}.
//
// General case: flip every bit of negatives, set the sign bit of non-negatives. Then
// a < b (as floats) implies key(a) < key(b); -0.0 maps just below +0.0; -inf is 0x007FFFFF,
// +inf 0xFF800000; NaNs sort outside the infinities (negative NaNs first, positive last).
// Positive case (depths in front of the camera): the raw bits already order non-negative
// floats, +0.0 through +inf, so no work is needed.
#ifndef TEXAVATARS_FLOAT_KEY_GLSL
#define TEXAVATARS_FLOAT_KEY_GLSL

uint float_to_ordered_key(float value) {
    uint bits = floatBitsToUint(value);
    return (bits & 0x80000000u) != 0u ? ~bits : (bits | 0x80000000u);
}

uint positive_float_key(float value) {
    return floatBitsToUint(value);
}

#endif
