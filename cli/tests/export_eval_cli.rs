//! `texavatars export` and `texavatars eval` on a tiny trained run (validation layer on): the
//! PLY reads back with one vertex per kept Gaussian and finite values; a bad frame or camera
//! is a clear error; eval writes `eval_<split>.json` whose PSNR matches what `train` measured
//! on the same views and, for one view, a CPU PSNR and the engine's CPU SSIM reference, and an
//! LPIPS per view equal to the LPIPS kernel's on the same render and ground truth (mean ± std
//! over the views); `--lpips-views` limits or turns it off; missing VGG weights are an error
//! naming the way out; `--help` explains both commands.

mod common;

use common::texavatars;

use std::process::Command;

use engine::kernels::nn::layer::at;
use engine::kernels::perceptual::lpips::Lpips;
use engine::kernels::perceptual::weights::VggWeights;
use engine::kernels::perceptual::{ImagePair, LossOut};
use texavatars::export::{decode_3dgs_ply, PLY_PROPERTIES};

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

#[test]
fn export_and_eval_a_trained_run() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let dir = common::scratch("export-eval");
    let run = dir.join("run");
    let r = run.to_str().unwrap();
    let out = texavatars(&["train", "--data", &data, "--out", r, "--preset", "small", "--iterations", "3"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary = json(&run.join("summary.json"));

    // Export: one vertex per kept Gaussian, every value finite, opacities strictly inside (0, 1).
    let ply = dir.join("frame1.ply");
    let out = texavatars(&["export", "--run", r, "--frame", "1", "--out", ply.to_str().unwrap(), "--camera", "cam03"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let rows = decode_3dgs_ply(&std::fs::read(&ply).unwrap()).unwrap();
    assert_eq!(rows.len() as u64, summary["gaussians"].as_u64().unwrap(), "one vertex per kept Gaussian");
    assert!(
        stderr.contains(&format!("wrote {} Gaussians of frame 1", rows.len())) && stderr.contains("camera cam03"),
        "{stderr}"
    );
    assert!(rows.iter().all(|p| p.len() == PLY_PROPERTIES && p.iter().all(|v| v.is_finite())));
    // Frames differ in expression: their Gaussians' means must too.
    let other = dir.join("frame0.ply");
    assert!(texavatars(&["export", "--run", r, "--frame", "0", "--out", other.to_str().unwrap()]).status.success());
    let rows0 = decode_3dgs_ply(&std::fs::read(&other).unwrap()).unwrap();
    assert!(rows.iter().zip(&rows0).any(|(a, b)| a[..3] != b[..3]), "frames 0 and 1 exported the same means");

    let bad = texavatars(&["export", "--run", r, "--frame", "77", "--out", dir.join("x.ply").to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(1));
    assert!(stderr.contains("no frame with timestep 77") && stderr.contains("0..=4"), "{stderr}");
    assert!(!dir.join("x.ply").exists());
    let bad = texavatars(&[
        "export",
        "--run",
        r,
        "--frame",
        "0",
        "--camera",
        "nope",
        "--out",
        dir.join("x.ply").to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("no camera \"nope\""),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );

    // Eval: the same views and the same kernel as train's end-of-run evaluation.
    let out = texavatars(&["eval", "--run", r, "--split", "novel_view"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("PSNR (dB)") && table.contains("SSIM") && table.contains("LPIPS"), "{table}");
    let report = json(&run.join("eval_novel_view.json"));
    assert_eq!(report["views"].as_u64(), summary["eval_views"].as_u64());
    let (psnr, trained) = (report["psnr"]["mean"].as_f64().unwrap(), summary["eval_psnr"].as_f64().unwrap());
    assert!((psnr - trained).abs() < 1e-3, "eval PSNR {psnr} vs train's {trained}");
    let per: Vec<f64> = report["per_view"].as_array().unwrap().iter().map(|v| v["psnr"].as_f64().unwrap()).collect();
    assert!((per.iter().sum::<f64>() / per.len() as f64 - psnr).abs() < 1e-9);
    // Independently on the CPU: render the first view, PSNR from an f64 MSE and the engine's
    // CPU SSIM reference against the dataset's image.
    let gpu = texavatars_tests::gpu();
    let (ds, mut t, _) =
        texavatars::train::snapshot::trainer_from_run(&gpu, &run, None, &mut texavatars::progress::Silent).unwrap();
    let v0 = &report["per_view"][0];
    let f = ds.frames.iter().position(|f| u64::from(f.timestep) == v0["timestep"].as_u64().unwrap()).unwrap();
    let c = ds.cameras.iter().position(|c| c.id == v0["camera"].as_str().unwrap()).unwrap();
    let image: Vec<f64> = t.render(&gpu, f, c).unwrap().iter().map(|&x| f64::from(x)).collect();
    let target: Vec<f64> = texavatars::model::resident::ResidentData::target_image(&ds, f, c, 1)
        .unwrap()
        .iter()
        .map(|&x| f64::from(x))
        .collect();
    let mse = image.iter().zip(&target).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / image.len() as f64;
    let (w, h) = t.data.size;
    let cpu_ssim = engine::kernels::loss::ssim::ssim_cpu(
        &image,
        &target,
        engine::kernels::loss::ImageShape::rgb(h as usize, w as usize),
    );
    let (gpu_psnr, gpu_ssim) = (v0["psnr"].as_f64().unwrap(), v0["ssim"].as_f64().unwrap());
    eprintln!(
        "view 0: PSNR {gpu_psnr:.4} dB (CPU {:.4}), SSIM {gpu_ssim:.5} (CPU {cpu_ssim:.5})",
        texavatars::train::trainer::psnr(mse)
    );
    assert!(
        (texavatars::train::trainer::psnr(mse) - gpu_psnr).abs() < 1e-3 && (cpu_ssim - gpu_ssim).abs() < 1e-4,
        "eval's kernel values disagree with the CPU"
    );
    // LPIPS of the same render and ground truth through the kernel directly.
    let lpips = Lpips::new(&gpu, &VggWeights::load(&VggWeights::default_path()).unwrap()).unwrap();
    let (wu, hu) = (w as usize, h as usize);
    let scratch = lpips.scratch(&gpu, hu, wu, false).unwrap();
    let buf =
        |v: &[f32], name: &str| engine::Buffer::from_slice(&gpu, v, engine::MemoryKind::DeviceLocal, name).unwrap();
    let (a, b, value) = (
        buf(&texavatars_tests::f32s(&image), "image"),
        buf(&texavatars_tests::f32s(&target), "target"),
        buf(&[0.0], "value"),
    );
    let mut rec = gpu.recorder().unwrap();
    lpips.record(&mut rec, ImagePair::new(at(&a, 0), at(&b, 0), hu, wu), &scratch, LossOut::new(at(&value, 0), None));
    gpu.submit(rec).unwrap().wait().unwrap();
    let direct = f64::from(gpu.download(&value).unwrap()[0]);
    let eval_lpips = v0["lpips"].as_f64().unwrap();
    assert!(direct > 0.0 && (eval_lpips - direct).abs() <= 1e-6, "eval LPIPS {eval_lpips}, the kernel's {direct}");
    drop((t, gpu, lpips, scratch, a, b, value));
    let ssim = report["ssim"]["mean"].as_f64().unwrap();
    assert!(ssim > 0.0 && ssim < 1.0 && report["ssim"]["std"].as_f64().unwrap() >= 0.0, "{report}");
    let per_lpips: Vec<f64> =
        report["per_view"].as_array().unwrap().iter().map(|v| v["lpips"].as_f64().unwrap()).collect();
    let mean_lpips = per_lpips.iter().sum::<f64>() / per_lpips.len() as f64;
    assert!(
        (report["lpips"]["mean"].as_f64().unwrap() - mean_lpips).abs() < 1e-9
            && report["lpips_views"].as_u64() == report["views"].as_u64(),
        "{report}"
    );
    assert!(per_lpips.iter().all(|&l| l > 0.0 && l < 1.0), "{per_lpips:?}");

    // LPIPS on one view, on none, and without weights.
    let out = texavatars(&["eval", "--run", r, "--split", "novel_view", "--lpips-views", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let one = json(&run.join("eval_novel_view.json"));
    assert_eq!(
        (
            one["lpips_views"].as_u64(),
            one["per_view"].as_array().unwrap().iter().filter(|v| v["lpips"].is_f64()).count()
        ),
        (Some(1), 1)
    );
    let out = texavatars(&["eval", "--run", r, "--split", "novel_view", "--lpips-views", "0"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("not measured"));
    assert!(json(&run.join("eval_novel_view.json"))["lpips"].is_null());
    let missing = Command::new(env!("CARGO_BIN_EXE_texavatars"))
        .args(["eval", "--run", r])
        .env("TEXAVATARS_DEVICE", "llvmpipe")
        .env("TEXAVATARS_VGG16", dir.join("none.safetensors"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(
        missing.status.code() == Some(1)
            && stderr.contains("LPIPS needs the VGG16 weights")
            && stderr.contains("--lpips-views 0"),
        "{stderr}"
    );

    let out = texavatars(&["eval", "--run", r, "--split", "novel_expression", "--max-views", "2"]);
    assert!(out.status.success());
    assert_eq!(json(&run.join("eval_novel_expression.json"))["views"].as_u64(), Some(2));
    let bad = texavatars(&["eval", "--run", r, "--split", "test"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown split \"test\""));
    let bad = texavatars(&["eval", "--run", dir.join("nowhere").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no checkpoint"), "{}", String::from_utf8_lossy(&bad.stderr));

    for (cmd, words) in [
        ("export", ["3DGS PLY", "first training camera", "--camera"]),
        ("eval", ["PSNR, SSIM and", "LPIPS", "--lpips-views"]),
    ] {
        let help = String::from_utf8_lossy(&texavatars(&[cmd, "--help"]).stdout).to_string();
        assert!(words.iter().all(|w| help.contains(w)), "{cmd} --help: {help}");
    }
}

/// `eval --scales`: a run trained at half the dataset's resolution evaluated at 0.5×, 1× and 2×
/// (its own size, the dataset's): each row's image is that multiple of the training size, the 1×
/// row is `eval`'s PSNR and SSIM (the runtime renders what the trainer renders), and scales past
/// the dataset's resolution or of no whole box filter are refused, naming the sizes, with no
/// report written.
#[test]
fn eval_at_other_scales_of_the_training_resolution() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let dir = common::scratch("eval-scales");
    let (run, config) = (dir.join("run"), dir.join("half.json"));
    std::fs::write(&config, r#"{"downscale": 2}"#).unwrap();
    let r = run.to_str().unwrap();
    let args = ["train", "--data", &data, "--out", r, "--preset", "small", "--config", config.to_str().unwrap()];
    let out = texavatars(&[&args[..], &["--iterations", "2", "--eval-views", "1"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report = run.join("eval_novel_view_scales.json");
    for (scales, needle) in [
        ("4", "exceeds the dataset's 40×48 images"),
        ("0.5,0.75", "which no box filter makes"),
        ("0", "must be a finite number > 0"),
    ] {
        let out = texavatars(&["eval", "--run", r, "--scales", scales]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{scales}: {stderr}");
        assert!(stderr.contains(needle), "{scales}: {stderr}");
        assert!(!report.exists(), "{scales}: a refused evaluation wrote its report");
    }
    let out = texavatars(&["eval", "--run", r, "--lpips-views", "0"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let plain = json(&run.join("eval_novel_view.json"));
    let out = texavatars(&["eval", "--run", r, "--scales", "0.5,1,2"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("trained at 1/2 of the dataset's resolution") && stdout.contains("40×48"), "{stdout}");
    let scaled = json(&report);
    let rows = scaled["rows"].as_array().unwrap();
    let sizes: Vec<(u64, u64)> =
        rows.iter().map(|r| (r["image"][0].as_u64().unwrap(), r["image"][1].as_u64().unwrap())).collect();
    assert_eq!(sizes, [(10, 12), (20, 24), (40, 48)]);
    assert_eq!(rows.iter().map(|r| r["downscale"].as_u64().unwrap()).collect::<Vec<_>>(), [4, 2, 1]);
    for (scale, (w, h)) in [("0.5", (10, 12)), ("1", (20, 24)), ("2", (40, 48))] {
        let png = image::open(run.join(format!("eval_novel_view_x{scale}.png"))).unwrap();
        assert_eq!((png.width(), png.height()), (2 * w, h), "render | truth at {scale}×");
    }
    assert_eq!(scaled["views"], plain["views"]);
    let (psnr, ssim) = (&rows[1]["psnr"]["mean"], &rows[1]["ssim"]["mean"]);
    let close = |a: &serde_json::Value, b: &serde_json::Value, tol: f64| {
        (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < tol
    };
    assert!(close(psnr, &plain["psnr"]["mean"], 1e-3), "1× PSNR {psnr} vs eval's {}", plain["psnr"]["mean"]);
    assert!(close(ssim, &plain["ssim"]["mean"], 1e-4), "1× SSIM {ssim} vs eval's {}", plain["ssim"]["mean"]);
    for r in rows {
        assert!(
            r["psnr"]["mean"].as_f64().unwrap().is_finite()
                && r["per_view"].as_array().unwrap().len() == plain["views"].as_u64().unwrap() as usize
        );
    }
}
