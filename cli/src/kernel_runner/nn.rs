//! Runner adapters for the decoder layers (`linear_wn`, `conv2d_wn`, `conv_transpose_wnub`
//! reference files) and the bilinear resize (`resize_bilinear`).
//!
//! The layers take PyTorch's tensors as they are — `v` in `nn.Linear` / `nn.Conv2d` /
//! `nn.ConvTranspose2d` layout, `g` one gain per output channel, `bias` — and pack them into
//! the engine's one flat `[v | g | b]` run (the engine's weight layouts are PyTorch's, so this
//! is a concatenation); gradients come back in that run and are split under the reference's
//! names. The nonlinearity is the references' LeakyReLU 0.2 unless the metadata's `slope` says
//! otherwise (1 = identity, the last layer of a decoder). `conv2d_wn` runs one input at both
//! strides, as its reference file does: every output and gradient carries `_s1` or `_s2`.

use engine::kernels::nn::layer::{at, Backward, Forward, WnLayers};
use engine::kernels::nn::resize::{Resize, ResizeShape};
use engine::kernels::nn::{Activation, LayerShape, LEAKY_SLOPE};
use engine::{Buffer, Recorder};

use super::dims::{C, CIN, COUT, D3, D4, H, H2, HX2, IN, OH, OUT, OW, W, W2, WX2};
use super::tensors::{shape_text, Dim, Outputs};
use super::texel::{download, scratch, upload};
use super::{f32_tensor, grad, KernelInfo, RunnerError, Session, TensorInfo};

const SLOPE: (&str, &str) = ("slope", "LeakyReLU negative slope, > 0; 1 = identity (default 0.2, as in the reference)");

/// The layer's nonlinearity from the metadata.
fn activation(s: &Session<'_>) -> Result<Activation, RunnerError> {
    let slope = s.input.param(SLOPE.0, Some(f64::from(LEAKY_SLOPE)))?;
    // The adjoint reads the LeakyReLU branch from the sign of y, which needs a positive slope.
    if slope <= 0.0 {
        return Err(RunnerError::BadParam {
            name: SLOPE.0.into(),
            reason: format!("{slope} must be positive (1 = identity)"),
        });
    }
    Ok(if slope == 1.0 { Activation::None } else { Activation::LeakyRelu(slope as f32) })
}

/// Refuses an empty tensor: the layer kernels need every size positive.
fn nonempty(info: &TensorInfo, shape: &[usize]) -> Result<(), RunnerError> {
    if shape.contains(&0) {
        return Err(RunnerError::WrongShape {
            name: info.name.into(),
            expected: format!("{} with every size positive", shape_text(info.dims)),
            got: format!("{shape:?}"),
        });
    }
    Ok(())
}

/// Checks a size the kernel derives from the input (an output's spatial size) against the one
/// `tensor` (already read) bound.
fn derived(s: &Session<'_>, tensor: &TensorInfo, dim: &str, want: usize, from: &str) -> Result<(), RunnerError> {
    if s.size(dim) != want {
        let shape: Vec<usize> = tensor
            .dims
            .iter()
            .map(|d| match d {
                Dim::Fixed(n) => *n,
                Dim::Named(name) => s.size(name),
            })
            .collect();
        return Err(RunnerError::WrongShape {
            name: tensor.name.into(),
            expected: format!("{} with {dim} = {want} ({from})", shape_text(tensor.dims)),
            got: format!("{shape:?}"),
        });
    }
    Ok(())
}

/// The layer's `[v | g | b]` from the file; `v` must not be zero (its norm divides).
fn params(s: &Session<'_>, v: &TensorInfo, g: &TensorInfo, b: &TensorInfo) -> Result<Vec<f32>, RunnerError> {
    let (v_data, g_data, b_data) = (s.f32(v)?, s.f32(g)?, s.f32(b)?);
    if !v_data.is_empty() && v_data.iter().all(|&x| x == 0.0) {
        return Err(RunnerError::BadParam {
            name: v.name.into(),
            reason: "is all zeros: weight norm divides by ‖v‖".into(),
        });
    }
    Ok([v_data, g_data, b_data].concat())
}

/// One layer of a run: its shape, the upstream gradient (empty without `--backward`) and the
/// names its outputs are written under.
struct LayerCase {
    shape: LayerShape,
    d_y: Vec<f32>,
    y_shape: Vec<usize>,
    suffix: &'static str,
}

/// Runs every case on one input and one parameter run (forward of all, then backward of all)
/// and writes `y`, `d_x`, `d_v`, `d_g`, `d_bias` with each case's suffix; `file_shapes` are
/// the file shapes of `x`, `v` and `bias`, which their gradients take.
fn run_layers(
    s: &Session<'_>,
    act: Activation,
    x: &[f32],
    params: &[f32],
    file_shapes: [&[usize]; 3],
    cases: &[LayerCase],
) -> Result<Outputs, RunnerError> {
    let [x_shape, v_shape, bias_shape] = file_shapes;
    let layers = WnLayers::new(s.ctx)?;
    let (x_b, params_b) = (upload(s.ctx, x, "x")?, upload(s.ctx, params, "params")?);
    struct Bufs {
        y: Buffer<f32>,
        state: Buffer<f32>,
        d_y: Buffer<f32>,
        d_x: Buffer<f32>,
        grads: Buffer<f32>,
        scratch: Buffer<f32>,
    }
    let bufs = cases
        .iter()
        .map(|c| {
            let d_y = if s.backward { upload(s.ctx, &c.d_y, "d_y")? } else { scratch(s.ctx, 1, "d_y")? };
            Ok(Bufs {
                y: scratch(s.ctx, c.shape.output_len(), "y")?,
                state: scratch(s.ctx, c.shape.state_len(), "weight-norm state")?,
                d_y,
                d_x: scratch(s.ctx, c.shape.input_len(), "d_x")?,
                grads: scratch(s.ctx, c.shape.param_len(), "grads")?,
                scratch: scratch(s.ctx, WnLayers::scratch_requirements(&c.shape), "layer scratch")?,
            })
        })
        .collect::<Result<Vec<_>, RunnerError>>()?;
    let forward = |rec: &mut Recorder| {
        for (c, b) in cases.iter().zip(&bufs) {
            layers.record_forward(
                rec,
                &c.shape,
                act,
                &Forward { x: at(&x_b, 0), y: at(&b.y, 0), params: at(&params_b, 0), state: at(&b.state, 0) },
            );
        }
    };
    let backward = |rec: &mut Recorder| {
        for (c, b) in cases.iter().zip(&bufs) {
            let io = Backward {
                x: at(&x_b, 0),
                y: at(&b.y, 0),
                d_y: at(&b.d_y, 0),
                d_x: Some(at(&b.d_x, 0)),
                accumulate_d_x: false,
                params: at(&params_b, 0),
                grads: at(&b.grads, 0),
                state: at(&b.state, 0),
                scratch: &b.scratch,
            };
            layers.record_backward(rec, &c.shape, act, &io);
        }
    };
    let macs = cases.iter().map(|c| c.shape.forward_macs()).sum();
    s.execute(macs, &forward, &backward)?;
    let mut out = Outputs::default();
    for (c, b) in cases.iter().zip(&bufs) {
        out.f32(&format!("y{}", c.suffix), c.y_shape.clone(), download(s.ctx, &b.y, c.shape.output_len())?);
    }
    if s.backward {
        for (c, b) in cases.iter().zip(&bufs) {
            let grads = download(s.ctx, &b.grads, c.shape.param_len())?;
            let (gain, bias) = (c.shape.gain_offset(), c.shape.bias_offset());
            out.f32(&format!("d_x{}", c.suffix), x_shape.to_vec(), download(s.ctx, &b.d_x, c.shape.input_len())?);
            out.f32(&format!("d_v{}", c.suffix), v_shape.to_vec(), grads[..gain].to_vec());
            out.f32(&format!("d_g{}", c.suffix), vec![c.shape.out_channels], grads[gain..bias].to_vec());
            out.f32(&format!("d_bias{}", c.suffix), bias_shape.to_vec(), grads[bias..].to_vec());
        }
    }
    Ok(out)
}

const LIN_X: TensorInfo = f32_tensor("x", &[IN]);
const LIN_V: TensorInfo = f32_tensor("v", &[OUT, IN]);
const LIN_G: TensorInfo = f32_tensor("g", &[OUT]);
const LIN_BIAS: TensorInfo = f32_tensor("bias", &[OUT]);
const LIN_D_Y: TensorInfo = f32_tensor("d_y", &[OUT]);

/// Weight-normalized linear layer.
pub static LINEAR_WN: KernelInfo = KernelInfo {
    name: "linear_wn",
    about: "weight-normalized linear layer y = act(g[o] (v/||v||_F) x + bias), norm over the whole v",
    params: &[SLOPE],
    inputs: &[LIN_X, LIN_V, LIN_G, LIN_BIAS],
    outputs: &[f32_tensor("y", &[OUT])],
    upstream: &[LIN_D_Y],
    grads: &[grad("d_x", LIN_X), grad("d_v", LIN_V), grad("d_g", LIN_G), grad("d_bias", LIN_BIAS)],
    unit: "forward multiply-adds",
    run: run_linear,
};

fn run_linear(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let x = s.f32(&LIN_X)?;
    let params = params(s, &LIN_V, &LIN_G, &LIN_BIAS)?;
    let (i, o) = (s.size("In"), s.size("Out"));
    nonempty(&LIN_V, &[o, i])?;
    let act = activation(s)?;
    let d_y = if s.backward { s.f32(&LIN_D_Y)? } else { Vec::new() };
    let case = LayerCase { shape: LayerShape::linear(i, o), d_y, y_shape: vec![o], suffix: "" };
    run_layers(s, act, &x, &params, [&[i], &[o, i], &[o]], &[case])
}

const C2_X: TensorInfo = f32_tensor("x", &[CIN, H, W]);
const C2_V: TensorInfo = f32_tensor("v", &[COUT, CIN, D3, D3]);
const C2_G: TensorInfo = f32_tensor("g", &[COUT]);
const C2_BIAS: TensorInfo = f32_tensor("bias", &[COUT]);
const C2_D_Y_S1: TensorInfo = f32_tensor("d_y_s1", &[COUT, H, W]);
const C2_D_Y_S2: TensorInfo = f32_tensor("d_y_s2", &[COUT, H2, W2]);

/// Weight-normalized 3×3 conv at strides 1 and 2.
pub static CONV2D_WN: KernelInfo = KernelInfo {
    name: "conv2d_wn",
    about: "weight-normalized 3x3 conv, pad 1, tied bias, run at stride 1 (_s1) and stride 2 (_s2) on one input",
    params: &[SLOPE],
    inputs: &[C2_X, C2_V, C2_G, C2_BIAS],
    outputs: &[f32_tensor("y_s1", &[COUT, H, W]), f32_tensor("y_s2", &[COUT, H2, W2])],
    upstream: &[C2_D_Y_S1, C2_D_Y_S2],
    grads: &[
        grad("d_x_s1", C2_X),
        grad("d_v_s1", C2_V),
        grad("d_g_s1", C2_G),
        grad("d_bias_s1", C2_BIAS),
        grad("d_x_s2", C2_X),
        grad("d_v_s2", C2_V),
        grad("d_g_s2", C2_G),
        grad("d_bias_s2", C2_BIAS),
    ],
    unit: "forward multiply-adds",
    run: run_conv2d,
};

fn run_conv2d(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let x = s.f32(&C2_X)?;
    let params = params(s, &C2_V, &C2_G, &C2_BIAS)?;
    let (cin, cout, h, w) = (s.size("Cin"), s.size("Cout"), s.size("H"), s.size("W"));
    nonempty(&C2_X, &[cin, h, w])?;
    nonempty(&C2_V, &[cout, cin, 3, 3])?;
    let act = activation(s)?;
    let (s1, s2) = (LayerShape::conv3x3(cin, cout, h, w, 1), LayerShape::conv3x3(cin, cout, h, w, 2));
    let (d_y_s1, d_y_s2) = if s.backward {
        let (a, b) = (s.f32(&C2_D_Y_S1)?, s.f32(&C2_D_Y_S2)?);
        derived(s, &C2_D_Y_S2, "ceil(H/2)", s2.out_height(), "stride 2")?;
        derived(s, &C2_D_Y_S2, "ceil(W/2)", s2.out_width(), "stride 2")?;
        (a, b)
    } else {
        (Vec::new(), Vec::new())
    };
    let cases = [
        LayerCase { shape: s1, d_y: d_y_s1, y_shape: vec![cout, h, w], suffix: "_s1" },
        LayerCase { shape: s2, d_y: d_y_s2, y_shape: vec![cout, s2.out_height(), s2.out_width()], suffix: "_s2" },
    ];
    run_layers(s, act, &x, &params, [&[cin, h, w], &[cout, cin, 3, 3], &[cout]], &cases)
}

const CT_X: TensorInfo = f32_tensor("x", &[CIN, H, W]);
const CT_V: TensorInfo = f32_tensor("v", &[CIN, COUT, D4, D4]);
const CT_G: TensorInfo = f32_tensor("g", &[COUT]);
const CT_BIAS: TensorInfo = f32_tensor("bias", &[COUT, HX2, WX2]);
const CT_D_Y: TensorInfo = f32_tensor("d_y", &[COUT, HX2, WX2]);

/// Weight-normalized 4×4/2/1 transposed conv with untied bias.
pub static CONV_TRANSPOSE_WNUB: KernelInfo = KernelInfo {
    name: "conv_transpose_wnub",
    about: "weight-normalized 4x4 transposed conv, stride 2, pad 1 (H -> 2H), untied bias [Cout, 2H, 2W]",
    params: &[SLOPE],
    inputs: &[CT_X, CT_V, CT_G, CT_BIAS],
    outputs: &[f32_tensor("y", &[COUT, HX2, WX2])],
    upstream: &[CT_D_Y],
    grads: &[grad("d_x", CT_X), grad("d_v", CT_V), grad("d_g", CT_G), grad("d_bias", CT_BIAS)],
    unit: "forward multiply-adds",
    run: run_conv_transpose,
};

fn run_conv_transpose(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let x = s.f32(&CT_X)?;
    let params = params(s, &CT_V, &CT_G, &CT_BIAS)?;
    let (cin, cout, h, w) = (s.size("Cin"), s.size("Cout"), s.size("H"), s.size("W"));
    nonempty(&CT_X, &[cin, h, w])?;
    nonempty(&CT_V, &[cin, cout, 4, 4])?;
    derived(s, &CT_BIAS, "2H", 2 * h, "twice x's H")?;
    derived(s, &CT_BIAS, "2W", 2 * w, "twice x's W")?;
    let act = activation(s)?;
    // d_y binds no new size: 2H and 2W are already checked through the bias.
    let d_y = if s.backward { s.f32(&CT_D_Y)? } else { Vec::new() };
    let case = LayerCase {
        shape: LayerShape::conv_transpose(cin, cout, h, w),
        d_y,
        y_shape: vec![cout, 2 * h, 2 * w],
        suffix: "",
    };
    run_layers(s, act, &x, &params, [&[cin, h, w], &[cin, cout, 4, 4], &[cout, 2 * h, 2 * w]], &[case])
}

const RS_X: TensorInfo = f32_tensor("x", &[C, H, W]);
const RS_D_Y: TensorInfo = f32_tensor("d_y", &[C, OH, OW]);

/// Bilinear resize.
pub static RESIZE_BILINEAR: KernelInfo = KernelInfo {
    name: "resize_bilinear",
    about: "bilinear resize [C, H, W] -> [C, OH, OW], F.interpolate(align_corners=False, no antialias); OH, OW from the metadata or else from d_y's shape",
    params: &[("out_height", "OH (default: d_y's, which the file must then hold)"), ("out_width", "OW (default: d_y's, which the file must then hold)")],
    inputs: &[RS_X],
    outputs: &[f32_tensor("y", &[C, OH, OW])],
    upstream: &[RS_D_Y],
    grads: &[grad("d_x", RS_X)],
    unit: "output elements",
    run: run_resize,
};

fn run_resize(s: &Session<'_>) -> Result<Outputs, RunnerError> {
    let x = s.f32(&RS_X)?;
    let (c, h, w) = (s.size("C"), s.size("H"), s.size("W"));
    if h == 0 || w == 0 {
        return Err(RunnerError::WrongShape {
            name: RS_X.name.into(),
            expected: "[C, H, W] with H, W positive".into(),
            got: format!("[{c}, {h}, {w}]"),
        });
    }
    let from_meta = s.input.has_param("out_height") || s.input.has_param("out_width");
    let meta = if from_meta {
        Some((s.input.size_param("out_height", None)? as usize, s.input.size_param("out_width", None)? as usize))
    } else {
        None
    };
    // Without a size in the metadata, d_y (the upstream of y) carries y's shape.
    if meta.is_none() && !s.backward && !s.input.has(RS_D_Y.name) {
        return Err(RunnerError::BadParam {
            name: "out_height".into(),
            reason: "missing from the metadata, and no d_y tensor gives the output size (set out_height and out_width)"
                .into(),
        });
    }
    let d_y = if s.backward || meta.is_none() { Some(s.f32(&RS_D_Y)?) } else { None };
    let (oh, ow) = match meta {
        Some((oh, ow)) => {
            if d_y.is_some() {
                derived(s, &RS_D_Y, "OH", oh, "out_height in the metadata")?;
                derived(s, &RS_D_Y, "OW", ow, "out_width in the metadata")?;
            }
            (oh, ow)
        }
        None => (s.size("OH"), s.size("OW")),
    };
    if oh == 0 || ow == 0 {
        return Err(RunnerError::WrongShape {
            name: RS_D_Y.name.into(),
            expected: "[C, OH, OW] with OH, OW positive (y's shape)".into(),
            got: format!("[{c}, {oh}, {ow}]"),
        });
    }
    let shape = ResizeShape { channels: c, src: (h, w), dst: (oh, ow) };
    let resize = Resize::new(s.ctx)?;
    let x_b = upload(s.ctx, &x, "x")?;
    let d_y_b = match (&d_y, s.backward) {
        (Some(d), true) => upload(s.ctx, d, "d_y")?,
        _ => scratch(s.ctx, shape.dst_len(), "d_y")?,
    };
    let (y_b, d_x_b) = (scratch(s.ctx, shape.dst_len(), "y")?, scratch(s.ctx, shape.src_len(), "d_x")?);
    s.execute(shape.dst_len(), &|rec| resize.record(rec, shape, &x_b, &y_b), &|rec| {
        resize.record_backward(rec, shape, &d_y_b, &d_x_b)
    })?;
    let mut out = Outputs::default();
    out.f32("y", vec![c, oh, ow], download(s.ctx, &y_b, shape.dst_len())?);
    if s.backward {
        out.f32("d_x", vec![c, h, w], download(s.ctx, &d_x_b, shape.src_len())?);
    }
    Ok(out)
}
