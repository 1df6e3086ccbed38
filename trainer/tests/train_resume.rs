//! Checkpoint and resume of a [`Trainer`] (under the validation layer): N iterations straight
//! and N/2, checkpoint (written and read back as a file), a fresh trainer restored from it, N/2 more
//! end with the same parameters and Adam moments, bit for bit, as does a second straight run
//! (no kernel that training keeps sums with float atomics). Also: a grown bin capacity is
//! restored, and a checkpoint is refused against other data, naming the difference.

mod common;

use std::path::Path;

use texavatars::model::TrainConfig;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

const N: u32 = 8;

fn state(ctx: &engine::Context, t: &Trainer) -> [Vec<f32>; 3] {
    let len = t.model.len();
    [&t.model.stack.params, &t.model.m, &t.model.v].map(|b| ctx.download(b).unwrap()[..len].to_vec())
}

fn max_abs_diff(a: &[Vec<f32>; 3], b: &[Vec<f32>; 3]) -> [f64; 3] {
    [0, 1, 2].map(|k| a[k].iter().zip(&b[k]).map(|(x, y)| f64::from((x - y).abs())).fold(0.0, f64::max))
}

#[test]
fn resumed_training_matches_straight_training() {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    let cfg = TrainConfig::small();
    let straight = |gpu: &engine::Context| {
        let mut t = Trainer::new(gpu, &ds, &cfg).unwrap();
        for _ in 0..N {
            t.step(gpu, false).unwrap();
        }
        (state(gpu, &t), t.growths)
    };
    let (a, growths) = straight(&gpu);
    let (b, _) = straight(&gpu);

    let mut first = Trainer::new(&gpu, &ds, &cfg).unwrap();
    for _ in 0..N / 2 {
        first.step(&gpu, false).unwrap();
    }
    // Through the file: the way `train` writes it and `--resume` reads it (timed for docs/benchmarks.md).
    let t0 = std::time::Instant::now();
    let snapshot = first.snapshot(&gpu, &ds).unwrap();
    let t1 = std::time::Instant::now();
    let capacity = first.pipeline.bin_capacity();
    let file = common::scratch("resume").join("checkpoint.bin");
    texavatars::checkpoint::write_rotating(&file, &snapshot).unwrap();
    let t2 = std::time::Instant::now();
    drop(first);
    let (c, path, note) = texavatars::checkpoint::read_latest(&file).unwrap();
    let t3 = std::time::Instant::now();
    assert!(note.is_none());
    let path = path.as_path();
    eprintln!(
        "checkpoint of {} bytes: snapshot (GPU download) {:.0} ms, write {:.0} ms, read + verify {:.0} ms",
        std::fs::metadata(&file).unwrap().len(),
        1e3 * (t1 - t0).as_secs_f64(),
        1e3 * (t2 - t1).as_secs_f64(),
        1e3 * (t3 - t2).as_secs_f64()
    );
    assert_eq!(c.iteration, u64::from(N / 2));
    let mut resumed = Trainer::new(&gpu, &ds, &cfg).unwrap();
    resumed.restore(&gpu, &ds, &c, path).unwrap();
    assert_eq!((resumed.step, resumed.pipeline.bin_capacity()), (N / 2, capacity));
    for _ in 0..N / 2 {
        resumed.step(&gpu, false).unwrap();
    }
    let r = state(&gpu, &resumed);

    let bits =
        |s: &[Vec<f32>; 3]| s.iter().map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>()).collect::<Vec<_>>();
    eprintln!(
        "{N} iterations ({growths} bin growths): max |straight − resumed| params/m/v = {:?}; straight vs straight {:?}",
        max_abs_diff(&a, &r),
        max_abs_diff(&a, &b)
    );
    assert!(
        a[0] != Trainer::new(&gpu, &ds, &cfg).map(|t| state(&gpu, &t)[0].clone()).unwrap(),
        "training changed nothing: the comparison would be vacuous"
    );
    assert!(bits(&a) == bits(&b), "two straight runs differ");
    assert!(bits(&a) == bits(&r), "the resumed run differs from the straight one");
}

/// Bins too small at first grow in the first iteration; the grown capacity and the growth
/// count are restored.
#[test]
fn the_grown_bin_capacity_is_restored() {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    let cfg = TrainConfig { intersections_per_gaussian: 0.25, ..TrainConfig::small() };
    let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    let initial = t.pipeline.bin_capacity();
    t.step(&gpu, false).unwrap();
    let grown = t.pipeline.bin_capacity();
    assert!(t.growths == 1 && grown > initial, "the bins did not grow ({initial} -> {grown})");
    let c = t.snapshot(&gpu, &ds).unwrap();
    drop(t);
    let mut r = Trainer::new(&gpu, &ds, &cfg).unwrap();
    r.restore(&gpu, &ds, &c, Path::new("mem")).unwrap();
    assert_eq!((r.pipeline.bin_capacity(), r.growths), (grown, 1));
}

#[test]
fn a_checkpoint_is_refused_against_other_data() {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    let cfg = TrainConfig::small();
    let t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    let c = t.snapshot(&gpu, &ds).unwrap();
    drop(t);
    let path = Path::new("run/checkpoint.bin");
    let mut other = ds.clone();
    other.frames[1].expression[0] += 0.5;
    let mut t = Trainer::new(&gpu, &other, &cfg).unwrap();
    let e = t.restore(&gpu, &other, &c, path).unwrap_err().to_string();
    assert!(
        e.starts_with("run/checkpoint.bin: ") && e.contains("other data") && e.contains("frame codes, meshes"),
        "{e}"
    );
    let mut moved = ds.clone();
    moved.cameras[3].world_to_camera[0][3] += 0.01;
    let mut t = Trainer::new(&gpu, &moved, &cfg).unwrap();
    assert!(t.restore(&gpu, &moved, &c, path).unwrap_err().to_string().contains("cameras and background"));
    let mut fewer = ds.clone();
    fewer.splits.train.cameras.pop();
    let mut t = Trainer::new(&gpu, &fewer, &cfg).unwrap();
    let e = t.restore(&gpu, &fewer, &c, path).unwrap_err().to_string();
    assert!(e.contains("training views"), "{e}");
}

/// The ablation switches are part of what a checkpoint is: one trained with a variant is
/// refused by a configuration asking for another, naming both, even where the parameter count
/// is the same.
#[test]
fn a_checkpoint_is_refused_by_another_variant() {
    use texavatars::model::config::{Deformation, Sampling};
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    let local = TrainConfig { sampling: Sampling::LocalUv, ..TrainConfig::small() };
    let c = Trainer::new(&gpu, &ds, &local).unwrap().snapshot(&gpu, &ds).unwrap();
    let path = Path::new("run/checkpoint.bin");
    for other in [
        TrainConfig::small(),
        TrainConfig { deformation: Deformation::ScaledRotation, ..local.clone() },
        TrainConfig { emotion_code: false, ..local.clone() },
    ] {
        let mut t = Trainer::new(&gpu, &ds, &other).unwrap();
        let e = t.restore(&gpu, &ds, &c, path).unwrap_err().to_string();
        assert!(
            e.starts_with("run/checkpoint.bin: the checkpoint was trained with sampling = local_uv, deformation = jacobian, emotion_code = true; this configuration asks for "),
            "{e}"
        );
    }
    Trainer::new(&gpu, &ds, &local).unwrap().restore(&gpu, &ds, &c, path).unwrap();
}
