//! Numerical health (validation layer on): a NaN injected into the background colour is found
//! in the `splat` stage of the iteration it breaks, with the parameter groups whose gradient it
//! poisons; a NaN injected into a parameter is reported as parameters already non-finite
//! entering the iteration (found by the gradient check of a logged step).

mod common;

use texavatars::model::TrainConfig;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

#[test]
fn a_nan_is_located_by_stage_and_group() {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let gpu = gpu();
    let cfg = TrainConfig::small();

    // A NaN background: every pixel of the render is NaN, so is the loss.
    let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    t.step(&gpu, false).unwrap();
    gpu.upload(&t.data.background, 0, &[f32::NAN; 3]).unwrap();
    let e = t.step(&gpu, false).unwrap_err();
    eprintln!("{e}");
    assert!(e.starts_with("iteration 2: non-finite loss") && e.contains("stage splat (buffer"), "{e}");
    let groups: Vec<String> = t.model.stack.spec().groups.iter().map(|g| g.name.clone()).collect();
    assert!(groups.iter().any(|g| e.contains(&format!("group {g} (first in layer"))), "no gradient group named in {e} (groups {groups:?})");
    assert_eq!(t.step, 1, "left at the state before the failing iteration");

    // A NaN parameter: the projection culls the Gaussians it poisons (the loss may stay
    // finite), the gradient check of a logged step sees it.
    let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    t.step(&gpu, false).unwrap();
    gpu.upload(&t.model.stack.params, 0, &[f32::NAN]).unwrap();
    let e = t.step(&gpu, true).unwrap_err();
    eprintln!("{e}");
    let first_layer = &t.model.stack.spec().layers[0].name;
    assert!(e.contains("parameters entering iteration 2 are already non-finite") && e.contains(&format!("first in layer {first_layer}: NaN")), "{e}");
}
