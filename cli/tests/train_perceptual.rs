//! The VGG perceptual term inside the fused iteration (validation layer on), on a 128×128
//! synthetic dataset (the pyramid's smallest size):
//!
//! - the schedule: off before `vgg_start`, on from it (the stats carry its value only then,
//!   and the `loss.perceptual` scope runs only then);
//! - the image gradient with the term equals, to the bit, the one without it plus `λ_vgg ·` the
//!   standalone pyramid loss's gradient of the same render against the same target (added in
//!   place, as the fused iteration does), and its value equals
//!   the standalone value; the photometric values are unchanged and the total adds `λ·value`;
//! - the parameter gradient changes, and stays finite;
//! - refused up front: the term at images under 128², and missing VGG weights (through the CLI,
//!   naming the provisioning script, writing nothing).

mod common;

use engine::kernels::nn::layer::at;
use engine::kernels::perceptual::pyramid::PerceptualLoss;
use engine::kernels::perceptual::weights::VggWeights;
use engine::kernels::perceptual::{ImageGrad, ImagePair, LossOut};
use engine::{Buffer, MemoryKind};
use texavatars::model::resident::ResidentData;
use texavatars::model::TrainConfig;
use texavatars::synth::SynthConfig;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

fn dataset_128() -> std::path::PathBuf {
    let dir = common::scratch("perceptual-data");
    let cfg =
        SynthConfig { width: 128, height: 128, train_frames: 2, free_frames: 1, ssaa: 1, ..common::tiny_config() };
    texavatars::synth::generate(&cfg, &dir).unwrap();
    dir
}

fn config() -> TrainConfig {
    TrainConfig { vgg_weight: 0.05, vgg_start: Some(2), iterations: 4, ..TrainConfig::small() }
}

#[test]
fn the_perceptual_term_joins_the_fused_gradient_from_its_kick_in() {
    let data = dataset_128();
    let ds = texavatars::dataset::load(&data).unwrap();
    let gpu = gpu();
    let cfg = config();
    let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    let scope = |gpu: &engine::Context| gpu.profiler().stats_for("loss.perceptual").map_or(0, |s| s.count);
    let before = scope(&gpu);
    let first = t.step(&gpu, true).unwrap().unwrap();
    assert_eq!((first.perceptual, scope(&gpu) - before), (None, 0), "iteration 1 is before vgg_start = 2");

    // Gradients with and without the term at the same parameters.
    let view = 1;
    let off = t.loss_and_gradient(&gpu, view, false).unwrap();
    let d_off = gpu.download(t.pipeline.image_gradient()).unwrap();
    let g_off = gpu.download(t.model.stack.grads()).unwrap();
    let on = t.loss_and_gradient(&gpu, view, true).unwrap();
    let d_on = gpu.download(t.pipeline.image_gradient()).unwrap();
    let g_on = gpu.download(t.model.stack.grads()).unwrap();
    let image = gpu.download(&t.pipeline.frame().outputs.image).unwrap();

    // The standalone pyramid loss on the same render and target.
    let (f, c) = t.data.train_views[view];
    let target = ResidentData::target_image(&ds, f, c, cfg.downscale).unwrap();
    let shape = t.pipeline.image_shape();
    let (h, w) = (shape.height, shape.width);
    let loss = PerceptualLoss::new(&gpu, &VggWeights::load(&VggWeights::default_path()).unwrap()).unwrap();
    let scratch = loss.scratch(&gpu, h, w, true).unwrap();
    let buf = |v: &[f32], name: &str| Buffer::from_slice(&gpu, v, MemoryKind::DeviceLocal, name).unwrap();
    let (image_buf, target_buf) = (buf(&image[..shape.len()], "image"), buf(&target, "target"));
    // Added onto the photometric gradient at scale λ, as the fused iteration does: the same
    // kernels in the same order on the same inputs (no float atomics), so equal to the bit.
    let (value, grad) = (buf(&[0.0], "value"), buf(&d_off, "grad"));
    let mut rec = gpu.recorder().unwrap();
    let images = ImagePair::new(at(&image_buf, 0), at(&target_buf, 0), h, w);
    let d_image = ImageGrad { d_image: at(&grad, 0), scale: cfg.vgg_weight, accumulate: true };
    loss.record(&mut rec, images, &scratch, LossOut::new(at(&value, 0), Some(d_image)));
    gpu.submit(rec).unwrap().wait().unwrap();
    let (value, grad) = (gpu.download(&value).unwrap()[0], gpu.download(&grad).unwrap());

    let p = on.perceptual.expect("the term was asked for");
    assert!(p > 0.0 && p == value, "fused perceptual value {p}, standalone {value}");
    assert_eq!((on.photometric, off.perceptual), (off.photometric, None));
    let expected_total = off.total() + f64::from(cfg.vgg_weight) * f64::from(p);
    assert!((on.total() - expected_total).abs() <= 1e-6 * expected_total, "total {} vs {expected_total}", on.total());
    assert!(d_on == grad, "image gradient: the fused one differs from photometric + λ·standalone");
    let changed = d_on.iter().zip(&d_off).filter(|(a, b)| a != b).count();
    assert!(
        changed > shape.len() / 2,
        "the perceptual term changed only {changed} of {} image gradient elements",
        shape.len()
    );
    let len = t.model.len();
    assert!(g_on[..len].iter().all(|g| g.is_finite()));
    let changed = g_on[..len].iter().zip(&g_off[..len]).filter(|(a, b)| a != b).count();
    assert!(changed > len / 2, "the perceptual term changed only {changed} of {len} parameter gradients");

    // Iteration 2 of the loop has the term.
    let second = t.step(&gpu, true).unwrap().unwrap();
    assert!(second.perceptual.is_some_and(|v| v > 0.0), "{second:?}");
    assert_eq!(scope(&gpu) - before, 2, "one perceptual scope in the loop, one in the gradient check");
}

#[test]
fn the_perceptual_term_is_refused_up_front_when_it_cannot_run() {
    let gpu = gpu();
    let tiny = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let e = Trainer::new(&gpu, &tiny, &config()).unwrap_err().to_string();
    assert!(e.contains("at least 128×128") && e.contains("40×48") && e.contains("vgg_weight"), "{e}");

    let data = dataset_128();
    let dir = common::scratch("perceptual-cli");
    let config_file = dir.join("vgg.json");
    std::fs::write(&config_file, r#"{"vgg_weight": 0.01}"#).unwrap();
    let run = dir.join("run");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_texavatars"))
        .args([
            "train",
            "--data",
            data.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "--preset",
            "small",
            "--config",
            config_file.to_str().unwrap(),
            "--iterations",
            "2",
        ])
        .env("TEXAVATARS_DEVICE", std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into()))
        .env("TEXAVATARS_VGG16", dir.join("missing.safetensors"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("needs the VGG16 weights")
            && stderr.contains("missing.safetensors")
            && stderr.contains("provision_vgg16.sh"),
        "{stderr}"
    );
    assert!(!run.exists(), "a refused run wrote {}", run.display());
}
