//! What the trainer refuses, each with a message naming the problem: cameras of different image sizes, a frame whose mesh has another vertex count
//! than the template, an empty train split, and a configuration the decoders cannot be built
//! with.

mod common;

use texavatars::model::TrainConfig;
use texavatars::train::Trainer;
use texavatars_tests::gpu;

fn refused(ds: &texavatars::dataset::Dataset, cfg: &TrainConfig) -> String {
    let gpu = gpu();
    match Trainer::new(&gpu, ds, cfg) {
        Ok(_) => panic!("the trainer accepted a bad input"),
        Err(e) => {
            // Typed: bad input, never mistaken for a failing device.
            assert!(!e.is_device(), "a bad input reported as a GPU failure: {e:?}");
            e.to_string()
        }
    }
}

#[test]
fn bad_inputs_are_refused_with_a_reason() {
    let ds = texavatars::dataset::load(common::tiny_dataset()).unwrap();
    let cfg = TrainConfig::small();

    let mut d = ds.clone();
    d.cameras[2].width += 16;
    let e = refused(&d, &cfg);
    assert!(e.contains(&d.cameras[2].id) && e.contains("one image size"), "{e}");

    let mut d = ds.clone();
    d.frames[1].vertices.pop();
    let e = refused(&d, &cfg);
    assert!(e.contains("vertices") && e.contains(&format!("frame {}", d.frames[1].timestep)), "{e}");

    let mut d = ds.clone();
    d.splits.train.timesteps.clear();
    let e = refused(&d, &cfg);
    assert!(e.contains("train split"), "{e}");

    let mut bad = cfg.clone();
    bad.model.geometry_widths.clear();
    let e = refused(&ds, &bad);
    assert!(e.contains("geometry_widths"), "{e}");
}
