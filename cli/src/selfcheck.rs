//! Self-check: list the Vulkan devices, run every engine kernel against its CPU reference at
//! sizes that cross workgroup, block and level boundaries, and print the GPU profile table.
//!
//! It is `scripts/main.sh selfcheck` (docs/cli.md): a newcomer learns in one command
//! whether the driver, the shaders and the engine work on their machine.

use std::path::PathBuf;
use std::time::Instant;

use engine::kernels::copy::{copy_cpu, Copy};
use engine::kernels::fill::{fill_cpu, Fill};
use engine::kernels::radix_sort::{radix_sort_cpu, RadixSort, SortIo};
use engine::kernels::scan::{exclusive_scan_cpu, ExclusiveScan};
use engine::{Buffer, Context, MemoryKind, Recorder};

/// What the self-check does beyond the defaults.
#[derive(Debug, Clone)]
pub struct SelfcheckOptions {
    /// Repetitions per kernel and size (the profile aggregates them).
    pub iterations: u32,
    /// Write the Chrome/Perfetto trace JSON here.
    pub trace: Option<PathBuf>,
}

impl Default for SelfcheckOptions {
    fn default() -> Self {
        Self { iterations: 5, trace: None }
    }
}

fn gpu<T>(result: engine::Result<T>) -> texavatars::Result<T> {
    Ok(result?)
}

/// Runs the self-check; an error names the kernel and size that disagreed with its reference.
pub fn run_with(options: &SelfcheckOptions) -> texavatars::Result<()> {
    let started = Instant::now();
    let ctx = gpu(Context::headless())?;
    println!("Vulkan devices:");
    for name in ctx.device_list() {
        println!("  {name}");
    }
    let caps = ctx.caps();
    println!(
        "using \"{}\" ({:?}, {:?} profile: {:?} loads), subgroup size {}, timestamp period {:.2} ns",
        caps.device_name,
        caps.device_type,
        caps.profile(),
        caps.load_path(),
        caps.subgroup_size,
        caps.timestamp_period_ns
    );
    let fill = gpu(Fill::new(&ctx))?;
    let copy = gpu(Copy::new(&ctx))?;
    let scan = gpu(ExclusiveScan::new(&ctx))?;
    let sort = gpu(RadixSort::new(&ctx))?;
    let mut rng = engine::SplitMix64::new(0x5E1F);
    let mut checks = 0;
    for n in [0usize, 1, 257, 100_000, 1_000_000, 5_000_000] {
        let data: Vec<u32> = (0..n).map(|_| rng.next_u32() % 1024).collect();
        let src = gpu(Buffer::from_slice(&ctx, &data, MemoryKind::DeviceLocal, "selfcheck data"))?;
        let dst = gpu(Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "selfcheck out"))?;
        let total = gpu(Buffer::<u32>::new(&ctx, 1, MemoryKind::DeviceLocal, "selfcheck total"))?;
        let scratch =
            gpu(Buffer::<u32>::new(&ctx, scan.scratch_requirements(n), MemoryKind::DeviceLocal, "selfcheck scratch"))?;
        let keys: Vec<u32> = (0..n).map(|_| rng.next_u32()).collect();
        let order: Vec<u32> = (0..n as u32).collect();
        let keys_in = gpu(Buffer::from_slice(&ctx, &keys, MemoryKind::DeviceLocal, "selfcheck keys"))?;
        let values_in = gpu(Buffer::from_slice(&ctx, &order, MemoryKind::DeviceLocal, "selfcheck values"))?;
        let keys_out = gpu(Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "selfcheck sorted keys"))?;
        let values_out = gpu(Buffer::<u32>::new(&ctx, n, MemoryKind::DeviceLocal, "selfcheck sorted values"))?;
        let sort_scratch = gpu(Buffer::<u32>::new(
            &ctx,
            sort.scratch_requirements(n),
            MemoryKind::DeviceLocal,
            "selfcheck sort scratch",
        ))?;
        let (want_keys, want_values) = radix_sort_cpu(&keys, &order, 32);
        for _ in 0..options.iterations {
            let mut rec: Recorder = gpu(ctx.recorder())?;
            rec.scope(format!("fill n={n}"), |rec| fill.record(rec, &dst, 0, n, 0xF111));
            let filled = gpu(rec.download(&dst))?;
            rec.scope(format!("copy n={n}"), |rec| copy.record(rec, &src, 0, &dst, 0, n));
            let copied = gpu(rec.download(&dst))?;
            rec.scope(format!("scan n={n}"), |rec| scan.record(rec, &src, &dst, n, Some(total.whole()), &scratch));
            let scanned = gpu(rec.download(&dst))?;
            let total_back = gpu(rec.download(&total))?;
            rec.scope(format!("radix sort n={n}"), |rec| {
                sort.record(rec, SortIo::new(&keys_in, &values_in, &keys_out, &values_out), n, 32, &sort_scratch);
            });
            let sorted_keys = gpu(rec.download(&keys_out))?;
            let sorted_values = gpu(rec.download(&values_out))?;
            gpu(gpu(ctx.submit(rec))?.wait())?;

            let mut expected = vec![0u32; n];
            fill_cpu(&mut expected, 0, n, 0xF111);
            if filled.read() != expected {
                return Err(texavatars::Error::Input(format!("fill of {n} words differs from the CPU reference")));
            }
            copy_cpu(&data, 0, &mut expected, 0, n);
            if copied.read() != expected {
                return Err(texavatars::Error::Input(format!("copy of {n} words differs from the CPU reference")));
            }
            let (prefix, sum) = exclusive_scan_cpu(&data);
            if scanned.read() != prefix || total_back.read()[0] != sum {
                return Err(texavatars::Error::Input(format!(
                    "prefix sum of {n} words differs from the CPU reference"
                )));
            }
            if sorted_keys.read() != want_keys || sorted_values.read() != want_values {
                return Err(texavatars::Error::Input(format!(
                    "radix sort of {n} pairs differs from the stable CPU sort"
                )));
            }
            checks += 4;
        }
    }
    let messages = ctx.take_validation_messages();
    if !messages.is_empty() {
        return Err(texavatars::Error::Input(format!(
            "{} validation message(s), first: {}",
            messages.len(),
            messages[0]
        )));
    }
    let profiler = ctx.profiler();
    println!("\nGPU profile ({} submissions):\n{}", profiler.submissions(), profiler.table());
    if let Some(path) = &options.trace {
        profiler.write_chrome_trace(path).map_err(|e| texavatars::Error::io(path, e))?;
        println!("trace written to {} (open in ui.perfetto.dev or chrome://tracing)", path.display());
    }
    println!(
        "self-check passed: {checks} kernel runs matched their CPU references in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
