//! `texavatars ablate` on the tiny dataset (validation layer on): the method and the asked-for
//! removals trained and evaluated, a removal the method does not have reported untrained, the
//! table, JSON and sheet written; a rerun keeps what is done, a longer one resumes and
//! re-evaluates, another configuration in the same directory and an unknown variant are refused.

mod common;

use common::{stderr, texavatars};
use std::path::Path;

fn study(out: &Path, extra: &[&str]) -> std::process::Output {
    let data = common::tiny_dataset().to_str().unwrap();
    let args = ["ablate", "--data", data, "--out", out.to_str().unwrap(), "--preset", "small"];
    let common_args = ["--variants", "no_global_uv,no_vgg", "--eval-views", "2", "--lpips-views", "0"];
    texavatars(&[&args[..], &common_args, extra].concat())
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn the_study_trains_tables_compares_and_resumes() {
    let dir = common::scratch("ablate");
    let out = dir.join("study");
    let o = texavatars(&["ablate", "--data", "x", "--out", out.to_str().unwrap(), "--variants", "method,no_uv"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("unknown variant \"no_uv\" (one of method, no_vgg, no_global_uv"), "{}", stderr(&o));
    assert!(!out.exists());

    let o = study(&out, &["--iterations", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8(o.stdout).unwrap();
    assert_eq!(std::fs::read_to_string(out.join("ablation.md")).unwrap(), table);
    assert!(table.contains("| Ours (method) | — | 0."), "{table}");
    assert!(table.contains("| w/o global UV (local-UV resampling) | — | 0."), "{table}");
    assert!(table.contains("| w/o VGG loss | not trained: the method has no VGG term here |"), "{table}");
    assert!(!out.join("no_vgg").exists(), "nothing trained for a removal of nothing");
    let j = json(&out.join("ablation.json"));
    let variants: Vec<&str> =
        j["variants"].as_array().unwrap().iter().map(|v| v["variant"].as_str().unwrap()).collect();
    assert_eq!(variants, ["method", "no_vgg", "no_global_uv"]);
    let method = &j["variants"][0]["splits"];
    assert_eq!((method[0]["split"].as_str(), method[0]["views"].as_u64()), (Some("novel_expression"), Some(2)));
    let local = json(&out.join("no_global_uv/config.json"));
    assert_eq!(
        (local["sampling"].as_str(), json(&out.join("method/config.json"))["sampling"].as_str()),
        (Some("local_uv"), Some("global_uv"))
    );
    // The sheet: ground truth and two variants across; down, the method's worst views (both
    // evaluated novel_expression ones, one novel_view), each with its zoom.
    let sheet = image::open(out.join("ablation.png")).unwrap();
    assert_eq!((sheet.width(), sheet.height()), (3 * 40, 2 * 3 * 48));
    assert_eq!(j["sheet"]["rows"].as_array().unwrap().len(), 6);

    // A rerun keeps every run and evaluation.
    let keep = ["method/checkpoint.bin", "no_global_uv/checkpoint.bin", "method/eval_novel_view.json"];
    let before: Vec<Vec<u8>> = keep.iter().map(|f| std::fs::read(out.join(f)).unwrap()).collect();
    let o = study(&out, &["--iterations", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let after: Vec<Vec<u8>> = keep.iter().map(|f| std::fs::read(out.join(f)).unwrap()).collect();
    assert!(before == after, "a rerun retrained or re-evaluated");

    // At other sizes: a scale past the data's resolution is refused before anything trains; asked
    // for on the finished study, the runs are kept and the held-out camera is evaluated at each
    // scale, a second table whose 1× is the first table's novel_view.
    let refused = dir.join("refused");
    let o = study(&refused, &["--iterations", "2", "--scales", "0.5,2"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("scale 2: 80×96 exceeds the dataset's 40×48 images"), "{}", stderr(&o));
    assert!(!refused.exists(), "the refused study wrote {}", refused.display());
    let o = study(&out, &["--iterations", "2", "--scales", "0.5,1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8(o.stdout).unwrap();
    assert!(table.contains("novel_view at other sizes") && table.contains("| 0.5× (20×24) | 1× (40×48) |"), "{table}");
    assert!(table.contains("| w/o global UV (local-UV resampling) | "), "{table}");
    let checkpoints = keep[..2].iter().map(|f| std::fs::read(out.join(f)).unwrap());
    assert!(checkpoints.eq(before[..2].iter().cloned()), "asking for scales retrained");
    let j = json(&out.join("ablation.json"));
    let method = &j["variants"][0];
    let (at_one, novel) = (method["scales"][1]["psnr"]["mean"].as_f64(), method["splits"][1]["psnr"]["mean"].as_f64());
    assert!((at_one.unwrap() - novel.unwrap()).abs() < 1e-3, "1×: {at_one:?}, novel_view: {novel:?}");
    assert_eq!(method["scales"][0]["views"], 2);
    assert!(out.join("no_global_uv/eval_novel_view_scales.json").is_file());

    // A longer study resumes each run and evaluates it again.
    let o = study(&out, &["--iterations", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for v in ["method", "no_global_uv"] {
        assert_eq!(json(&out.join(v).join("eval_novel_expression.json"))["iteration"], 3, "{v}");
    }

    // Another configuration in the same directory is refused, naming the run.
    let config = dir.join("other.json");
    std::fs::write(&config, r#"{"seed": 5}"#).unwrap();
    let o = study(&out, &["--iterations", "3", "--config", config.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("another configuration"), "{}", stderr(&o));
}
