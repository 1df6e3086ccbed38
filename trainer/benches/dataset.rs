//! Dataset benchmarks: generation time of the default synthetic dataset at 256² and
//! 550×802, and loader time and peak memory (measured in a fresh child process, so the
//! peak is the loader's alone). Prints one JSON object on stdout.
//!
//! `cargo bench -p texavatars --bench dataset [-- --quick] [-- --size WxH]` (`--quick`: 8
//! training frames; `--size`: only that size). Without `--bench` (i.e. under `cargo test
//! --all-targets`) it is a smoke run: 8 frames at 64².

use std::path::Path;
use std::time::Instant;
use texavatars::synth::{generate, SynthConfig};

fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// User + system CPU seconds of this process so far (robust to other load on the machine).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // USER_HZ is 100 on Linux.
    Some(ticks / 100.0)
}

fn dir_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let md = e.metadata().unwrap();
        total += if md.is_dir() { dir_bytes(&e.path()) } else { md.len() };
    }
    total
}

/// Child mode: load a dataset, report time and peak memory.
fn load_child(dir: &str) {
    let before = peak_rss_kib();
    let t = Instant::now();
    let ds = texavatars::dataset::load(dir).unwrap_or_else(|e| panic!("{e}"));
    let secs = t.elapsed().as_secs_f64();
    let image_bytes: usize = ds.frames.iter().flat_map(|f| f.images.values()).map(|i| i.rgb.len()).sum();
    println!(
        "{}",
        serde_json::json!({
            "load_s": secs,
            "peak_rss_mib": peak_rss_kib().map(|k| k as f64 / 1024.0),
            "rss_before_mib": before.map(|k| k as f64 / 1024.0),
            "decoded_image_mib": image_bytes as f64 / (1024.0 * 1024.0),
            "images": ds.frames.iter().map(|f| f.images.len()).sum::<usize>(),
        })
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--load-child") {
        load_child(&args[i + 1]);
        return;
    }
    // `cargo bench` passes --bench; under `cargo test --all-targets` this is a smoke run.
    let smoke = !args.iter().any(|a| a == "--bench");
    let quick = smoke || args.iter().any(|a| a == "--quick");
    let base = SynthConfig {
        train_frames: if quick { 8 } else { 40 },
        free_frames: if quick { 4 } else { 12 },
        ..SynthConfig::default()
    };
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut runs = Vec::new();
    let sizes: Vec<(u32, u32)> = match args.iter().position(|a| a == "--size") {
        Some(i) => {
            let (w, h) = args[i + 1].split_once('x').expect("--size WxH");
            vec![(w.parse().unwrap(), h.parse().unwrap())]
        }
        None if smoke => vec![(64, 64)],
        None => vec![(256, 256), (550, 802)],
    };
    for (w, h) in sizes {
        let config = SynthConfig { width: w, height: h, ..base.clone() };
        let dir = std::env::temp_dir().join(format!("texavatars-bench-{}-{w}x{h}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let t = Instant::now();
        let cpu0 = cpu_seconds();
        let summary = generate(&config, &dir).expect("generate");
        let gen_s = t.elapsed().as_secs_f64();
        let gen_cpu = cpu_seconds().zip(cpu0).map(|(a, b)| a - b);
        eprintln!("generated {w}x{h}: {} images in {gen_s:.1} s", summary.images);
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .arg("--load-child")
            .arg(&dir)
            .output()
            .expect("run loader child");
        assert!(out.status.success(), "loader child failed: {}", String::from_utf8_lossy(&out.stderr));
        let load: serde_json::Value = serde_json::from_slice(&out.stdout).expect("child JSON");
        runs.push(serde_json::json!({
            "width": w,
            "height": h,
            "cameras": 16,
            "frames": summary.frames,
            "images": summary.images,
            "ssaa": config.ssaa,
            "texture_size": config.texture_size,
            "generate_s": gen_s,
            "generate_cpu_s": gen_cpu,
            "generate_ms_per_image": 1000.0 * gen_s / summary.images as f64,
            "dataset_mib_on_disk": dir_bytes(&dir) as f64 / (1024.0 * 1024.0),
            "load": load,
        }));
        let _ = std::fs::remove_dir_all(&dir);
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "benchmark": "dataset",
            "threads": threads,
            "train_frames": base.train_frames,
            "free_frames": base.free_frames,
            "runs": runs,
        }))
        .unwrap()
    );
}
