//! End to end on the built-in synthetic head (DESIGN §9 step 6), under the validation layer:
//! the `small` preset trains for a short run on a 64×64 dataset; the loss must fall by a
//! margin (measured: 0.116 → 0.019 over 150 iterations, asserted: below 0.35×), and the PSNR on the held-out camera must beat both the best constant-colour image
//! and the untrained model (the Gaussians start on the tracked mesh, so beating the constant
//! alone would not show that training did anything; measured 15.2 → 29.7 dB against 9.5 dB,
//! asserted: 10 dB over the constant, 8 dB over the untrained model). Also runs `texavatars::run::run` (the CLI
//! path) for a few iterations and checks what it writes.

mod common;

use texavatars::model::resident::ResidentData;
use texavatars::model::TrainConfig;
use texavatars::progress::Silent;
use texavatars::run::{run, RunOptions};
use texavatars::synth::SynthConfig;
use texavatars::train::eval::{constant_colour_psnr, eval_views};
use texavatars::train::trainer::psnr;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

const ITERATIONS: u32 = 150;

fn dataset(name: &str) -> std::path::PathBuf {
    let dir = common::scratch(name);
    let cfg = SynthConfig {
        width: 64,
        height: 64,
        train_frames: 6,
        free_frames: 2,
        seed: 3,
        ssaa: 2,
        texture_size: 256,
        ..SynthConfig::default()
    };
    texavatars::synth::generate(&cfg, &dir).expect("generate the dataset");
    dir
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn the_small_preset_learns_the_synthetic_head() {
    let dir = dataset("train-small");
    let ds = texavatars::dataset::load(&dir).unwrap();
    let gpu = gpu();
    let mut cfg = TrainConfig::small();
    cfg.iterations = ITERATIONS;
    let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    let (split, views) = eval_views(&ds, 6);
    assert_eq!(split, "novel_view");
    let eval = |t: &mut Trainer| -> f64 {
        mean(
            &views
                .iter()
                .map(|&(f, c)| psnr(f64::from(t.evaluate_view(&gpu, &ds, f, c).unwrap().mse)))
                .collect::<Vec<_>>(),
        )
    };
    let before = eval(&mut t);
    let started = std::time::Instant::now();
    let mut losses = Vec::new();
    for _ in 0..ITERATIONS {
        let s = t.step(&gpu, true).unwrap().unwrap();
        assert!(s.total().is_finite(), "non-finite loss at step {}: {s:?}", t.step);
        losses.push(s.total());
    }
    let seconds = started.elapsed().as_secs_f64();
    let after = eval(&mut t);
    let targets: Vec<Vec<f32>> =
        views.iter().map(|&(f, c)| ResidentData::target_image(&ds, f, c, 1).unwrap()).collect();
    let constant = constant_colour_psnr(&targets);
    let (start, end) = (mean(&losses[..15]), mean(&losses[losses.len() - 15..]));
    eprintln!(
        "{ITERATIONS} iterations in {seconds:.1} s ({:.0} ms/it, {:.0} % host wait); loss {start:.4} -> {end:.4}; held-out PSNR {before:.2} -> {after:.2} dB, constant colour {constant:.2} dB",
        1e3 * t.timing.per_iteration_s(),
        100.0 * t.timing.wait_share()
    );
    assert!(end < 0.35 * start, "the loss fell from {start} to {end} only");
    assert!(
        after > constant + 10.0,
        "held-out PSNR {after} dB is not clearly above the constant colour's {constant} dB"
    );
    assert!(after > before + 8.0, "held-out PSNR went from {before} to {after} dB only");
}

#[test]
fn train_writes_the_run_directory() {
    let dir = dataset("train-run");
    let out = common::scratch("train-run-out").join("run");
    let gpu = gpu();
    let mut config = TrainConfig::small();
    config.iterations = 4;
    let s = run(
        &gpu,
        &RunOptions {
            log_every: 2,
            max_eval_views: 2,
            checkpoint_every: 0,
            ..RunOptions::new(dir, &out, config.clone())
        },
        &mut Silent,
    )
    .unwrap()
    .finished();
    assert_eq!((s.iterations, s.eval_views, s.image), (4, 2, (64, 64)));
    assert!(s.gaussians > 0 && s.gaussians <= 64 * 64 && s.loss_start.is_finite() && s.eval_psnr.is_finite());
    let back = TrainConfig::load_over(&TrainConfig::paper(), &out.join("config.json")).unwrap();
    assert_eq!(back, config);
    let csv = std::fs::read_to_string(out.join("loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3, "header + iterations 1, 2, 4:\n{csv}");
    for (png, size) in [("loss_curve.png", None), ("final_render.png", Some((128, 64)))] {
        let img = image::open(out.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        if let Some((w, h)) = size {
            assert_eq!((img.width(), img.height()), (w, h), "{png}: render | ground truth");
        }
    }
    let profile = std::fs::read_to_string(out.join("profile.txt")).unwrap();
    for stage in
        ["decoders", "texel", "sample", "splat.rasterize", "loss", "backward.splat", "backward.decoders", "adam"]
    {
        assert!(profile.contains(stage), "profile lacks {stage}:\n{profile}");
    }
    assert!(s.novel_expression_psnr.is_some_and(f64::is_finite));
    let adam = s.stages.iter().find(|t| t.label == "adam").expect("the summary lists the Adam stage");
    assert!(adam.count == 4 && adam.mean_ms > 0.0 && adam.min_ms <= adam.mean_ms, "{adam:?}");
    let trace: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("trace.json")).unwrap()).unwrap();
    assert!(trace.to_string().contains("backward.splat"), "the trace lacks the iteration's scopes");
    assert!(out.join("summary.json").is_file());
}
