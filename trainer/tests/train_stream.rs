//! Streamed training targets (`resident_targets_mib = 0`, under the validation layer) against
//! resident ones, on the tiny dataset loaded without its pixels (the streamed run decodes
//! from the files, as `train` does):
//!
//! - with 1 and 2 iterations per submission, every slot holds, byte for byte, the resident
//!   target of the view the trainer picked, and 4 iterations end with the resident run's
//!   parameters and Adam moments, bit for bit (as two resident runs do, `train_resume.rs`);
//! - a streamed run checkpointed at 2 and resumed to 4 ends where a straight one does;
//! - `loss_and_gradient` on any view, and the NaN diagnosis (which re-runs the first
//!   iteration of the failed submission on the target still in its slot), work streamed, and
//!   training goes on in step afterwards;
//! - an image corrupted or deleted after loading stops the iteration that needs it with an
//!   error naming the view and the file.

mod common;

use engine::{Context, SplitMix64};
use texavatars::dataset::{Dataset, LoadOptions};
use texavatars::model::targets::draw_view;
use texavatars::model::TrainConfig;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

const N: u32 = 4;

fn state(ctx: &Context, t: &Trainer) -> [Vec<f32>; 3] {
    let len = t.model.len();
    [&t.model.stack.params, &t.model.m, &t.model.v].map(|b| ctx.download(b).unwrap()[..len].to_vec())
}

fn max_abs_diff(a: &[Vec<f32>; 3], b: &[Vec<f32>; 3]) -> [f64; 3] {
    [0, 1, 2].map(|k| a[k].iter().zip(&b[k]).map(|(x, y)| f64::from((x - y).abs())).fold(0.0, f64::max))
}

/// Bit for bit equal to the resident run `a` (which a second resident run `b` equals too).
fn assert_same_training(a: &[Vec<f32>; 3], b: &[Vec<f32>; 3], other: &[Vec<f32>; 3], what: &str) {
    let bits = |s: &[Vec<f32>; 3]| s.iter().flat_map(|v| v.iter().map(|x| x.to_bits())).collect::<Vec<u32>>();
    eprintln!("{what}: max |resident − other| params/m/v = {:?}", max_abs_diff(a, other));
    assert!(bits(a) == bits(b), "{what}: two resident runs differ");
    assert!(bits(a) == bits(other), "{what}: differs from the resident run");
}

fn without_pixels(dir: &std::path::Path) -> Dataset {
    texavatars::dataset::load_with(dir, &LoadOptions { keep_images: false, threads: 0 }).unwrap()
}

fn streamed(cfg: &TrainConfig) -> TrainConfig {
    TrainConfig { resident_targets_mib: 0, ..cfg.clone() }
}

#[test]
fn streamed_training_matches_resident_training() {
    let resident_ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let stream_ds = without_pixels(common::tiny_dataset());
    let gpu = gpu();
    for k in [1, 2] {
        let cfg = TrainConfig { iterations_per_submit: k, ..TrainConfig::small() };
        let run = |ds: &Dataset, cfg: &TrainConfig| {
            let mut t = Trainer::new(&gpu, ds, cfg).unwrap();
            for _ in 0..N / k {
                t.steps(&gpu, k, false).unwrap();
            }
            t
        };
        let (a, b) = (run(&resident_ds, &cfg), run(&resident_ds, &cfg));
        assert_eq!(a.data.targets.mode(), "resident");
        let mut s = Trainer::new(&gpu, &stream_ds, &streamed(&cfg)).unwrap();
        assert_eq!(s.data.targets.mode(), "streamed");
        let mut rng = SplitMix64::new(cfg.seed);
        for _ in 0..N / k {
            s.steps(&gpu, k, false).unwrap();
            for slot in 0..k as usize {
                let view = draw_view(&mut rng, s.data.train_views.len());
                let (want, got) = (
                    gpu.download(a.data.targets.target_for(view, 0)).unwrap(),
                    gpu.download(s.data.targets.target_for(view, slot)).unwrap(),
                );
                assert!(want == got, "k = {k}, slot {slot}: not the resident target of view {view}");
            }
        }
        assert_same_training(
            &state(&gpu, &a),
            &state(&gpu, &b),
            &state(&gpu, &s),
            &format!("streamed, {k} per submission"),
        );
    }
}

#[test]
fn a_streamed_run_resumes_exactly() {
    let ds = without_pixels(common::tiny_dataset());
    let gpu = gpu();
    let cfg = streamed(&TrainConfig::small());
    let straight = || {
        let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
        for _ in 0..N {
            t.step(&gpu, false).unwrap();
        }
        state(&gpu, &t)
    };
    let (a, b) = (straight(), straight());
    let mut first = Trainer::new(&gpu, &ds, &cfg).unwrap();
    for _ in 0..N / 2 {
        first.step(&gpu, false).unwrap();
    }
    let c = first.snapshot(&gpu, &ds).unwrap();
    drop(first);
    let mut resumed = Trainer::new(&gpu, &ds, &cfg).unwrap();
    // Its prefetcher has decoded ahead from iteration 1; the restore moves it to iteration 3.
    resumed.restore(&gpu, &ds, &c, std::path::Path::new("mem")).unwrap();
    for _ in 0..N / 2 {
        resumed.step(&gpu, false).unwrap();
    }
    assert_same_training(&a, &b, &state(&gpu, &resumed), "streamed, resumed at 2");
}

#[test]
fn loss_and_gradient_and_the_nan_diagnosis_work_streamed() {
    let resident_ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let ds = without_pixels(common::tiny_dataset());
    let gpu = gpu();
    let cfg = TrainConfig { iterations_per_submit: 2, ..TrainConfig::small() };
    let mut r = Trainer::new(&gpu, &resident_ds, &cfg).unwrap();
    let mut s = Trainer::new(&gpu, &ds, &streamed(&cfg)).unwrap();
    // Outside the view sequence, and the sequence stays in step afterwards.
    let view = s.data.train_views.len() - 1;
    assert_eq!(
        r.loss_and_gradient(&gpu, view, false).unwrap().photometric,
        s.loss_and_gradient(&gpu, view, false).unwrap().photometric
    );

    let background = gpu.download(&s.data.background).unwrap();
    s.steps(&gpu, 2, false).unwrap();
    gpu.upload(&s.data.background, 0, &[f32::NAN; 3]).unwrap();
    let e = s.steps(&gpu, 2, false).unwrap_err().to_string();
    assert!(
        e.starts_with("iterations 3..=4 (one submission): non-finite loss") && e.contains("stage splat (buffer"),
        "{e}"
    );
    assert_eq!(s.step, 2);
    gpu.upload(&s.data.background, 0, &background).unwrap();
    s.steps(&gpu, 2, false).unwrap();
    let mut rng = SplitMix64::new(cfg.seed);
    let views: Vec<usize> = (0..6).map(|_| draw_view(&mut rng, s.data.train_views.len())).collect();
    for slot in 0..2 {
        let want = gpu.download(r.data.targets.target_for(views[4 + slot], 0)).unwrap();
        assert!(
            gpu.download(s.data.targets.target_for(0, slot)).unwrap() == want,
            "slot {slot} after the diagnosis: not view {}",
            views[4 + slot]
        );
    }
}

#[test]
fn a_broken_image_while_streaming_names_the_file() {
    for (what, expect) in [("corrupt", "Format error"), ("missing", "No such file")] {
        let dir = common::scratch(&format!("stream-{what}"));
        common::copy_dir(common::tiny_dataset(), &dir);
        let ds = without_pixels(&dir);
        let gpu = gpu();
        let mut t = Trainer::new(&gpu, &ds, &streamed(&TrainConfig::small())).unwrap();
        t.step(&gpu, false).unwrap();
        for &(f, c) in &t.data.train_views {
            let path = dir.join(&ds.frames[f].images[&ds.cameras[c].id].path);
            match what {
                "corrupt" => std::fs::write(&path, b"not a png").unwrap(),
                _ => drop(std::fs::remove_file(&path)),
            }
        }
        // Views decoded before the damage are still queued (at most the queue and one more).
        let mut rng = SplitMix64::new(TrainConfig::small().seed);
        draw_view(&mut rng, t.data.train_views.len());
        let e = (2..12).find_map(|i| {
            let view = draw_view(&mut rng, t.data.train_views.len());
            t.step(&gpu, false).err().map(|e| (i, view, e.to_string()))
        });
        let (i, view, e) = e.unwrap_or_else(|| panic!("{what}: 10 more iterations ran on damaged images"));
        let (f, c) = t.data.train_views[view];
        let (fr, cam) = (&ds.frames[f], &ds.cameras[c]);
        let path = dir.join(&fr.images[&cam.id].path);
        let head = format!("iteration {i}: training view t{} {}: {}: ", fr.timestep, cam.id, path.display());
        eprintln!("{e}");
        assert!(e.starts_with(&head) && e.contains(expect), "{what}: {e}\n(expected {head}…{expect}…)");
        assert_eq!(t.step, i - 1, "{what}: nothing ran");
    }
}
