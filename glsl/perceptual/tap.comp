#version 450
// One feature tap of LPIPS or of the perceptual loss, per pixel p of [C][H*W] feature maps a
// (the image's, In) and b (the target's, Aux); count = H*W pixels. Writes the pixel's share of
// the loss to Partials[out_offset + p] (summed later by reduce.comp in a fixed order) and, with
// PERC_GRAD, d/da of grad_scale * loss to Grad[grad_offset + c*HW + p] (or adds it, with
// PERC_ACCUMULATE: the tap's layer also receives the gradient of the deeper layers).
// TAP_LPIPS: loss_p = scale * sum_c w_c (a_c/(|a|+eps) - b_c/(|b|+eps))^2, |a| the L2 norm over
//            channels, eps 1e-10 (LPIPS v0.1 `normalize_tensor`), scale = 1/HW (spatial mean).
//            With u = a/(|a|+eps), g_c = 2 w_c (u_c - v_c) * scale * grad_scale:
//            d a_k = g_k/(|a|+eps) - a_k (g.a) / (|a| (|a|+eps)^2)  (second term 0 at |a| = 0).
// TAP_L1:    loss_p = scale * sum_c |a_c - b_c|, scale = weight/(C*HW) (a weighted mean);
//            d a_c = sign(a_c - b_c) * scale * grad_scale (sign(0) = 0, as PyTorch's abs).
#define LOCAL_SIZE_X 256u
layout(local_size_x = LOCAL_SIZE_X) in;
#include "common.glsl"

layout(binding = 0) readonly buffer In { float a_values[]; };
layout(binding = 1) readonly buffer Aux { float b_values[]; };
#ifdef TAP_LPIPS
layout(binding = 2) readonly buffer Lin { float lin[]; };
layout(binding = 3) writeonly buffer Partials { float partials[]; };
layout(binding = 4) buffer Grad { float grad[]; };
#else
layout(binding = 2) writeonly buffer Partials { float partials[]; };
layout(binding = 3) buffer Grad { float grad[]; };
#endif

#include "perceptual_params.glsl"

void put_grad(uint at, float g) {
    if ((pc.flags & PERC_ACCUMULATE) != 0u) {
        grad[pc.grad_offset + at] += g;
    } else {
        grad[pc.grad_offset + at] = g;
    }
}

void main() {
    uint p = linear_invocation_id();
    if (p >= pc.count) {
        return;
    }
    uint hw = pc.count;
    bool want_grad = (pc.flags & PERC_GRAD) != 0u;
#ifdef TAP_LPIPS
    const float eps = 1e-10;
    float na2 = 0.0;
    float nb2 = 0.0;
    for (uint c = 0u; c < pc.channels; ++c) {
        float a = a_values[pc.in_offset + c * hw + p];
        float b = b_values[pc.aux_offset + c * hw + p];
        na2 += a * a;
        nb2 += b * b;
    }
    float na = sqrt(na2);
    float ia = 1.0 / (na + eps);
    float ib = 1.0 / (sqrt(nb2) + eps);
    float total = 0.0;
    float ga = 0.0;
    for (uint c = 0u; c < pc.channels; ++c) {
        float a = a_values[pc.in_offset + c * hw + p];
        float d = a * ia - b_values[pc.aux_offset + c * hw + p] * ib;
        float w = lin[pc.lin_offset + c];
        total += w * d * d;
        ga += w * d * a;
    }
    partials[pc.out_offset + p] = total * pc.scale;
    if (want_grad) {
        float k = 2.0 * pc.scale * pc.grad_scale;
        // (g.a) / (|a| (|a|+eps)^2) with g.a = k * ga.
        float radial = na > 0.0 ? k * ga * ia * ia / na : 0.0;
        for (uint c = 0u; c < pc.channels; ++c) {
            float a = a_values[pc.in_offset + c * hw + p];
            float d = a * ia - b_values[pc.aux_offset + c * hw + p] * ib;
            put_grad(c * hw + p, k * lin[pc.lin_offset + c] * d * ia - a * radial);
        }
    }
#else
    float total = 0.0;
    for (uint c = 0u; c < pc.channels; ++c) {
        float d = a_values[pc.in_offset + c * hw + p] - b_values[pc.aux_offset + c * hw + p];
        total += abs(d);
        if (want_grad) {
            put_grad(c * hw + p, sign(d) * pc.scale * pc.grad_scale);
        }
    }
    partials[pc.out_offset + p] = total * pc.scale;
#endif
}
