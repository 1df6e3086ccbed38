//! Replays every committed fuzz input (`fuzz/corpus/<target>/*` and `fuzz/regressions/<target>/*`)
//! through its harness target on stable, in the ordinary `cargo test`: per input no panic, under
//! [`TIME_CAP`], and a peak of live heap bytes under [`ALLOC_CAP`] (a counting global allocator).
//! A target without a non-empty corpus and regression folder fails, so the test cannot pass on
//! nothing.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Per-input wall-clock cap (release build; the fuzzers run at `-timeout=5`).
const TIME_CAP: Duration = Duration::from_secs(10);
/// Per-input cap on the peak of live heap bytes (the fuzzers' `-malloc_limit_mb=512`).
const ALLOC_CAP: usize = 512 << 20;

/// The system allocator, counting live bytes and their peak since the last [`Counting::reset`].
struct Counting {
    live: AtomicUsize,
    peak: AtomicUsize,
}

impl Counting {
    /// Starts a measurement: the peak is the live bytes now.
    fn reset(&self) -> usize {
        let now = self.live.load(Ordering::SeqCst);
        self.peak.store(now, Ordering::SeqCst);
        now
    }

    fn peak(&self) -> usize {
        self.peak.load(Ordering::SeqCst)
    }

    fn grew(&self, by: usize) {
        let live = self.live.fetch_add(by, Ordering::SeqCst) + by;
        self.peak.fetch_max(live, Ordering::SeqCst);
    }
}

// SAFETY: every call is forwarded to `System` with the caller's layout and pointer unchanged;
// the counters are only bookkeeping.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded with the caller's (valid, non-zero-size) layout.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            self.grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            self.grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator (so from `System`) with `layout`.
        unsafe { System.dealloc(ptr, layout) };
        self.live.fetch_sub(layout.size(), Ordering::SeqCst);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr` came from `System` with `layout`; `new_size` is the caller's.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            self.live.fetch_sub(layout.size(), Ordering::SeqCst);
            self.grew(new_size);
        }
        p
    }
}

#[global_allocator]
static ALLOC: Counting = Counting { live: AtomicUsize::new(0), peak: AtomicUsize::new(0) };

/// The counter is process-wide: measured runs take turns (the test harness runs tests in threads).
static MEASURE: Mutex<()> = Mutex::new(());

/// What one input cost: the peak of live heap bytes above those at the start, and the time.
fn measure(f: impl FnOnce()) -> (std::thread::Result<()>, usize, Duration) {
    let _turn = MEASURE.lock().unwrap_or_else(|e| e.into_inner());
    let base = ALLOC.reset();
    let start = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    let elapsed = start.elapsed();
    (result, ALLOC.peak().saturating_sub(base), elapsed)
}

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The files of `dir`, sorted; panics (naming the folder) when it is missing or empty.
fn inputs(dir: &Path) -> Vec<PathBuf> {
    let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e} (every target needs one)", dir.display()));
    let mut files: Vec<PathBuf> = entries.map(|e| e.expect("folder entry").path()).filter(|p| p.is_file()).collect();
    files.sort();
    assert!(!files.is_empty(), "{} is empty: every target needs at least one input there", dir.display());
    files
}

#[test]
fn every_committed_input_is_refused_or_read_safely() {
    let mut failures = Vec::new();
    let mut count = 0;
    for &(name, target) in texavatars_fuzz_harness::TARGETS {
        for kind in ["corpus", "regressions"] {
            for file in inputs(&fuzz_dir().join(kind).join(name)) {
                let bytes = std::fs::read(&file).expect("input readable");
                let (result, peak, elapsed) = measure(|| target(&bytes));
                count += 1;
                let at = format!("{kind}/{name}/{}", file.file_name().expect("a file").to_string_lossy());
                if result.is_err() {
                    failures.push(format!("{at}: panicked"));
                }
                if peak > ALLOC_CAP {
                    failures.push(format!("{at}: peak heap {} MiB > {} MiB", peak >> 20, ALLOC_CAP >> 20));
                }
                if elapsed > TIME_CAP {
                    failures.push(format!("{at}: took {elapsed:?} > {TIME_CAP:?}"));
                }
            }
        }
    }
    // The path-only readers' scratch files.
    let _ = std::fs::remove_dir_all(texavatars_fuzz_harness::scratch::dir());
    assert!(failures.is_empty(), "{} of {count} inputs failed:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn every_target_has_a_fuzz_target_file() {
    for &(name, _) in texavatars_fuzz_harness::TARGETS {
        let file = fuzz_dir().join("libfuzzer").join("fuzz_targets").join(format!("{name}.rs"));
        let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert!(text.contains(&format!("targets::{name}(")), "{} does not call targets::{name}", file.display());
    }
}

#[test]
fn the_allocation_counter_sees_a_large_allocation_and_its_release() {
    let (result, peak, _) = measure(|| {
        let v = vec![1u8; 64 << 20];
        std::hint::black_box(&v);
    });
    assert!(result.is_ok());
    assert!(peak >= 64 << 20, "a 64 MiB vector counted as {peak} bytes");
    let (_, peak, _) = measure(|| drop(std::hint::black_box(vec![0u8; 1 << 10])));
    assert!(peak < 1 << 20, "the previous vector's bytes were released, yet the peak is {peak}");
    let (result, peak, _) = measure(|| panic!("a panicking input is caught"));
    assert!(result.is_err() && peak < ALLOC_CAP);
}
