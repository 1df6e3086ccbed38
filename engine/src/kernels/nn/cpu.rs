//! Float64 CPU references of the layers in [`super`]: forward and adjoint, written as plain
//! loops over `(output pixel, input pixel, tap)` triples so that the adjoint is the exact
//! transpose of the forward loop. Parameters are one `[v | g | b]` slice in the layout of
//! [`LayerShape`]; activations planar `[C][H][W]`.

use super::{Activation, LayerShape};

/// Gradients of one layer for the loss `Σ d_y·y`.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerGrads {
    /// Input gradient, layout of `x`.
    pub d_x: Vec<f64>,
    /// Parameter gradient `[d_v | d_g | d_b]`, layout of the parameters.
    pub d_params: Vec<f64>,
}

/// Calls `f(out_pixel, in_pixel, tap)` for every pair the layer's map connects (pixels as
/// `y·W + x` of their own grids).
fn for_each_tap(shape: &LayerShape, mut f: impl FnMut(usize, usize, usize)) {
    let (k, s, pad) = (shape.ksize() as i64, shape.stride() as i64, shape.pad() as i64);
    let (h, w) = (shape.height as i64, shape.width as i64);
    let (oh, ow) = (shape.out_height() as i64, shape.out_width() as i64);
    for ky in 0..k {
        for kx in 0..k {
            let tap = (ky * k + kx) as usize;
            if shape.transposed() {
                // Scatter form of conv_transpose2d: input (iy, ix) feeds output iy·s − pad + ky.
                for iy in 0..h {
                    for ix in 0..w {
                        let (oy, ox) = (iy * s - pad + ky, ix * s - pad + kx);
                        if oy >= 0 && oy < oh && ox >= 0 && ox < ow {
                            f((oy * ow + ox) as usize, (iy * w + ix) as usize, tap);
                        }
                    }
                }
            } else {
                for oy in 0..oh {
                    for ox in 0..ow {
                        let (iy, ix) = (oy * s - pad + ky, ox * s - pad + kx);
                        if iy >= 0 && iy < h && ix >= 0 && ix < w {
                            f((oy * ow + ox) as usize, (iy * w + ix) as usize, tap);
                        }
                    }
                }
            }
        }
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|a| a * a).sum::<f64>().sqrt()
}

/// The pre-activation `g[o]·(v/‖v‖)⊛x + b`.
pub fn preactivation_cpu(shape: &LayerShape, x: &[f64], params: &[f64]) -> Vec<f64> {
    assert_eq!(x.len(), shape.input_len(), "x length for {shape:?}");
    assert_eq!(params.len(), shape.param_len(), "params length for {shape:?}");
    let (v, rest) = params.split_at(shape.weight_len());
    let (g, bias) = rest.split_at(shape.out_channels);
    let n = norm(v);
    let (ipix, opix) = (shape.height * shape.width, shape.out_height() * shape.out_width());
    let mut pre = vec![0.0; shape.output_len()];
    for_each_tap(shape, |q, p, tap| {
        for o in 0..shape.out_channels {
            let mut acc = 0.0;
            for i in 0..shape.in_channels {
                acc += v[shape.weight_index(o, i, tap)] * x[i * ipix + p];
            }
            pre[o * opix + q] += g[o] / n * acc;
        }
    });
    for o in 0..shape.out_channels {
        for q in 0..opix {
            pre[o * opix + q] += if shape.untied_bias() { bias[o * opix + q] } else { bias[o] };
        }
    }
    pre
}

/// LeakyReLU (identity for [`Activation::None`]).
pub fn activate(act: Activation, pre: f64) -> f64 {
    if pre > 0.0 {
        pre
    } else {
        pre * f64::from(act.slope())
    }
}

/// Forward: `y = act(pre)`.
pub fn layer_forward_cpu(shape: &LayerShape, act: Activation, x: &[f64], params: &[f64]) -> Vec<f64> {
    preactivation_cpu(shape, x, params).into_iter().map(|p| activate(act, p)).collect()
}

/// Adjoint of [`layer_forward_cpu`] for the upstream `d_y` (PyTorch's LeakyReLU derivative:
/// slope at and below 0).
pub fn layer_backward_cpu(shape: &LayerShape, act: Activation, x: &[f64], params: &[f64], d_y: &[f64]) -> LayerGrads {
    assert_eq!(d_y.len(), shape.output_len(), "d_y length for {shape:?}");
    let pre = preactivation_cpu(shape, x, params);
    let slope = f64::from(act.slope());
    let d_pre: Vec<f64> = pre.iter().zip(d_y).map(|(&p, &d)| if p > 0.0 { d } else { d * slope }).collect();
    let (v, rest) = params.split_at(shape.weight_len());
    let g = &rest[..shape.out_channels];
    let n = norm(v);
    let (ipix, opix) = (shape.height * shape.width, shape.out_height() * shape.out_width());
    let mut d_x = vec![0.0; shape.input_len()];
    let mut d_w = vec![0.0; shape.weight_len()];
    for_each_tap(shape, |q, p, tap| {
        for o in 0..shape.out_channels {
            let d = d_pre[o * opix + q];
            for i in 0..shape.in_channels {
                let wi = shape.weight_index(o, i, tap);
                d_x[i * ipix + p] += g[o] / n * v[wi] * d;
                d_w[wi] += d * x[i * ipix + p];
            }
        }
    });
    let kk = shape.ksize() * shape.ksize();
    let taps_of =
        |o: usize| (0..shape.in_channels).flat_map(move |i| (0..kk).map(move |tap| shape.weight_index(o, i, tap)));
    let d_g: Vec<f64> = (0..shape.out_channels).map(|o| taps_of(o).map(|wi| d_w[wi] * v[wi] / n).sum()).collect();
    let s: f64 = g.iter().zip(&d_g).map(|(a, b)| a * b).sum();
    let mut d_params = vec![0.0; shape.param_len()];
    for (o, &go) in g.iter().enumerate() {
        for wi in taps_of(o) {
            d_params[wi] = go / n * d_w[wi] - v[wi] * s / (n * n);
        }
    }
    d_params[shape.gain_offset()..shape.bias_offset()].copy_from_slice(&d_g);
    let d_bias = &mut d_params[shape.bias_offset()..];
    for o in 0..shape.out_channels {
        for q in 0..opix {
            let d = d_pre[o * opix + q];
            if shape.untied_bias() {
                d_bias[o * opix + q] = d;
            } else {
                d_bias[o] += d;
            }
        }
    }
    LayerGrads { d_x, d_params }
}
