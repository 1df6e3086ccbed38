//! Radix sort benchmarks: key-value pairs/s at 10^5, 10^6, 10^7 and 2.5·10^7 with key_bits 32
//! and 16, the `sort-keys` scenes of shared/bench-scenes.md (1M and 4M pairs, 32- and 10-bit
//! keys), the same run's CPU baseline (`sort_unstable_by_key` on the same pairs) as a ratio,
//! and the cost of the (tile, depth) composition the splatting uses: a 32-bit depth sort plus a
//! stable 10-bit tile sort.
//!
//! `cargo bench -p texavatars-benches --bench radix_sort` → `target/bench/radix_sort.json`.

use engine::kernels::radix_sort::{passes, RadixSort};
use engine::{Buffer, Context, MemoryKind, SplitMix64};
use serde_json::{json, Value};
use texavatars_benches::{device_json, full_run, gpu_times, host_times, write_report, Stats};

/// `sort-keys` scene: SplitMix64 seeded with `0xC0FFEE ^ n`, `next_u64() as u32`.
fn scene_keys(n: usize, modulus: Option<u32>) -> Vec<u32> {
    let mut rng = SplitMix64::new(0xC0FFEE ^ n as u64);
    (0..n).map(|_| rng.next_u64() as u32).map(|k| modulus.map_or(k, |m| k % m)).collect()
}

struct Case {
    name: String,
    keys: Vec<u32>,
    key_bits: u32,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let full = full_run();
    let ctx = Context::headless()?;
    let sort = RadixSort::new(&ctx)?;
    let reps = if full { 5 } else { 1 };
    let mut cases = Vec::new();
    let sizes: &[usize] = if full { &[100_000, 1_000_000, 10_000_000, 25_000_000] } else { &[3000] };
    for &n in sizes {
        if n > sort.max_pairs() {
            println!("skipping n = {n}: over this device's {} pairs per binding", sort.max_pairs());
            continue;
        }
        for key_bits in [32, 16] {
            cases.push(Case { name: format!("random n={n} key_bits={key_bits}"), keys: scene_keys(n, None), key_bits });
        }
    }
    let scene_sizes: &[usize] = if full { &[1 << 20, 1 << 22] } else { &[4096] };
    for &n in scene_sizes {
        cases.push(Case { name: format!("sort-keys n={n} 32-bit"), keys: scene_keys(n, None), key_bits: 32 });
        cases.push(Case { name: format!("sort-keys n={n} 10-bit"), keys: scene_keys(n, Some(1024)), key_bits: 10 });
    }
    println!("device: {}", ctx.caps().device_name);
    println!(
        "{:<34} {:>7} {:>11} {:>11} {:>11} {:>13} {:>9}",
        "case", "passes", "median ms", "min ms", "max ms", "pairs/s", "vs CPU"
    );
    let mut results = Vec::new();
    for case in &cases {
        let n = case.keys.len();
        let values: Vec<u32> = (0..n as u32).collect();
        let keys_in = Buffer::from_slice(&ctx, &case.keys, MemoryKind::DeviceLocal, "bench keys")?;
        let values_in = Buffer::from_slice(&ctx, &values, MemoryKind::DeviceLocal, "bench values")?;
        let keys_out = Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "bench keys out")?;
        let values_out = Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "bench values out")?;
        let scratch = Buffer::<u32>::new(&ctx, sort.scratch_requirements(n), MemoryKind::DeviceLocal, "bench scratch")?;
        let gpu = Stats::of(&gpu_times(&ctx, 1, reps, |rec| {
            sort.record(rec, &keys_in, &values_in, &keys_out, &values_out, n, case.key_bits, &scratch);
        })?);
        let mask = if case.key_bits == 32 { u32::MAX } else { (1u32 << case.key_bits) - 1 };
        let pairs: Vec<(u32, u32)> = case.keys.iter().copied().zip(values.iter().copied()).collect();
        let cpu = Stats::of(&host_times(0, reps, || {
            let mut copy = pairs.clone();
            copy.sort_unstable_by_key(|&(k, _)| k & mask);
            std::hint::black_box(copy);
        }));
        let rate = n as f64 / (gpu.median * 1e-9);
        let ratio = cpu.median / gpu.median;
        println!(
            "{:<34} {:>7} {:>11.3} {:>11.3} {:>11.3} {:>13.3e} {:>8.2}x",
            case.name,
            passes(case.key_bits).len(),
            gpu.median / 1e6,
            gpu.min / 1e6,
            gpu.max / 1e6,
            rate,
            ratio
        );
        results.push(json!({
            "case": case.name, "n": n, "key_bits": case.key_bits, "passes": passes(case.key_bits).len(),
            "gpu_ms": gpu.json(1e-6), "pairs_per_s": rate,
            "cpu_sort_unstable_ms": cpu.json(1e-6), "speedup_vs_cpu": ratio,
        }));
    }
    // The splatting's (tile, depth) order: a full depth sort, then a stable 10-bit tile sort.
    let n = if full { 1_000_000 } else { 3000 };
    let depth_keys = scene_keys(n, None);
    let tile_keys = scene_keys(n, Some(1024));
    let values: Vec<u32> = (0..n as u32).collect();
    let buffers = [&depth_keys, &tile_keys, &values]
        .map(|d| Buffer::from_slice(&ctx, d, MemoryKind::DeviceLocal, "composition input"));
    let [depth_in, tile_in, values_in] = buffers;
    let (depth_in, tile_in, values_in) = (depth_in?, tile_in?, values_in?);
    let keys_out = Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "composition keys")?;
    let values_mid = Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "composition order")?;
    let values_out = Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "composition out")?;
    let scratch =
        Buffer::<u32>::new(&ctx, sort.scratch_requirements(n), MemoryKind::DeviceLocal, "composition scratch")?;
    let composed = Stats::of(&gpu_times(&ctx, 1, reps, |rec| {
        sort.record(rec, &depth_in, &values_in, &keys_out, &values_mid, n, 32, &scratch);
        sort.record(rec, &tile_in, &values_mid, &keys_out, &values_out, n, 10, &scratch);
    })?);
    // The alternative: one sort of the packed 64-bit key (tile << 32) | depth, 42 bits.
    let packed: Vec<u64> =
        tile_keys.iter().zip(&depth_keys).map(|(&t, &d)| (u64::from(t) << 32) | u64::from(d)).collect();
    let packed_in = Buffer::from_slice(&ctx, &packed, MemoryKind::DeviceLocal, "packed keys")?;
    let packed_out = Buffer::<u64>::new(&ctx, n, MemoryKind::DeviceLocal, "packed keys out")?;
    let wide_scratch =
        Buffer::<u32>::new(&ctx, sort.scratch_requirements_u64(n), MemoryKind::DeviceLocal, "packed scratch")?;
    let packed_time = Stats::of(&gpu_times(&ctx, 1, reps, |rec| {
        sort.record_u64(rec, &packed_in, &values_in, &packed_out, &values_out, n, 42, &wide_scratch);
    })?);
    println!(
        "(tile, depth) by depth sort + stable 10-bit tile sort, n = {n}: {:.3} ms (4 + 2 passes)",
        composed.median / 1e6
    );
    println!(
        "(tile, depth) by one 42-bit sort of a packed 64-bit key,   n = {n}: {:.3} ms (6 passes); two sorts / packed = {:.2}",
        packed_time.median / 1e6,
        composed.median / packed_time.median
    );
    let report: Value = json!({
        "bench": "radix_sort",
        "full_run": full,
        "device": device_json(&ctx),
        "cases": results,
        "composition_depth32_then_tile10": { "n": n, "gpu_ms": composed.json(1e-6) },
        "packed_u64_key_42_bits": { "n": n, "gpu_ms": packed_time.json(1e-6), "two_sorts_over_packed": composed.median / packed_time.median },
    });
    let path = write_report(if full { "radix_sort" } else { "radix_sort-smoke" }, &report)?;
    println!("report: {}", path.display());
    Ok(())
}
