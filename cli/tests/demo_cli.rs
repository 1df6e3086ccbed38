//! `texavatars demo` through the public command line (validation layer on, messages refused),
//! at a small size: it generates the dataset, trains, evaluates, writes every promised file
//! and prints the metrics table; a second demo in the same directory reuses the dataset, and
//! one iteration is too few to clear the 8 dB bar, so it fails with the reason.

mod common;

use common::texavatars;

#[test]
fn demo_trains_evaluates_and_reports() {
    let dir = std::env::temp_dir().join(format!("texavatars-test-{}-demo", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.to_str().unwrap();
    let run = texavatars(&["demo", "--out", out, "--iterations", "60", "--size", "64"]);
    let (stdout, stderr) = (String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    assert!(run.status.success(), "demo failed: {stderr}");
    assert!(!stderr.contains("vulkan: ["), "validation message: {stderr}");
    for needle in [
        "novel view (held-out camera)",
        "novel expression (held-out frames)",
        "best constant colour",
        "above the constant colour",
        "novel_view at other sizes",
    ] {
        assert!(stdout.contains(needle), "table lacks {needle:?}: {stdout}");
    }
    for file in [
        "comparison.png",
        "demo.json",
        "data/dataset.json",
        "run/checkpoint.bin",
        "run/loss_curve.png",
        "run/final_render.png",
        "run/profile.txt",
        "run/trace.json",
        "run/eval_novel_view.json",
        "run/eval_novel_expression.json",
        "run/eval_novel_view_scales.json",
        "run/eval_novel_view_x2.png",
    ] {
        assert!(dir.join(file).is_file(), "{file} missing");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("demo.json")).unwrap()).unwrap();
    let (novel, constant) =
        (report["novel_view"]["psnr"]["mean"].as_f64().unwrap(), report["constant_psnr"].as_f64().unwrap());
    assert!(novel >= constant + 8.0, "novel view {novel} dB vs constant {constant} dB");
    // Trained at 1/2 of the 64² data: 0.5×, 1× and 2× (the data's own size); 4× would need
    // upsampled ground truth. 1× is the plain evaluation's render, so its PSNR is the same.
    let rows = report["novel_view_scales"]["rows"].as_array().unwrap();
    let scales: Vec<f64> = rows.iter().map(|r| r["scale"].as_f64().unwrap()).collect();
    assert_eq!(scales, [0.5, 1.0, 2.0]);
    assert_eq!(rows[2]["image"], serde_json::json!([64, 64]));
    let at_one = rows[1]["psnr"]["mean"].as_f64().unwrap();
    assert!((at_one - novel).abs() < 1e-3, "1×: {at_one} dB, eval: {novel} dB");
    // Ground truth | render | error, 32² each at --size 64, 4 + 4 rows.
    let sheet = image::open(dir.join("comparison.png")).unwrap();
    assert_eq!((sheet.width(), sheet.height()), (3 * 32 + 2 * 4, 8 * 32 + 7 * 4));

    let again = texavatars(&["demo", "--out", out, "--iterations", "1", "--size", "64"]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(stderr.contains("reusing the dataset"), "{stderr}");
    assert_eq!(again.status.code(), Some(1), "one iteration cleared the bar? {stderr}");
    assert!(stderr.contains("required 8 dB"), "{stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}
