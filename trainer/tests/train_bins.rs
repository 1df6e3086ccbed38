//! Binning capacity growth in the trainer (DESIGN §5 step 5, `SplatFrame::needs_growth/grow`):
//! intersections that overflow the bins are detected from the one word read back after the
//! submission, the bins grow, and the render is redone; and several iterations per submission.

mod common;

use texavatars::model::TrainConfig;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

/// Binning capacity growth: a trainer whose bins start far too small renders the same image
/// as one sized generously, after growing once (between submissions, as the trainer does).
#[test]
fn undersized_bins_grow_and_render_the_same_image() {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    let (f, c) = ds.views(&ds.splits.train)[0];
    let render = |per_gaussian: f32| {
        let mut cfg = TrainConfig::small();
        cfg.intersections_per_gaussian = per_gaussian;
        let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
        let image = t.render(&gpu, f, c).unwrap();
        (image, t.growths, t.pipeline.frame().bins.capacity())
    };
    let (small, grew, capacity) = render(0.01);
    let (large, none, _) = render(8.0);
    assert_eq!((grew, none), (1, 0), "the undersized bins should grow exactly once");
    assert!(capacity > 100, "grown capacity {capacity}");
    assert_eq!(small, large, "the grown render differs from the generously sized one");
}

/// Several iterations in one command buffer (one host wait) train like one per submission:
/// the recorder's barriers order each iteration's Adam step before the next one's decoders
/// (synchronization validation is on), and the losses agree to the bit (no float atomics).
#[test]
fn iterations_batched_into_one_submission_match_single_ones() {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    let cfg = TrainConfig::small();
    let run = |k: u32| {
        let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
        let mut losses = Vec::new();
        for _ in 0..2 {
            let s = if k == 1 {
                (0..3).map(|_| t.step(&gpu, true).unwrap()).last().unwrap()
            } else {
                t.steps(&gpu, 3, true).unwrap()
            };
            losses.push(s.unwrap().total());
        }
        assert_eq!(t.step, 6);
        losses
    };
    let (single, batched) = (run(1), run(3));
    assert!(
        single.iter().zip(&batched).all(|(a, b)| a.to_bits() == b.to_bits()),
        "losses after 3 and 6 steps: one per submission {single:?}, three per submission {batched:?}"
    );
}
