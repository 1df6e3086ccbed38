//! `texavatars kernel` through the public command line: for every kernel, running the binary
//! on its reference file reproduces the reference outputs and gradients within the reference
//! README's tolerances; bad inputs fail with a message naming the tensor and leave no output.

use std::path::{Path, PathBuf};
use std::process::Command;

use safetensors::{Dtype, SafeTensors};
use texavatars::kernel_runner::kernels;
use texavatars_tests::{assert_close, decode};

fn reference(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/reference").join(format!("{name}.safetensors"))
}

fn scratch_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("texavatars-kernel-runner-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn texavatars(args: &[&str]) -> std::process::Output {
    // Runs on lavapipe like the rest of the suite unless TEXAVATARS_DEVICE says otherwise.
    let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    Command::new(env!("CARGO_BIN_EXE_texavatars")).args(args).env("TEXAVATARS_DEVICE", device).env("TEXAVATARS_VALIDATION", "1").output().expect("running texavatars")
}

#[test]
fn every_kernel_reproduces_its_reference_file_through_the_cli() {
    let dir = scratch_dir("reference");
    for kernel in kernels() {
        let input = reference(kernel.name);
        assert!(input.is_file(), "kernel {} has no reference file at {}", kernel.name, input.display());
        let out = dir.join(format!("{}.safetensors", kernel.name));
        let mut args = vec!["kernel", kernel.name, "--in", input.to_str().unwrap(), "--out", out.to_str().unwrap(), "--repeat", "2"];
        if !kernel.grads.is_empty() {
            args.push("--backward");
        }
        let run = texavatars(&args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "kernel {} failed: {stderr}", kernel.name);
        assert!(stderr.contains("median"), "kernel {}: no timing printed: {stderr}", kernel.name);
        assert!(!stderr.contains("vulkan: ["), "kernel {}: validation message: {stderr}", kernel.name);
        let got_bytes = std::fs::read(&out).unwrap();
        let want_bytes = std::fs::read(&input).unwrap();
        let (got, want) = (SafeTensors::deserialize(&got_bytes).unwrap(), SafeTensors::deserialize(&want_bytes).unwrap());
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
        let expand = |t: &'static texavatars::kernel_runner::TensorInfo| -> Vec<String> {
            match t.name.strip_suffix("[_k]") {
                Some(stem) => (0..).map(|k| format!("{stem}_{k}")).take_while(|name| want.tensor(name).is_ok()).collect(),
                None => vec![t.name.to_string()],
            }
        };
        let checks = kernel.outputs.iter().map(|t| (t, 1e-5f32, 1e-4f32)).chain(kernel.grads.iter().map(|t| (t, 1e-4, 1e-3)));
        for (tensor, atol, rtol) in checks.flat_map(|(t, a, r)| expand(t).into_iter().map(move |name| (name, a, r))) {
            assert!(!tensor.is_empty());
            let (g, w) = (got.tensor(&tensor).unwrap_or_else(|_| panic!("{}: output {tensor} missing", kernel.name)), want.tensor(&tensor).unwrap());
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
    let mut owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st.tensors().into_iter().filter(|(n, _)| n != tensor).map(|(n, v)| (n, v.dtype(), v.shape().to_vec(), v.data().to_vec())).collect();
    if let Some((shape, data)) = edit {
        owned.push((tensor.to_string(), Dtype::F32, shape.to_vec(), data.iter().flat_map(|x| x.to_le_bytes()).collect()));
    }
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = owned.iter().map(|(n, d, s, b)| (n.clone(), safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap())).collect();
    let path = dir.join(format!("{name}-{tensor}.safetensors"));
    std::fs::write(&path, safetensors::serialize(views, meta.metadata()).unwrap()).unwrap();
    path
}

fn expect_failure(input: &Path, kernel: &str, backward: bool, needle: &str) {
    let out = input.with_extension("out.safetensors");
    let mut args = vec!["kernel", kernel, "--in", input.to_str().unwrap(), "--out", out.to_str().unwrap()];
    if backward {
        args.push("--backward");
    }
    let run = texavatars(&args);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{kernel} should fail ({needle})");
    assert!(stderr.contains(needle), "{kernel}: message {stderr:?} does not mention {needle:?}");
    assert!(!out.exists(), "{kernel}: a failed run left {}", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(input.parent().unwrap()).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().contains(".tmp")).collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn bad_inputs_fail_naming_the_tensor_and_leave_no_output() {
    let dir = scratch_dir("bad");
    expect_failure(&edited(&dir, "projection", "means", None), "projection", false, "\"means\"");
    expect_failure(&edited(&dir, "projection", "cov6", Some((&[200, 5], vec![0.0; 1000]))), "projection", false, "\"cov6\" has shape [200, 5]");
    expect_failure(&edited(&dir, "lift", "quat", Some((&[10, 4], vec![0.5; 40]))), "lift", false, "N = 300");
    let mut nan = vec![0.1f32; 500 * 2];
    nan[7] = f32::NAN;
    expect_failure(&edited(&dir, "grid_sample", "grid", Some((&[500, 2], nan))), "grid_sample", false, "\"grid\" has a non-finite element");
    expect_failure(&edited(&dir, "rasterize", "d_image", None), "rasterize", true, "\"d_image\"");
    expect_failure(&edited(&dir, "rasterize", "radii", Some((&[200, 2], vec![1.0; 400]))), "rasterize", false, "\"radii\" is float32, expected int32");
    expect_failure(&reference("face_jacobian"), "face_jacobian", true, "no adjoint");
    let garbage = dir.join("garbage.safetensors");
    std::fs::write(&garbage, b"not a tensor file").unwrap();
    expect_failure(&garbage, "lift", false, "not a safetensors file");
    expect_failure(&dir.join("missing.safetensors"), "lift", false, "missing.safetensors");
    let run = texavatars(&["kernel", "no_such_kernel", "--in", "x", "--out", "y"]);
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).contains("unknown kernel"));
    std::fs::remove_dir_all(&dir).unwrap();
}
