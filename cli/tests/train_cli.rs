//! `texavatars train` and `texavatars config` through the public command line (validation
//! layer on, messages echoed to stderr and refused): a short run writes the run directory and
//! prints the summary line (and, with a budget of 0, streams its targets and says so); a bad preset or config file fails with a reason and exit code 1.

mod common;

use std::process::Command;

use common::texavatars;

#[test]
fn train_and_config_through_the_cli() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let dir = common::scratch("train-cli");
    let out = dir.join("run");
    let config = dir.join("cfg.json");
    std::fs::write(&config, r#"{"g": 48, "init": {"color": 0.4}}"#).unwrap();
    let run = texavatars(&common::train_args(
        &data,
        out.to_str().unwrap(),
        &["--config", config.to_str().unwrap(), "--iterations", "3", "--eval-views", "1"],
    ));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "train failed: {stderr}");
    assert!(!stderr.contains("vulkan: ["), "validation message: {stderr}");
    assert!(stderr.contains("3 iterations in") && stderr.contains("PSNR"), "no summary line: {stderr}");
    for file in
        ["config.json", "loss.csv", "loss_curve.png", "final_render.png", "profile.txt", "trace.json", "summary.json"]
    {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        (written["g"].as_u64(), written["model"]["r"].as_u64(), written["iterations"].as_u64()),
        (Some(48), Some(64), Some(3))
    );
    let summary = |run: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
    };
    assert!(stderr.contains("training targets: resident") && summary(&out)["targets"] == "resident", "{stderr}");
    // Over a budget of 0 the same run streams its targets, and says so.
    let streamed = dir.join("streamed");
    std::fs::write(&config, r#"{"resident_targets_mib": 0}"#).unwrap();
    let run = texavatars(&common::train_args(
        &data,
        streamed.to_str().unwrap(),
        &["--config", config.to_str().unwrap(), "--iterations", "2", "--eval-views", "1"],
    ));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success() && !stderr.contains("vulkan: ["), "{stderr}");
    assert!(stderr.contains("training targets: streamed") && summary(&streamed)["targets"] == "streamed", "{stderr}");
    std::fs::write(&config, r#"{"g": 48, "init": {"color": 0.4}}"#).unwrap();

    let printed = texavatars(&["config", "--preset", "small", "--config", config.to_str().unwrap()]);
    assert!(printed.status.success());
    let printed: serde_json::Value = serde_json::from_slice(&printed.stdout).unwrap();
    assert_eq!((printed["g"].as_u64(), printed["init"]["color"].as_f64()), (Some(48), Some(0.4)));

    let bad = texavatars(&["config", "--preset", "huge"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown preset"));
    std::fs::write(&config, r#"{"model": {"r": 100}}"#).unwrap();
    let bad = texavatars(&common::train_args(
        &data,
        dir.join("never").to_str().unwrap(),
        &["--config", config.to_str().unwrap()],
    ));
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("model.r = 100"), "{}", String::from_utf8_lossy(&bad.stderr));
    assert!(!dir.join("never").exists(), "a refused run must not create its directory");
}

/// A GPU that is not there is the device's fault, not the input's: its own exit code (3), and
/// the message says so.
#[test]
fn a_missing_device_exits_with_the_gpu_code() {
    let o = Command::new(env!("CARGO_BIN_EXE_texavatars"))
        .args(["selfcheck", "--iterations", "1"])
        .env("TEXAVATARS_DEVICE", "no-such-gpu")
        .output()
        .expect("running texavatars");
    let text = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{text}");
    assert!(text.contains("error (GPU): no usable Vulkan device: TEXAVATARS_DEVICE=no-such-gpu"), "{text}");
}

/// Every command that opens the device says a missing one is the GPU's fault (exit code 3), not
/// the input's: the engine's error reaches the exit code typed (`train`, `eval`, `render` and
/// `export` once flattened it into a string and exited 1, as for bad input).
#[test]
fn every_gpu_command_exits_with_the_gpu_code_without_a_device() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let dir = common::scratch("no-device");
    let run = dir.join("run");
    let run = run.to_str().unwrap();
    let ply = dir.join("frame.ply");
    let commands: [Vec<&str>; 5] = [
        common::train_args(&data, run, &["--iterations", "1"]),
        vec!["eval", "--run", run, "--data", &data],
        vec!["render", "--run", run, "--data", &data, "--out", run],
        vec!["export", "--run", run, "--data", &data, "--frame", "0", "--out", ply.to_str().unwrap()],
        vec!["profile", "--data", &data, "--iterations", "1", "--out", run],
    ];
    for args in commands {
        let o = Command::new(env!("CARGO_BIN_EXE_texavatars"))
            .args(&args)
            .env("TEXAVATARS_DEVICE", "no-such-gpu")
            .output()
            .expect("running texavatars");
        let text = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(3), "{}: {text}", args[0]);
        assert!(text.contains("error (GPU): no usable Vulkan device"), "{}: {text}", args[0]);
    }
    assert!(!ply.exists(), "a failed export must not leave a file");
}

/// `TEXAVATARS_DEVICE_PROFILE` reaches the CLI's context: `selfcheck` makes the choices it names
/// (on lavapipe, `gpu` runs the staged kernels GPUs run) and says which; another word is refused,
/// naming the variable.
#[test]
fn the_device_profile_override_reaches_the_cli() {
    let selfcheck = |profile: &str| {
        Command::new(env!("CARGO_BIN_EXE_texavatars"))
            .args(["selfcheck", "--iterations", "1"])
            .env("TEXAVATARS_DEVICE_PROFILE", profile)
            .output()
            .expect("running texavatars")
    };
    for (profile, shown) in [("gpu", "Gpu profile: Staged loads"), ("cpu", "Cpu profile: Fetch loads")] {
        let o = selfcheck(profile);
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
        assert!(text.contains(shown), "{profile}: {text}");
    }
    let refused = selfcheck("discrete");
    let text = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "a bad setting is bad input, not a GPU failure: {text}");
    assert!(text.contains("TEXAVATARS_DEVICE_PROFILE") && text.contains("\"discrete\""), "{text}");
}
