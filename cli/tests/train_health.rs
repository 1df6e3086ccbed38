//! Numerical health (validation layer on): a NaN injected into the background colour is found
//! in the `splat` stage of the iteration it breaks, with the parameter groups whose gradient it
//! poisons; a NaN injected into a parameter is reported as parameters already non-finite
//! entering the iteration (found by the GPU's count of non-finite gradient elements, on an
//! unlogged step: no loss is read back for it); through the CLI, a
//! fault in the first iteration after a checkpoint stops the run (exit 1) and leaves that
//! checkpoint as it was.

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
    assert!(matches!(e, texavatars::Error::NonFinite(_)), "not typed as a non-finite run: {e:?}");
    let e = e.to_string();
    eprintln!("{e}");
    assert!(e.starts_with("iteration 2: non-finite loss") && e.contains("stage splat (buffer"), "{e}");
    let groups: Vec<String> = t.model.stack.spec().groups.iter().map(|g| g.name.clone()).collect();
    assert!(
        groups.iter().any(|g| e.contains(&format!("group {g} (first in layer"))),
        "no gradient group named in {e} (groups {groups:?})"
    );
    assert_eq!(t.step, 1, "left at the state before the failing iteration");

    // A NaN parameter: the projection culls the Gaussians it poisons (the loss may stay
    // finite); the GPU's non-finite gradient count sees it on an unlogged step.
    let mut t = Trainer::new(&gpu, &ds, &cfg).unwrap();
    t.step(&gpu, false).unwrap();
    gpu.upload(&t.model.stack.params, 0, &[f32::NAN]).unwrap();
    let e = t.step(&gpu, false).unwrap_err().to_string();
    eprintln!("{e}");
    let first_layer = &t.model.stack.spec().layers[0].name;
    assert!(
        e.contains("parameters entering iteration 2 are already non-finite")
            && e.contains(&format!("first in layer {first_layer}: NaN")),
        "{e}"
    );
}

/// Through the CLI: a run resumed from a checkpoint whose configuration diverges (a decoder
/// learning rate of 1e30: the first resumed step throws the parameters to ±1e30, standing in
/// for any divergence after a checkpoint) stops with exit 1 at the next iteration, names the
/// stage, and leaves that checkpoint byte for byte as it was.
#[test]
fn a_fault_after_a_checkpoint_leaves_it_intact() {
    use texavatars::checkpoint::Checkpoint;
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let run = common::scratch("health-cli").join("run");
    let cli = |args: &[&str]| {
        let device = std::env::var("TEXAVATARS_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_texavatars"))
            .args(args)
            .env("TEXAVATARS_DEVICE", device)
            .env("TEXAVATARS_VALIDATION", "1")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(!stderr.contains("vulkan: ["), "validation message: {stderr}");
        (out.status.code(), stderr)
    };
    let r = run.to_str().unwrap();
    let (code, stderr) =
        cli(&["train", "--data", &data, "--out", r, "--preset", "small", "--iterations", "2", "--eval-views", "1"]);
    assert_eq!(code, Some(0), "{stderr}");
    let path = run.join("checkpoint.bin");
    let mut c = Checkpoint::read(&path).unwrap();
    c.meta["config"]["lr_decoders"] = serde_json::json!(1e30);
    std::fs::write(&path, c.encode()).unwrap();
    let before = std::fs::read(&path).unwrap();
    let (code, stderr) = cli(&["train", "--data", &data, "--out", r, "--resume", "--iterations", "5"]);
    assert_eq!(code, Some(1), "{stderr}");
    // Which buffer turns non-finite first depends on the kernels' arithmetic (decoders that fold
    // g/‖v‖ = 0 into their packed weights stay finite and the lift makes the first NaN): the
    // message must name a stage and a buffer in it, whichever they are.
    let named = stderr.split("the first non-finite value is in stage ").nth(1).unwrap_or("");
    let stage = named.split(' ').next().unwrap_or("");
    assert!(
        stderr.contains("iteration 4: non-finite loss")
            && ["decoders", "texel", "sample", "splat", "loss"].contains(&stage)
            && named.starts_with(&format!("{stage} (buffer \"")),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("the last good checkpoint, {} (iteration 2), is intact", path.display())),
        "{stderr}"
    );
    assert!(std::fs::read(&path).unwrap() == before, "the checkpoint changed");
}
