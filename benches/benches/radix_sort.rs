//! Radix sort benchmarks.
//!
//! 1. The `sort-keys` scenes of shared/bench-scenes.md (1M and 4M pairs × 32-bit keys, 1M × 10-bit;
//!    SplitMix64 seeded `0xC0FFEE ^ n`, values `0..n`): GPU timestamps and host wall time per
//!    submission (recorder, record, submit, wait), beside the other engine's quiet-machine figures
//!    (brush, host wall time per argsort on this machine kind) and the ratio brush ÷ ours. Every
//!    case's output is checked against the CPU reference once, so a fast wrong sort shows.
//! 2. Unless `RADIX_BENCH_SCENES_ONLY=1`: pairs/s at 10^5 … 2.5·10^7 with 32- and 16-bit keys
//!    against the same run's CPU baseline (`sort_unstable_by_key`), the effective bandwidth
//!    against host memcpy, and the (tile, depth) composition the splatting uses (a 32-bit depth
//!    sort plus a stable 10-bit tile sort) against one packed 64-bit sort.
//!
//! Repetitions: `RADIX_BENCH_REPS` (default 7 timed, after one warm-up). Absolute times move with
//! machine load; compare ratios from one run.
//!
//! `cargo bench -p texavatars-benches --bench radix_sort` → `target/bench/radix_sort.json`.

use std::time::Instant;

use engine::kernels::radix_sort::{passes, radix_sort_cpu, RadixSort, SortIo};
use engine::{Buffer, Context, MemoryKind, Recorder, SplitMix64};
use serde_json::{json, Value};
use texavatars_benches::{device_json, full_run, gpu_times, host_copy_bandwidth, host_times, write_report, Stats};

/// `sort-keys` scene: SplitMix64 seeded with `0xC0FFEE ^ n`, `next_u64() as u32`.
fn scene_keys(n: usize, modulus: Option<u32>) -> Vec<u32> {
    let mut rng = SplitMix64::new(0xC0FFEE ^ n as u64);
    (0..n).map(|_| rng.next_u64() as u32).map(|k| modulus.map_or(k, |m| k % m)).collect()
}

/// brush's quiet-machine argsort on this machine kind (bench-scenes.md), ms of host wall time.
const BRUSH_MS: [(usize, u32, f64); 3] = [(1 << 20, 32, 960.0), (1 << 22, 32, 3552.0), (1 << 20, 10, 377.0)];

/// GPU nanoseconds (timestamp scope) and host wall nanoseconds (recorder to fence) of `body`,
/// each repetition its own submission.
fn gpu_and_host_times(
    ctx: &Context,
    warmup: usize,
    reps: usize,
    mut body: impl FnMut(&mut Recorder),
) -> engine::Result<(Vec<f64>, Vec<f64>)> {
    let (mut gpu, mut host) = (Vec::with_capacity(reps), Vec::with_capacity(reps));
    for i in 0..warmup + reps {
        let start = Instant::now();
        let mut rec = ctx.recorder()?;
        rec.scope("bench", &mut body);
        let scopes = ctx.submit(rec)?.wait()?;
        let wall = start.elapsed().as_nanos() as f64;
        if i >= warmup {
            let scope = scopes.iter().find(|s| s.label.as_ref() == "bench").expect("bench scope timed");
            gpu.push(scope.end_ns - scope.start_ns);
            host.push(wall);
        }
    }
    Ok((gpu, host))
}

struct Pairs {
    keys_in: Buffer<u32>,
    values_in: Buffer<u32>,
    keys_out: Buffer<u32>,
    values_out: Buffer<u32>,
    scratch: Buffer<u32>,
}

impl Pairs {
    fn new(ctx: &Context, sort: &RadixSort, keys: &[u32]) -> engine::Result<Self> {
        let n = keys.len();
        let values: Vec<u32> = (0..n as u32).collect();
        Ok(Self {
            keys_in: Buffer::from_slice(ctx, keys, MemoryKind::DeviceLocal, "bench keys")?,
            values_in: Buffer::from_slice(ctx, &values, MemoryKind::DeviceLocal, "bench values")?,
            keys_out: Buffer::new(ctx, n, MemoryKind::DeviceLocal, "bench keys out")?,
            values_out: Buffer::new(ctx, n, MemoryKind::DeviceLocal, "bench values out")?,
            scratch: Buffer::new(ctx, sort.scratch_requirements(n), MemoryKind::DeviceLocal, "bench scratch")?,
        })
    }

    fn record(&self, rec: &mut Recorder, sort: &RadixSort, n: usize, key_bits: u32) {
        let io = SortIo::new(&self.keys_in, &self.values_in, &self.keys_out, &self.values_out);
        sort.record(rec, io, n, key_bits, &self.scratch);
    }

    /// Panics unless the last sort's output equals the stable CPU sort.
    fn check(&self, ctx: &Context, keys: &[u32], key_bits: u32, what: &str) -> engine::Result<()> {
        let mut rec = ctx.recorder()?;
        let k = rec.download(&self.keys_out)?;
        let v = rec.download(&self.values_out)?;
        ctx.submit(rec)?.wait()?;
        let values: Vec<u32> = (0..keys.len() as u32).collect();
        let (want_keys, want_values) = radix_sort_cpu(keys, &values, key_bits);
        assert!(
            k.read() == want_keys && v.read() == want_values,
            "{what}: the GPU sort differs from the CPU reference"
        );
        Ok(())
    }
}

fn reps_from_env(full: bool) -> usize {
    let default = if full { 7 } else { 1 };
    std::env::var("RADIX_BENCH_REPS").ok().and_then(|s| s.parse().ok()).filter(|&r| r > 0).unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let scenes_only = std::env::var("RADIX_BENCH_SCENES_ONLY").is_ok_and(|v| v == "1");
    let ctx = Context::headless()?;
    let sort = RadixSort::new(&ctx)?;
    let reps = reps_from_env(full);
    println!(
        "device: {} (subgroup size {}), {reps} timed repetitions",
        ctx.caps().device_name,
        ctx.caps().subgroup_size
    );

    println!("\nsort-keys (bench-scenes.md): ms per sort; brush = quiet-machine host wall time");
    println!(
        "{:<22} {:>6} {:>10} {:>10} {:>10} {:>10} {:>10} {:>9} {:>9}",
        "case", "passes", "gpu med", "gpu min", "host med", "host min", "brush", "vs brush", "target"
    );
    let mut scenes = Vec::new();
    for &(full_n, key_bits, brush_ms) in &BRUSH_MS {
        let n = if full { full_n } else { full_n >> 8 };
        let keys = scene_keys(n, (key_bits < 32).then_some(1 << key_bits));
        let pairs = Pairs::new(&ctx, &sort, &keys)?;
        let (gpu, host) = gpu_and_host_times(&ctx, 1, reps, |rec| pairs.record(rec, &sort, n, key_bits))?;
        let name = format!("n={n} {key_bits}-bit");
        pairs.check(&ctx, &keys, key_bits, &name)?;
        let (gpu, host) = (Stats::of(&gpu), Stats::of(&host));
        let ratio = brush_ms / (host.median / 1e6);
        println!(
            "{:<22} {:>6} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.0} {:>8.2}x {:>9}",
            name,
            passes(key_bits).len(),
            gpu.median / 1e6,
            gpu.min / 1e6,
            host.median / 1e6,
            host.min / 1e6,
            brush_ms,
            ratio,
            if full { format!("≤{:.0}", brush_ms / 4.0) } else { "smoke".into() }
        );
        scenes.push(json!({
            "case": format!("sort-keys {name}"), "n": n, "key_bits": key_bits, "passes": passes(key_bits).len(),
            "gpu_ms": gpu.json(1e-6), "host_wall_ms": host.json(1e-6),
            "brush_quiet_ms": if full { json!(brush_ms) } else { Value::Null },
            "brush_over_ours_host": if full { json!(ratio) } else { Value::Null },
        }));
    }

    let mut results = Vec::new();
    let mut composition = Value::Null;
    if !scenes_only {
        let copy_gbs = host_copy_bandwidth(64 << 20, 3);
        println!("\nthroughput (host memcpy {copy_gbs:.2} GB/s read + write in this run)");
        println!(
            "{:<26} {:>6} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8}",
            "case", "passes", "gpu med", "gpu min", "gpu max", "pairs/s", "GB/s", "vs CPU"
        );
        let sizes: &[usize] = if full { &[100_000, 1_000_000, 10_000_000, 25_000_000] } else { &[3000] };
        for &n in sizes {
            if n > sort.max_pairs() {
                println!("skipping n = {n}: over this device's {} pairs per binding", sort.max_pairs());
                continue;
            }
            let keys = scene_keys(n, None);
            let pairs = Pairs::new(&ctx, &sort, &keys)?;
            for key_bits in [32, 16] {
                let gpu = Stats::of(&gpu_times(&ctx, 1, reps, |rec| pairs.record(rec, &sort, n, key_bits))?);
                let mask = if key_bits == 32 { u32::MAX } else { (1u32 << key_bits) - 1 };
                let cpu_pairs: Vec<(u32, u32)> = keys.iter().copied().zip(0..n as u32).collect();
                let cpu = Stats::of(&host_times(0, reps, || {
                    let mut copy = cpu_pairs.clone();
                    copy.sort_unstable_by_key(|&(k, _)| k & mask);
                    std::hint::black_box(copy);
                }));
                let rate = n as f64 / (gpu.median * 1e-9);
                // Least traffic per pass: read keys twice (histogram, scatter) and values once,
                // write both once — 20 bytes a pair.
                let gbs = 20.0 * n as f64 * passes(key_bits).len() as f64 / gpu.median;
                let ratio = cpu.median / gpu.median;
                let name = format!("random n={n} bits={key_bits}");
                println!(
                    "{:<26} {:>6} {:>10.2} {:>10.2} {:>10.2} {:>12.3e} {:>8.2} {:>7.2}x",
                    name,
                    passes(key_bits).len(),
                    gpu.median / 1e6,
                    gpu.min / 1e6,
                    gpu.max / 1e6,
                    rate,
                    gbs,
                    ratio
                );
                results.push(json!({
                    "case": name, "n": n, "key_bits": key_bits, "passes": passes(key_bits).len(),
                    "gpu_ms": gpu.json(1e-6), "pairs_per_s": rate, "effective_gb_per_s": gbs,
                    "host_memcpy_gb_per_s": copy_gbs, "cpu_sort_unstable_ms": cpu.json(1e-6), "speedup_vs_cpu": ratio,
                }));
            }
        }
        composition = bench_composition(&ctx, &sort, full, reps)?;
    }

    let report: Value = json!({
        "bench": "radix_sort",
        "full_run": full,
        "repetitions": reps,
        "device": device_json(&ctx),
        "sort_keys": scenes,
        "cases": results,
        "composition": composition,
    });
    let path = write_report(if full { "radix_sort" } else { "radix_sort-smoke" }, &report)?;
    println!("report: {}", path.display());
    Ok(())
}

/// The splatting's (tile, depth) order two ways: a full depth sort then a stable 10-bit tile
/// sort, against one 42-bit sort of the packed 64-bit key `(tile << 32) | depth`.
fn bench_composition(ctx: &Context, sort: &RadixSort, full: bool, reps: usize) -> engine::Result<Value> {
    let n = if full { 1_000_000 } else { 3000 };
    let depth_keys = scene_keys(n, None);
    let tile_keys = scene_keys(n, Some(1024));
    let values: Vec<u32> = (0..n as u32).collect();
    let depth_in = Buffer::from_slice(ctx, &depth_keys, MemoryKind::DeviceLocal, "composition depths")?;
    let tile_in = Buffer::from_slice(ctx, &tile_keys, MemoryKind::DeviceLocal, "composition tiles")?;
    let values_in = Buffer::from_slice(ctx, &values, MemoryKind::DeviceLocal, "composition values")?;
    let keys_out = Buffer::<u32>::new(ctx, n, MemoryKind::DeviceLocal, "composition keys")?;
    let values_mid = Buffer::<u32>::new(ctx, n, MemoryKind::DeviceLocal, "composition order")?;
    let values_out = Buffer::<u32>::new(ctx, n, MemoryKind::DeviceLocal, "composition out")?;
    let scratch =
        Buffer::<u32>::new(ctx, sort.scratch_requirements(n), MemoryKind::DeviceLocal, "composition scratch")?;
    let composed = Stats::of(&gpu_times(ctx, 1, reps, |rec| {
        sort.record(rec, SortIo::new(&depth_in, &values_in, &keys_out, &values_mid), n, 32, &scratch);
        sort.record(rec, SortIo::new(&tile_in, &values_mid, &keys_out, &values_out), n, 10, &scratch);
    })?);
    let packed: Vec<u64> =
        tile_keys.iter().zip(&depth_keys).map(|(&t, &d)| (u64::from(t) << 32) | u64::from(d)).collect();
    let packed_in = Buffer::from_slice(ctx, &packed, MemoryKind::DeviceLocal, "packed keys")?;
    let packed_out = Buffer::<u64>::new(ctx, n, MemoryKind::DeviceLocal, "packed keys out")?;
    let wide_scratch =
        Buffer::<u32>::new(ctx, sort.scratch_requirements_u64(n), MemoryKind::DeviceLocal, "packed scratch")?;
    let packed_time = Stats::of(&gpu_times(ctx, 1, reps, |rec| {
        sort.record(rec, SortIo::new(&packed_in, &values_in, &packed_out, &values_out), n, 42, &wide_scratch);
    })?);
    let (depth_passes, tile_passes, packed_passes) = (passes(32).len(), passes(10).len(), passes(42).len());
    println!(
        "\n(tile, depth), n = {n}: depth sort + stable 10-bit tile sort {:.2} ms ({depth_passes} + {tile_passes} passes); \
         one packed 42-bit sort {:.2} ms ({packed_passes} passes); two sorts / packed = {:.2}",
        composed.median / 1e6,
        packed_time.median / 1e6,
        composed.median / packed_time.median
    );
    Ok(json!({
        "n": n,
        "depth32_then_tile10_gpu_ms": composed.json(1e-6),
        "packed_u64_42_bits_gpu_ms": packed_time.json(1e-6),
        "two_sorts_over_packed": composed.median / packed_time.median,
    }))
}
