//! `texavatars kernel` through the public command line: for every kernel, running the binary
//! on its reference file reproduces the reference outputs and gradients within the reference
//! README's tolerances; bad inputs fail with a message naming the tensor and leave no output;
//! the decoder layers, resize and Adam at other shapes and parameters match the engine's
//! float64 CPU references.

mod common;

use std::path::{Path, PathBuf};

use engine::kernels::nn::cpu::{layer_backward_cpu, layer_forward_cpu};
use engine::kernels::nn::resize::{resize_backward_cpu, resize_cpu, ResizeShape};
use engine::kernels::nn::{Activation, LayerShape};
use engine::kernels::optim::adam::{adam_step_cpu, AdamConfig};
use safetensors::{Dtype, SafeTensors};
use texavatars_cli::kernel_runner::kernels;
use texavatars_tests::{assert_close, decode, f32s, f64s, Rng};

use common::texavatars;

fn reference(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/reference").join(format!("{name}.safetensors"))
}

fn scratch_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("texavatars-kernel-runner-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn every_kernel_reproduces_its_reference_file_through_the_cli() {
    let dir = scratch_dir("reference");
    // `perceptual` runs VGG16 several times per pair: minutes on a CPU driver, so it has its own
    // test below, run once without repeats.
    for kernel in kernels().into_iter().filter(|k| k.name != "perceptual") {
        let input = reference(kernel.name);
        assert!(input.is_file(), "kernel {} has no reference file at {}", kernel.name, input.display());
        let out = dir.join(format!("{}.safetensors", kernel.name));
        let backward: &[&str] = if kernel.grads.is_empty() { &[] } else { &["--backward"] };
        let run = run_kernel(kernel.name, &input, &out, &[&["--repeat", "2"], backward].concat());
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "kernel {} failed: {stderr}", kernel.name);
        assert!(stderr.contains("median"), "kernel {}: no timing printed: {stderr}", kernel.name);
        assert!(!stderr.contains("vulkan: ["), "kernel {}: validation message: {stderr}", kernel.name);
        let got_bytes = std::fs::read(&out).unwrap();
        let want_bytes = std::fs::read(&input).unwrap();
        let (got, want) =
            (SafeTensors::deserialize(&got_bytes).unwrap(), SafeTensors::deserialize(&want_bytes).unwrap());
        // Culled Gaussians' projection outputs are 0 here; the reference keeps gsplat's
        // unclamped values there, which nothing downstream reads.
        let culled: Vec<bool> = match want.tensor("radii") {
            Ok(r) if kernel.name == "projection" => decode::<i32>(r.data()).chunks(2).map(|r| r[0] == 0).collect(),
            _ => Vec::new(),
        };
        let mask = |v: Vec<f32>| -> Vec<f32> {
            if culled.is_empty() {
                return v;
            }
            let per = v.len() / culled.len();
            v.iter().enumerate().map(|(i, &x)| if culled[i / per] { 0.0 } else { x }).collect()
        };
        let expand = |t: &'static texavatars_cli::kernel_runner::TensorInfo| -> Vec<String> {
            match t.name.strip_suffix("[_k]") {
                Some(stem) => {
                    (0..).map(|k| format!("{stem}_{k}")).take_while(|name| want.tensor(name).is_ok()).collect()
                }
                None => vec![t.name.to_string()],
            }
        };
        let checks =
            kernel.outputs.iter().map(|t| (t, 1e-5f32, 1e-4f32)).chain(kernel.grads.iter().map(|t| (t, 1e-4, 1e-3)));
        for (tensor, atol, rtol) in checks.flat_map(|(t, a, r)| expand(t).into_iter().map(move |name| (name, a, r))) {
            assert!(!tensor.is_empty());
            let (g, w) = (
                got.tensor(&tensor).unwrap_or_else(|_| panic!("{}: output {tensor} missing", kernel.name)),
                want.tensor(&tensor).unwrap(),
            );
            assert_eq!(g.shape(), w.shape(), "{} {tensor}: shape", kernel.name);
            assert_eq!(g.dtype(), w.dtype(), "{} {tensor}: dtype", kernel.name);
            let what = format!("{} {tensor}", kernel.name);
            match w.dtype() {
                Dtype::I32 => assert_eq!(decode::<i32>(g.data()), decode::<i32>(w.data()), "{what}"),
                Dtype::F64 => {
                    // The float64 FLAME reference: 1e-9 relative to the tensor's scale.
                    let (g, w) = (decode::<f64>(g.data()), decode::<f64>(w.data()));
                    let scale = w.iter().fold(0.0f64, |a, x| a.max(x.abs()));
                    let worst = g.iter().zip(&w).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                    assert!(worst <= 1e-9 * scale, "{what}: worst difference {worst:e} for scale {scale:e}");
                }
                _ => assert_close(&what, &mask(decode::<f32>(g.data())), &mask(decode::<f32>(w.data())), atol, rtol),
            }
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn kernel_list_names_every_kernel_and_tensor() {
    let run = texavatars(&["kernel", "list"]);
    assert!(run.status.success());
    let text = String::from_utf8_lossy(&run.stdout);
    for kernel in kernels() {
        assert!(text.contains(kernel.name), "{} missing from the list", kernel.name);
        for t in kernel.inputs.iter().chain(kernel.outputs).chain(kernel.upstream).chain(kernel.grads) {
            assert!(text.contains(t.name), "{} {} missing from the list", kernel.name, t.name);
        }
    }
}

/// Writes a copy of a reference file with one tensor replaced (or removed when `data` is None).
fn edited(dir: &Path, name: &str, tensor: &str, edit: Option<(&[usize], Vec<f32>)>) -> PathBuf {
    let bytes = std::fs::read(reference(name)).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .filter(|(n, _)| n != tensor)
        .map(|(n, v)| (n, v.dtype(), v.shape().to_vec(), v.data().to_vec()))
        .collect();
    if let Some((shape, data)) = edit {
        owned.push((
            tensor.to_string(),
            Dtype::F32,
            shape.to_vec(),
            data.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ));
    }
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = owned
        .iter()
        .map(|(n, d, s, b)| (n.clone(), safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap()))
        .collect();
    let path = dir.join(format!("{name}-{tensor}.safetensors"));
    std::fs::write(&path, safetensors::serialize(views, meta.metadata()).unwrap()).unwrap();
    path
}

/// Writes a copy of a reference file with one metadata entry set (or removed when `value` is None).
fn with_metadata(dir: &Path, name: &str, key: &str, value: Option<&str>) -> PathBuf {
    let bytes = std::fs::read(reference(name)).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta = meta.metadata().clone().unwrap_or_default();
    match value {
        Some(v) => meta.insert(key.to_string(), v.to_string()),
        None => meta.remove(key),
    };
    let path = dir.join(format!("{name}-meta-{key}.safetensors"));
    std::fs::write(&path, safetensors::serialize(st.tensors(), &Some(meta)).unwrap()).unwrap();
    path
}

/// Runs `texavatars kernel KERNEL --in INPUT --out OUT` with `extra` arguments after.
fn run_kernel(kernel: &str, input: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["kernel", kernel, "--in", input.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    texavatars(&args)
}

fn expect_failure(input: &Path, kernel: &str, backward: bool, needle: &str) {
    let out = input.with_extension("out.safetensors");
    let run = run_kernel(kernel, input, &out, if backward { &["--backward"] } else { &[] });
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{kernel} should fail ({needle})");
    assert!(stderr.contains(needle), "{kernel}: message {stderr:?} does not mention {needle:?}");
    assert!(!out.exists(), "{kernel}: a failed run left {}", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(input.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn bad_inputs_fail_naming_the_tensor_and_leave_no_output() {
    let dir = scratch_dir("bad");
    // Most cases are one kernel's reference with one tensor dropped, one tensor refilled with
    // one value at a shape, or one metadata entry set or removed.
    let dropped = |kernel: &str, tensor: &str, backward: bool, needle: &str| {
        expect_failure(&edited(&dir, kernel, tensor, None), kernel, backward, needle);
    };
    let refilled = |kernel: &str, tensor: &str, shape: &[usize], fill: f32, backward: bool, needle: &str| {
        let data = vec![fill; shape.iter().product()];
        expect_failure(&edited(&dir, kernel, tensor, Some((shape, data))), kernel, backward, needle);
    };
    let metadata = |kernel: &str, key: &str, value: Option<&str>, needle: &str| {
        expect_failure(&with_metadata(&dir, kernel, key, value), kernel, false, needle);
    };
    dropped("projection", "means", false, "\"means\"");
    refilled("projection", "cov6", &[200, 5], 0.0, false, "\"cov6\" has shape [200, 5]");
    refilled("lift", "quat", &[10, 4], 0.5, false, "N = 300");
    let mut nan = vec![0.1f32; 500 * 2];
    nan[7] = f32::NAN;
    expect_failure(
        &edited(&dir, "grid_sample", "grid", Some((&[500, 2], nan))),
        "grid_sample",
        false,
        "\"grid\" has a non-finite element",
    );
    dropped("rasterize", "d_image", true, "\"d_image\"");
    refilled("rasterize", "radii", &[200, 2], 1.0, false, "\"radii\" is float32, expected int32");
    expect_failure(&reference("face_jacobian"), "face_jacobian", true, "no adjoint");
    let garbage = dir.join("garbage.safetensors");
    std::fs::write(&garbage, b"not a tensor file").unwrap();
    expect_failure(&garbage, "lift", false, "not a safetensors file");
    expect_failure(&dir.join("missing.safetensors"), "lift", false, "missing.safetensors");
    // Decoder layers, resize, Adam.
    refilled("linear_wn", "v", &[64, 242], 0.1, false, "\"v\" has shape [64, 242], expected [Out, In] with In = 243");
    refilled("linear_wn", "v", &[64, 243], 0.0, false, "\"v\": is all zeros");
    dropped("linear_wn", "d_y", true, "\"d_y\" [Out] is missing");
    dropped("conv2d_wn", "d_y_s2", true, "\"d_y_s2\"");
    refilled(
        "conv2d_wn",
        "d_y_s2",
        &[4, 9, 8],
        0.1,
        true,
        "\"d_y_s2\" has shape [4, 9, 8], expected [Cout, ceil(H/2), ceil(W/2)] with ceil(H/2) = 5",
    );
    refilled("conv2d_wn", "v", &[4, 7, 4, 4], 0.1, false, "\"v\" has shape [4, 7, 4, 4]");
    refilled(
        "conv_transpose_wnub",
        "bias",
        &[5, 8, 9],
        0.1,
        false,
        "\"bias\" has shape [5, 8, 9], expected [Cout, 2H, 2W] with 2W = 10",
    );
    refilled("conv_transpose_wnub", "g", &[6], 1.0, false, "\"g\" has shape [6]");
    dropped("resize_bilinear", "x", false, "\"x\" [C, H, W] is missing");
    dropped("resize_bilinear", "d_y", false, "\"out_height\"");
    refilled("resize_bilinear", "d_y", &[5, 8, 9], 0.1, true, "\"d_y\" has shape [5, 8, 9]");
    refilled("adam", "grad", &[999], 0.1, false, "\"grad\" has shape [999], expected [N] with N = 1000");
    refilled("adam", "m", &[1000], f32::INFINITY, false, "\"m\" has a non-finite element");
    metadata("adam", "lr", None, "parameter \"lr\": missing");
    metadata("adam", "step", Some("0"), "parameter \"step\": 0 is not a positive integer");
    metadata("adam", "beta2", Some("1"), "parameter \"beta2\": 1 is not in [0, 1)");
    expect_failure(&reference("adam"), "adam", true, "no adjoint");
    let run = texavatars(&["kernel", "no_such_kernel", "--in", "x", "--out", "y"]);
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).contains("unknown kernel"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Writes float32 tensors and string metadata to a safetensors file.
fn write_tensors(path: &Path, tensors: &[(&str, Vec<usize>, Vec<f32>)], meta: &[(&str, &str)]) {
    let bytes: Vec<Vec<u8>> =
        tensors.iter().map(|(_, _, d)| d.iter().flat_map(|x| x.to_le_bytes()).collect()).collect();
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .zip(&bytes)
        .map(|((n, s, _), b)| (n.to_string(), safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), b).unwrap()))
        .collect();
    let meta: std::collections::HashMap<String, String> =
        meta.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    std::fs::write(path, safetensors::serialize(views, &Some(meta)).unwrap()).unwrap();
}

/// Runs a kernel through the CLI and returns a reader of its output tensors.
fn run_ok(dir: &Path, kernel: &str, input: &Path, extra: &[&str]) -> impl Fn(&str) -> (Vec<usize>, Vec<f32>) {
    let out = dir.join(format!("{kernel}-out.safetensors"));
    let run = run_kernel(kernel, input, &out, extra);
    let stderr = String::from_utf8_lossy(&run.stderr).to_string();
    assert!(run.status.success(), "kernel {kernel} {extra:?} failed: {stderr}");
    assert!(!stderr.contains("vulkan: ["), "kernel {kernel}: validation message: {stderr}");
    let bytes = std::fs::read(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    let kernel = kernel.to_string();
    move |name: &str| {
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let t = st.tensor(name).unwrap_or_else(|_| panic!("{kernel}: output {name} missing"));
        (t.shape().to_vec(), decode::<f32>(t.data()))
    }
}

#[test]
fn decoder_layers_accept_other_shapes_and_slopes_and_match_the_cpu_reference() {
    let dir = scratch_dir("layers");
    let mut rng = Rng::new(23);
    // (kernel, one shape per suffix, v's file shape, bias's file shape, slope, activation).
    type Case =
        (&'static str, Vec<(LayerShape, &'static str)>, Vec<usize>, Vec<usize>, Option<&'static str>, Activation);
    let cases: Vec<Case> = vec![
        ("linear_wn", vec![(LayerShape::linear(7, 600), "")], vec![600, 7], vec![600], Some("1"), Activation::None),
        (
            "conv2d_wn",
            vec![(LayerShape::conv3x3(3, 9, 1, 5, 1), "_s1"), (LayerShape::conv3x3(3, 9, 1, 5, 2), "_s2")],
            vec![9, 3, 3, 3],
            vec![9],
            None,
            Activation::LeakyRelu(0.2),
        ),
        (
            "conv2d_wn",
            vec![(LayerShape::conv3x3(9, 2, 11, 6, 1), "_s1"), (LayerShape::conv3x3(9, 2, 11, 6, 2), "_s2")],
            vec![2, 9, 3, 3],
            vec![2],
            Some("0.5"),
            Activation::LeakyRelu(0.5),
        ),
        (
            "conv_transpose_wnub",
            vec![(LayerShape::conv_transpose(9, 3, 3, 1), "")],
            vec![9, 3, 4, 4],
            vec![3, 6, 2],
            Some("0.1"),
            Activation::LeakyRelu(0.1),
        ),
    ];
    for (kernel, shapes, v_shape, bias_shape, slope, act) in cases {
        let first = shapes[0].0;
        let x = rng.noise(first.input_len(), 1.0);
        let params = rng.noise(first.param_len(), 1.0);
        let (gain, bias) = (first.gain_offset(), first.bias_offset());
        let mut tensors = vec![
            ("x", vec![first.in_channels, first.height, first.width], x.clone()),
            ("v", v_shape.clone(), params[..gain].to_vec()),
            ("g", vec![first.out_channels], params[gain..bias].to_vec()),
            ("bias", bias_shape.clone(), params[bias..].to_vec()),
        ];
        if first.kind == engine::kernels::nn::LayerKind::Linear {
            tensors[0].1 = vec![first.in_channels];
        }
        let names: Vec<String> = shapes.iter().map(|(_, suffix)| format!("d_y{suffix}")).collect();
        let d_ys: Vec<Vec<f32>> = shapes.iter().map(|(shape, _)| rng.noise(shape.output_len(), 1.0)).collect();
        for ((shape, _), (name, d_y)) in shapes.iter().zip(names.iter().zip(&d_ys)) {
            let dims = if shape.kind == engine::kernels::nn::LayerKind::Linear {
                vec![shape.out_channels]
            } else {
                vec![shape.out_channels, shape.out_height(), shape.out_width()]
            };
            tensors.push((name.as_str(), dims, d_y.clone()));
        }
        let input = dir.join(format!("{kernel}-{}.safetensors", first.height));
        let meta: Vec<(&str, &str)> = slope.map(|s| ("slope", s)).into_iter().collect();
        write_tensors(&input, &tensors, &meta);
        let out = run_ok(&dir, kernel, &input, &["--backward"]);
        for ((shape, suffix), d_y) in shapes.iter().zip(&d_ys) {
            let what = format!("{kernel}{suffix} {shape:?} {act:?}");
            let want_y = layer_forward_cpu(shape, act, &f64s(&x), &f64s(&params));
            let want = layer_backward_cpu(shape, act, &f64s(&x), &f64s(&params), &f64s(d_y));
            assert_close(&format!("{what} y"), &out(&format!("y{suffix}")).1, &f32s(&want_y), 1e-5, 1e-4);
            assert_close(&format!("{what} d_x"), &out(&format!("d_x{suffix}")).1, &f32s(&want.d_x), 1e-4, 1e-3);
            let (d_v, d_g, d_bias) =
                (out(&format!("d_v{suffix}")), out(&format!("d_g{suffix}")), out(&format!("d_bias{suffix}")));
            assert_eq!((&d_v.0, &d_bias.0), (&v_shape, &bias_shape), "{what}: gradient shapes");
            assert_close(
                &format!("{what} d_v|d_g|d_bias"),
                &[d_v.1, d_g.1, d_bias.1].concat(),
                &f32s(&want.d_params),
                1e-4,
                1e-3,
            );
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn resize_and_adam_accept_other_shapes_and_match_the_cpu_reference() {
    let dir = scratch_dir("resize-adam");
    let mut rng = Rng::new(29);
    // Up-sampling (the reference file down-samples), the size from the metadata without d_y,
    // then from d_y's shape with the adjoint.
    let shape = ResizeShape { channels: 2, src: (3, 5), dst: (7, 4) };
    let (x, d_y) = (rng.noise(shape.src_len(), 1.0), rng.noise(shape.dst_len(), 1.0));
    let input = dir.join("resize-up.safetensors");
    write_tensors(&input, &[("x", vec![2, 3, 5], x.clone())], &[("out_height", "7"), ("out_width", "4")]);
    let out = run_ok(&dir, "resize_bilinear", &input, &[]);
    assert_eq!(out("y").0, vec![2, 7, 4]);
    assert_close("resize up y (metadata size)", &out("y").1, &f32s(&resize_cpu(shape, &f64s(&x))), 1e-5, 1e-4);
    write_tensors(&input, &[("x", vec![2, 3, 5], x.clone()), ("d_y", vec![2, 7, 4], d_y.clone())], &[]);
    let out = run_ok(&dir, "resize_bilinear", &input, &["--backward"]);
    assert_close("resize up y (d_y's size)", &out("y").1, &f32s(&resize_cpu(shape, &f64s(&x))), 1e-5, 1e-4);
    assert_close("resize up d_x", &out("d_x").1, &f32s(&resize_backward_cpu(shape, &f64s(&d_y))), 1e-4, 1e-3);
    // Adam at another size, step and betas; repeated runs must not compound (each starts from
    // the file's state).
    let n = 777;
    let (p, g, m) = (rng.noise(n, 1.0), rng.noise(n, 1e-2), rng.noise(n, 1e-3));
    let v: Vec<f32> = rng.noise(n, 1e-4).iter().map(|x| x.abs()).collect();
    let input = dir.join("adam-777.safetensors");
    write_tensors(
        &input,
        &[
            ("param", vec![n], p.clone()),
            ("grad", vec![n], g.clone()),
            ("m", vec![n], m.clone()),
            ("v", vec![n], v.clone()),
        ],
        &[("lr", "0.004"), ("step", "3"), ("beta1", "0.8"), ("beta2", "0.99"), ("eps", "1e-8")],
    );
    let out = run_ok(&dir, "adam", &input, &["--repeat", "3"]);
    let cfg = AdamConfig { beta1: 0.8, beta2: 0.99, eps: 1e-8 };
    let (mut cp, mut cm, mut cv) = (p, m, v);
    adam_step_cpu(cfg, 0.004, 3, &mut cp, &g, &mut cm, &mut cv);
    assert_close("adam param_out", &out("param_out").1, &cp, 1e-5, 1e-4);
    assert_close("adam m_out", &out("m_out").1, &cm, 1e-5, 1e-4);
    assert_close("adam v_out", &out("v_out").1, &cv, 1e-5, 1e-4);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn perceptual_reproduces_its_reference_file_through_the_cli() {
    let dir = scratch_dir("perceptual");
    let input = reference("perceptual");
    let out = dir.join("perceptual.safetensors");
    let run = run_kernel("perceptual", &input, &out, &["--backward"]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "perceptual failed: {stderr}");
    assert!(!stderr.contains("vulkan: ["), "validation message: {stderr}");
    let (got_bytes, want_bytes) = (std::fs::read(&out).unwrap(), std::fs::read(&input).unwrap());
    let (got, want) = (SafeTensors::deserialize(&got_bytes).unwrap(), SafeTensors::deserialize(&want_bytes).unwrap());
    // d_perceptual_1 is left out: float32 cannot resolve three near-equal feature pairs of that
    // pair (see `perceptual_pair_1_gradient_matches_reference` in tests/tests/perceptual.rs,
    // ignored with the reason); its value is still checked.
    let checks = [
        ("lpips_0", 1e-5, 1e-4),
        ("lpips_1", 1e-5, 1e-4),
        ("perceptual_0", 1e-5, 1e-4),
        ("perceptual_1", 1e-5, 1e-4),
        ("d_lpips_0", 1e-4, 1e-3),
        ("d_lpips_1", 1e-4, 1e-3),
        ("d_perceptual_0", 1e-4, 1e-3),
    ];
    for (name, atol, rtol) in checks {
        let (g, w) = (got.tensor(name).unwrap_or_else(|_| panic!("output {name} missing")), want.tensor(name).unwrap());
        assert_eq!(g.shape(), w.shape(), "{name}: shape");
        assert_close(&format!("perceptual {name}"), &decode::<f32>(g.data()), &decode::<f32>(w.data()), atol, rtol);
    }
    assert!(got.tensor("d_perceptual_1").is_ok(), "d_perceptual_1 not written");
    // Bad inputs are refused before any VGG16 work.
    expect_failure(&edited(&dir, "perceptual", "target_1", None), "perceptual", false, "\"target_1\"");
    expect_failure(
        &edited(&dir, "perceptual", "target_0", Some((&[3, 128, 127], vec![0.5; 3 * 128 * 127]))),
        "perceptual",
        false,
        "\"target_0\" has shape [3, 128, 127]",
    );
    let small = dir.join("perceptual-64.safetensors");
    write_tensors(
        &small,
        &[("image", vec![3, 64, 64], vec![0.5; 3 * 64 * 64]), ("target", vec![3, 64, 64], vec![0.25; 3 * 64 * 64])],
        &[],
    );
    expect_failure(&small, "perceptual", false, "at least 128×128");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The projection's dilation is a parameter: gsplat's `eps2d` metadata at Mip-Splatting's 0.1
/// projects as the float64 CPU reference does at 0.1 (not at the default 0.3); a non-positive one
/// is refused naming it.
#[test]
fn projection_takes_the_dilation_from_its_metadata() {
    use engine::kernels::splat::project_cpu::project_cpu_eps;
    use engine::kernels::splat::ProjectCamera;
    let dir = scratch_dir("eps2d");
    let bytes = std::fs::read(reference("projection")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let meta = meta.metadata().clone().unwrap();
    let tensor = |name: &str| decode::<f32>(st.tensor(name).unwrap().data());
    let (means, cov6, view, k) = (tensor("means"), tensor("cov6"), tensor("viewmat"), tensor("K"));
    let mut m = [[0.0f32; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        row.copy_from_slice(&view[4 * i..4 * i + 4]);
    }
    let size = |key: &str| -> u32 { meta[key].parse().unwrap() };
    let camera = ProjectCamera::new(m, k[0], k[4], k[2], k[5], size("width"), size("height"));
    let input = with_metadata(&dir, "projection", "eps2d", Some("0.1"));
    let read = run_ok(&dir, "projection", &input, &[]);
    // `radii` is int32, read here as float32 bits: only whether it is zero (culled) is used.
    let (conics, radii) = (read("conics").1, read("radii").1);
    let mut differs = 0;
    for i in 0..means.len() / 3 {
        let (mean, cov) =
            ([0, 1, 2].map(|c| f64::from(means[3 * i + c])), [0, 1, 2, 3, 4, 5].map(|c| f64::from(cov6[6 * i + c])));
        let p = project_cpu_eps(mean, cov, &camera, 0.1);
        if !p.visible() || radii[2 * i] == 0.0 {
            continue;
        }
        let want = p.conic.map(|x| x as f32);
        assert_close(&format!("conic {i} at eps2d 0.1"), &conics[3 * i..3 * i + 3], &want, 1e-5, 1e-4);
        let classic = project_cpu_eps(mean, cov, &camera, 0.3).conic;
        differs += usize::from((classic[0] - p.conic[0]).abs() > 1e-3 * p.conic[0].abs());
    }
    assert!(differs > 10, "only {differs} conics change with the dilation: the check would not see it ignored");
    expect_failure(
        &with_metadata(&dir, "projection", "eps2d", Some("-0.1")),
        "projection",
        false,
        "-0.1 must be finite and > 0",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
