//! Seeded initialization of a layer's `[v | g | b]` (DESIGN §7, following the released
//! RGCA-style `glorot`): `v ~ U(−√3·σ, √3·σ)` with `σ = gain·√(2/((Cin + Cout)·taps))`,
//! `gain = √(2/(1 + 0.2²))` (LeakyReLU 0.2), `taps = k²` for conv/linear and `k²/4 = 4` for
//! the stride-2 transposed conv; transposed-conv kernels then copy phase (0, 0) to the other
//! three stride phases (`v[.., 2a + b, 2c + d] = v[.., 2a, 2c]`); `g[o] = ‖v‖_F` for every `o`
//! so that `w = v` initially; biases 0. Draws come from [`SplitMix64`] in element order, so a
//! seed gives the same model everywhere.

use crate::rng::SplitMix64;

use super::{LayerShape, LEAKY_SLOPE};

/// Initial parameters of one layer (float32, the layout of [`LayerShape::param_len`]).
pub fn init_layer(shape: &LayerShape, rng: &mut SplitMix64) -> Vec<f32> {
    let kk = shape.ksize() * shape.ksize();
    let taps = if shape.transposed() { kk / 4 } else { kk };
    let alpha = f64::from(LEAKY_SLOPE);
    let gain = (2.0 / (1.0 + alpha * alpha)).sqrt();
    let std = gain * (2.0 / ((shape.in_channels + shape.out_channels) * taps) as f64).sqrt();
    let bound = (std * 3f64.sqrt()) as f32;
    let mut params = vec![0.0f32; shape.param_len()];
    let v = &mut params[..shape.weight_len()];
    for value in v.iter_mut() {
        *value = rng.range(-bound, bound);
    }
    if shape.transposed() {
        for block in v.chunks_exact_mut(16) {
            for ky in 0..4 {
                for kx in 0..4 {
                    block[ky * 4 + kx] = block[(ky & !1) * 4 + (kx & !1)];
                }
            }
        }
    }
    let norm = v.iter().map(|&a| f64::from(a) * f64::from(a)).sum::<f64>().sqrt() as f32;
    params[shape.gain_offset()..shape.bias_offset()].fill(norm);
    params
}
