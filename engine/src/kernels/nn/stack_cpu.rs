//! Float64 CPU reference of a whole [`StackSpec`]: forward over all tensors and the adjoint to
//! every parameter and every input tensor, built from the per-layer references in
//! [`super::cpu`] (for tests of concat, fan-out and offsets).

use super::cpu::{layer_backward_cpu, layer_forward_cpu};
use super::stack::StackSpec;

/// Every tensor after the forward pass; `inputs` gives the input tensors by name.
pub fn stack_forward_cpu(spec: &StackSpec, params: &[f64], inputs: &[(&str, Vec<f64>)]) -> Vec<Vec<f64>> {
    let (offsets, _, total) = spec.param_layout();
    assert_eq!(params.len(), total, "parameter vector length");
    let mut tensors: Vec<Vec<f64>> = spec.tensors.iter().map(|t| vec![0.0; t.len()]).collect();
    for (name, data) in inputs {
        let t = spec.find(name);
        assert_eq!(data.len(), tensors[t].len(), "input \"{name}\" length");
        tensors[t] = data.clone();
    }
    for (l, &off) in spec.layers.iter().zip(&offsets) {
        let (ti, to) = (l.input.0, l.output.0);
        let plane_in = spec.tensors[ti].height * spec.tensors[ti].width;
        let plane_out = spec.tensors[to].height * spec.tensors[to].width;
        let x = tensors[ti][l.input.1 * plane_in..][..l.shape.input_len()].to_vec();
        let y = layer_forward_cpu(&l.shape, l.activation, &x, &params[off..off + l.shape.param_len()]);
        tensors[to][l.output.1 * plane_out..][..y.len()].copy_from_slice(&y);
    }
    tensors
}

/// `(parameter gradient, gradient of every tensor)` for the upstream gradients of the output
/// tensors (`d_outputs` by name).
pub fn stack_backward_cpu(
    spec: &StackSpec,
    params: &[f64],
    tensors: &[Vec<f64>],
    d_outputs: &[(&str, Vec<f64>)],
) -> (Vec<f64>, Vec<Vec<f64>>) {
    let (offsets, _, total) = spec.param_layout();
    let mut d_params = vec![0.0; total];
    let mut d_tensors: Vec<Vec<f64>> = spec.tensors.iter().map(|t| vec![0.0; t.len()]).collect();
    for (name, data) in d_outputs {
        d_tensors[spec.find(name)] = data.clone();
    }
    for (l, &off) in spec.layers.iter().zip(&offsets).rev() {
        let (ti, to) = (l.input.0, l.output.0);
        let plane_in = spec.tensors[ti].height * spec.tensors[ti].width;
        let plane_out = spec.tensors[to].height * spec.tensors[to].width;
        let x = &tensors[ti][l.input.1 * plane_in..][..l.shape.input_len()];
        let d_y = d_tensors[to][l.output.1 * plane_out..][..l.shape.output_len()].to_vec();
        let g = layer_backward_cpu(&l.shape, l.activation, x, &params[off..off + l.shape.param_len()], &d_y);
        d_params[off..off + g.d_params.len()].copy_from_slice(&g.d_params);
        for (a, b) in d_tensors[ti][l.input.1 * plane_in..].iter_mut().zip(&g.d_x) {
            *a += b;
        }
    }
    (d_params, d_tensors)
}
