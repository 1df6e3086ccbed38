//! Benchmark harness: GPU-timestamp timing of recorded work, median/min/max statistics,
//! host-side baselines measured in the same run, and JSON reports.
//!
//! Every bench binary is `harness = false`. Under `cargo bench` (which passes `--bench`) it runs
//! the full sizes; under `cargo test` it runs a smoke pass at tiny sizes, so the suite keeps
//! benches compiling and working without spending minutes timing them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use engine::kernels::copy::Copy;
use engine::kernels::probe::FmaPeak;
use engine::{Buffer, Context, MemoryKind, Recorder, SplitMix64};
use serde_json::{json, Value};

/// True under `cargo bench`; false under `cargo test` (smoke mode).
pub fn full_run() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// Median, minimum, maximum and mean of a sample, in the sample's unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// Middle value (mean of the two middle values for even counts).
    pub median: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample count.
    pub count: usize,
}

impl Stats {
    /// Statistics of `samples` (must be non-empty).
    pub fn of(samples: &[f64]) -> Self {
        assert!(!samples.is_empty(), "no samples");
        let mut sorted = samples.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let median = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
        Self { median, min: sorted[0], max: sorted[n - 1], mean: sorted.iter().sum::<f64>() / n as f64, count: n }
    }

    /// As JSON, values scaled by `scale` (e.g. 1e-6 for ns → ms).
    pub fn json(&self, scale: f64) -> Value {
        json!({ "median": self.median * scale, "min": self.min * scale, "max": self.max * scale, "mean": self.mean * scale, "count": self.count })
    }
}

/// GPU nanoseconds of `body`, once per repetition, each in its own submission and timestamp
/// scope, after `warmup` untimed repetitions.
pub fn gpu_times(
    ctx: &Context,
    warmup: usize,
    reps: usize,
    mut body: impl FnMut(&mut Recorder),
) -> engine::Result<Vec<f64>> {
    let mut times = Vec::with_capacity(reps);
    for i in 0..warmup + reps {
        let mut rec = ctx.recorder()?;
        rec.scope("bench", &mut body);
        let scopes = ctx.submit(rec)?.wait()?;
        if i >= warmup {
            let scope = scopes.iter().find(|s| s.label.as_ref() == "bench").expect("bench scope timed");
            times.push(scope.end_ns - scope.start_ns);
        }
    }
    Ok(times)
}

/// Host nanoseconds of `body`, once per repetition.
pub fn host_times(warmup: usize, reps: usize, mut body: impl FnMut()) -> Vec<f64> {
    for _ in 0..warmup {
        body();
    }
    (0..reps)
        .map(|_| {
            let start = Instant::now();
            body();
            start.elapsed().as_nanos() as f64
        })
        .collect()
}

/// Host memory bandwidth in GB/s (bytes read + written per nanosecond) of copying `bytes`: the ceiling of a CPU
/// Vulkan driver such as lavapipe, measured in the same run as the kernels.
pub fn host_copy_bandwidth(bytes: usize, reps: usize) -> f64 {
    let src = vec![1u8; bytes];
    let mut dst = vec![0u8; bytes];
    let times = host_times(1, reps, || {
        dst.copy_from_slice(std::hint::black_box(&src));
        std::hint::black_box(&mut dst);
    });
    2.0 * bytes as f64 / Stats::of(&times).median
}

/// The device's achievable float32 rate in GFLOP/s, measured by the FMA probe in this run (a
/// CPU driver has no published peak; on a GPU it lands near the datasheet's non-tensor FP32
/// figure). Rounds double until one dispatch takes ≥ 20 ms, so launch overhead does not count.
pub fn measured_fma_peak_gflops(ctx: &Context) -> engine::Result<f64> {
    let cpu = ctx.caps().profile() == engine::DeviceProfile::Cpu;
    let invocations = if cpu { 1 << 14 } else { 1 << 22 };
    let sink = Buffer::<f32>::new(ctx, invocations, MemoryKind::DeviceLocal, "fma probe sink")?;
    let probe = FmaPeak::new(ctx)?;
    let mut rounds = 64;
    loop {
        let mut flop = 0;
        let times = gpu_times(ctx, 1, 3, |rec| flop = probe.record(rec, &sink, rounds))?;
        let best = Stats::of(&times).min;
        if best >= 20e6 || rounds >= 1 << 20 {
            return Ok(flop as f64 / best);
        }
        rounds *= 2;
    }
}

/// The device's copy bandwidth in GB/s (bytes read + written per nanosecond), measured in this
/// run by the copy kernel over `words` 32-bit words: the ceiling of memory-bound kernels (a
/// batch-1 linear layer streams its weights once per pass and does 2 FLOP per 4 bytes).
pub fn measured_copy_bandwidth(ctx: &Context, words: usize) -> engine::Result<f64> {
    let src = Buffer::<u32>::new(ctx, words, MemoryKind::DeviceLocal, "copy probe source")?;
    let dst = Buffer::<u32>::new(ctx, words, MemoryKind::DeviceLocal, "copy probe destination")?;
    let copy = Copy::new(ctx)?;
    let times = gpu_times(ctx, 1, 3, |rec| copy.record(rec, &src, 0, &dst, 0, words))?;
    Ok(2.0 * 4.0 * words as f64 / Stats::of(&times).min)
}

/// Where reports go: `$BENCH_OUT_DIR`, else `target/bench/` in the workspace.
pub fn report_dir() -> PathBuf {
    std::env::var_os("BENCH_OUT_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/bench"))
}

/// Writes `report` as pretty JSON to `<report_dir>/<name>.json` (temporary file, then rename).
pub fn write_report(name: &str, report: &Value) -> std::io::Result<PathBuf> {
    let dir = report_dir();
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("{name}.json"));
    let tmp = dir.join(format!("{name}.json.tmp"));
    std::fs::write(&tmp, serde_json::to_vec_pretty(report)?)?;
    std::fs::rename(&tmp, &path)?;
    Ok(path)
}

/// What the memory-bound benches (loss, texel) share: the run's mode, a headless context, the
/// timed repetitions and the host's copy bandwidth, measured first, that their GB/s are set against.
#[derive(Debug)]
pub struct TrafficRun {
    /// [`full_run`].
    pub full: bool,
    pub ctx: Context,
    /// Timed repetitions per measurement.
    pub reps: usize,
    /// [`host_copy_bandwidth`] of 64 MiB.
    pub host_gbps: f64,
}

impl TrafficRun {
    /// Opens the run, prints the device and the host's bandwidth, and gives the generator of the
    /// bench's inputs, seeded with `seed`.
    pub fn start(seed: u64) -> engine::Result<(Self, SplitMix64)> {
        let full = full_run();
        let ctx = Context::headless()?;
        let reps = if full { 10 } else { 1 };
        let host_gbps = host_copy_bandwidth(64 << 20, if full { 5 } else { 1 });
        println!("device: {}; host copy bandwidth {host_gbps:.2} GB/s", ctx.caps().device_name);
        Ok((Self { full, ctx, reps, host_gbps }, SplitMix64::new(seed)))
    }

    /// Writes the report of `bench` (`<bench>-smoke` in smoke mode) with its `kernels`' results
    /// and prints where.
    pub fn finish(&self, bench: &str, kernels: Vec<Value>) -> std::io::Result<()> {
        let report = json!({ "bench": bench, "full_run": self.full, "device": device_json(&self.ctx), "host_copy_gb_per_s": self.host_gbps, "kernels": kernels });
        let name = if self.full { bench.to_owned() } else { format!("{bench}-smoke") };
        let path = write_report(&name, &report)?;
        println!("report: {}", path.display());
        Ok(())
    }
}

/// A short description of the device for reports.
pub fn device_json(ctx: &Context) -> Value {
    let caps = ctx.caps();
    json!({
        "name": caps.device_name,
        "type": format!("{:?}", caps.device_type),
        "subgroup_size": caps.subgroup_size,
        "timestamp_period_ns": caps.timestamp_period_ns,
    })
}

#[cfg(test)]
mod tests {
    use super::Stats;

    #[test]
    fn stats_of_odd_and_even_samples() {
        let s = Stats::of(&[5.0, 1.0, 3.0]);
        assert_eq!((s.median, s.min, s.max, s.mean, s.count), (3.0, 1.0, 5.0, 3.0, 3));
        assert_eq!(Stats::of(&[4.0, 1.0, 2.0, 3.0]).median, 2.5);
    }
}
