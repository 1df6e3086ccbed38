//! Binning capacity growth in the trainer (DESIGN §5 step 5, `SplatFrame::needs_growth/grow`):
//! intersections that overflow the bins are detected from the one word read back after the
//! submission, the bins grow, and the render is redone.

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
        (image, t.growths, t.pipeline.frame.bins.capacity())
    };
    let (small, grew, capacity) = render(0.01);
    let (large, none, _) = render(8.0);
    assert_eq!((grew, none), (1, 0), "the undersized bins should grow exactly once");
    assert!(capacity > 100, "grown capacity {capacity}");
    assert_eq!(small, large, "the grown render differs from the generously sized one");
}
