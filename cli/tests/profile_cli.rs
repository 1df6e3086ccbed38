//! `texavatars profile` and `texavatars train --profile-every` on the tiny dataset (validation
//! layer on): profile.json has one row per scope with finite numbers, per-iteration stages
//! counted once per measured iteration and top-level shares summing to 100 %; trace.json is a
//! Chrome trace naming the main stages; profiling a trained run leaves its checkpoint as it
//! was; a training run's profile covers its last window only; bad arguments are refused.

mod common;

use common::texavatars;

use std::path::Path;
use std::process::Output;

use serde_json::Value;

fn ok(args: &[&str]) -> Output {
    let out = texavatars(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn label<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["labels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["label"] == name)
        .unwrap_or_else(|| panic!("no label {name:?} in {report}"))
}

/// The checks every profile.json passes: per-iteration stages counted `iterations` times,
/// finite non-negative numbers, top-level shares summing to 100 %, and a trace beside it.
fn check_report(dir: &Path, iterations: u64, first: u64) -> Value {
    let report = json(&dir.join("profile.json"));
    assert_eq!(report["iterations"].as_u64(), Some(iterations), "{report}");
    assert_eq!(
        (report["first_iteration"].as_u64(), report["last_iteration"].as_u64()),
        (Some(first), Some(first + iterations - 1)),
        "{report}"
    );
    assert!(report["device"].as_str().is_some_and(|d| !d.is_empty()));
    assert!(
        report["config"]["r"].as_u64() > Some(0) && report["config"]["image"].as_array().is_some_and(|i| i.len() == 2)
    );
    for stage in ["decoders", "backward.decoders", "backward.splat", "splat.rasterize", "loss", "adam"] {
        assert_eq!(label(&report, stage)["count"].as_u64(), Some(iterations), "{stage}");
        assert_eq!(label(&report, stage)["depth"].as_u64(), Some(0), "{stage}");
    }
    assert_eq!(label(&report, "splat.rasterize_backward")["parent"], "backward.splat");
    let labels = report["labels"].as_array().unwrap();
    for l in labels {
        for key in ["total_ms", "mean_ms", "min_ms", "max_ms", "ms_per_iteration", "share"] {
            let v = l[key].as_f64().unwrap_or_else(|| panic!("{key} of {l}"));
            assert!(v.is_finite() && v >= 0.0, "{key} of {l}");
        }
        assert!(l["min_ms"].as_f64() <= l["mean_ms"].as_f64() && l["mean_ms"].as_f64() <= l["max_ms"].as_f64(), "{l}");
    }
    let shares: f64 = labels.iter().filter(|l| l["depth"] == 0).map(|l| l["share"].as_f64().unwrap()).sum();
    assert!((shares - 100.0).abs() < 1e-6, "top-level shares sum to {shares}");
    let gpu: f64 = labels.iter().filter(|l| l["depth"] == 0).map(|l| l["ms_per_iteration"].as_f64().unwrap()).sum();
    assert!((gpu - report["gpu_ms_per_iteration"].as_f64().unwrap()).abs() < 1e-6 * gpu.max(1.0));
    let host = &report["host"];
    assert!(
        host["ms_per_iteration"].as_f64() > Some(0.0) && host["iterations_per_second"].as_f64() > Some(0.0),
        "{host}"
    );
    assert!((0.0..=1.0).contains(&host["wait_share"].as_f64().unwrap()), "{host}");

    let trace = json(&dir.join("trace.json"));
    let events = trace["traceEvents"].as_array().unwrap();
    assert!(events.iter().all(|e| e["ph"] == "X" && e["ts"].as_f64().is_some() && e["dur"].as_f64().is_some()));
    for stage in ["decoders", "splat.rasterize", "backward.splat", "adam"] {
        let n = events.iter().filter(|e| e["name"] == stage).count() as u64;
        assert_eq!(n, iterations, "{stage} events in trace.json");
    }
    let table = std::fs::read_to_string(dir.join("profile.txt")).unwrap();
    assert!(
        table.contains("share %") && table.contains("\n  splat.rasterize_backward") && table.contains("it/s"),
        "{table}"
    );
    report
}

#[test]
fn profile_a_fresh_model_from_data() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let out = common::scratch("profile-data").join("prof");
    let o = out.to_str().unwrap();
    let run = ok(&["profile", "--data", &data, "--preset", "small", "--iterations", "2", "--warmup", "1", "--out", o]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    eprintln!("{stdout}");
    assert!(stdout.contains("GPU profile of iterations 2..=3 (2 measured, after 1 warm-up)"), "{stdout}");
    assert_eq!(stdout, std::fs::read_to_string(out.join("profile.txt")).unwrap(), "stdout is the written table");
    let report = check_report(&out, 2, 2);
    assert_eq!((report["config"]["r"].as_u64(), report["warmup"].as_u64()), (Some(64), Some(1)));
    assert_eq!(common::files(&out).len(), 3, "profile.txt, profile.json and trace.json only");
}

#[test]
fn train_profile_every_then_profile_the_run() {
    let data = common::tiny_dataset().to_str().unwrap().to_string();
    let run = common::scratch("profile-run").join("run");
    let r = run.to_str().unwrap();
    ok(&common::train_args(&data, r, &["--iterations", "4", "--profile-every", "2", "--eval-views", "2"]));
    // The last window, iterations 3..=4, and nothing of the end-of-run evaluation.
    check_report(&run, 2, 3);
    assert_eq!(json(&run.join("profile.json"))["warmup"].as_u64(), Some(0));
    // The summary still covers the whole run.
    let summary = json(&run.join("summary.json"));
    let adam = summary["stages"].as_array().unwrap().iter().find(|s| s["label"] == "adam").unwrap();
    assert_eq!(adam["count"].as_u64(), Some(4), "{summary}");

    let before: Vec<(std::path::PathBuf, Vec<u8>)> = common::files(&run)
        .into_iter()
        .map(|f| {
            let b = std::fs::read(run.join(&f)).unwrap();
            (f, b)
        })
        .collect();
    ok(&["profile", "--run", r, "--iterations", "2", "--warmup", "0"]);
    // Restored at the checkpoint's step 4: the measured iterations are 5 and 6.
    check_report(&run.join("profile"), 2, 5);
    for (f, bytes) in &before {
        assert!(std::fs::read(run.join(f)).unwrap() == *bytes, "{} changed", f.display());
    }
    let added: Vec<String> = common::files(&run)
        .iter()
        .filter(|f| !before.iter().any(|(b, _)| b == *f))
        .map(|f| f.display().to_string())
        .collect();
    assert_eq!(added, ["profile/profile.json", "profile/profile.txt", "profile/trace.json"]);
}

#[test]
fn bad_arguments_are_refused_clearly() {
    let dir = common::scratch("profile-bad");
    let d = dir.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (&["profile", "--run", d, "--data", d], "cannot be used with"),
        (&["profile"], "--run <RUN>|--data <DATA>"),
        (&["profile", "--data", d, "--iterations", "0"], "at least 1"),
        (&["profile", "--run", d, "--preset", "small"], "cannot be used with"),
        (&["profile", "--run", d], "no checkpoint"),
    ];
    for (args, message) in cases {
        let out = texavatars(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(message), "{args:?}: {stderr}");
    }
    assert!(common::files(&dir).is_empty(), "a refused profile writes nothing");
    let help = String::from_utf8_lossy(&ok(&["profile", "--help"]).stdout).to_string();
    assert!(
        ["--warmup", "share", "trace.json", "ui.perfetto.dev", "RUN/profile"].iter().all(|w| help.contains(w)),
        "{help}"
    );
    let help = String::from_utf8_lossy(&ok(&["train", "--help"]).stdout).to_string();
    assert!(help.contains("--profile-every"), "{help}");
}
