//! Exclusive prefix sum against the CPU reference: edge sizes, block and level boundaries, one
//! past 65,535 workgroups, in place, with wrapping values, and with the count read on the GPU.

use engine::kernels::scan::{exclusive_scan_cpu, level_counts, ExclusiveScan, SCAN_BLOCK};
use engine::kernels::GpuCount;
use engine::recorder::MAX_GROUPS_PER_ROW;
use texavatars_tests::{alloc, gpu_and, record_and_read, record_unsubmitted, upload, Gpu, Rng};

fn run_scan(gpu: &Gpu, scan: &ExclusiveScan, data: &[u32], in_place: bool) -> (Vec<u32>, u32) {
    let n = data.len();
    let src = upload(gpu, data, "scan src");
    let dst = if in_place { src.clone() } else { alloc(gpu, n, "scan dst") };
    let total = alloc(gpu, 1, "scan total");
    let scratch = alloc(gpu, scan.scratch_requirements(n), "scan scratch");
    let [out, total_back] =
        record_and_read(gpu, [&dst, &total], |rec| scan.record(rec, &src, &dst, n, Some(total.whole()), &scratch));
    (out, total_back[0])
}

fn check(gpu: &Gpu, scan: &ExclusiveScan, data: &[u32], in_place: bool, what: &str) {
    let (got, total) = run_scan(gpu, scan, data, in_place);
    let (expected, expected_total) = exclusive_scan_cpu(data);
    if let Some(i) = got.iter().zip(&expected).position(|(a, b)| a != b) {
        panic!("{what} (n = {}): first difference at {i}: got {}, expected {}", data.len(), got[i], expected[i]);
    }
    assert_eq!(total, expected_total, "{what} (n = {}): total", data.len());
}

#[test]
fn scan_matches_the_cpu_reference_at_edge_sizes() {
    let (gpu, scan) = gpu_and(ExclusiveScan::new);
    for n in [0, 1, 2, 255, 256, 257, 2047, 2048, 2049, 4095, 4097, 1_000_000] {
        let mut rng = Rng::new(n as u64);
        let data: Vec<u32> = (0..n).map(|_| rng.next_u32() % 1000).collect();
        check(&gpu, &scan, &data, false, "small values");
    }
}

#[test]
fn scan_wraps_like_u32_and_works_in_place() {
    let (gpu, scan) = gpu_and(ExclusiveScan::new);
    for n in [1, 257, 100_003] {
        let data = Rng::new(7 + n as u64).words(n);
        check(&gpu, &scan, &data, false, "full-range values");
        check(&gpu, &scan, &data, true, "in place");
    }
}

#[test]
fn scan_crosses_two_levels() {
    let (gpu, scan) = gpu_and(ExclusiveScan::new);
    let n = SCAN_BLOCK * SCAN_BLOCK + 3;
    assert_eq!(level_counts(n).len(), 2, "this size needs two levels of block sums");
    let mut rng = Rng::new(99);
    let data: Vec<u32> = (0..n).map(|_| rng.next_u32() & 0xFF).collect();
    check(&gpu, &scan, &data, false, "two levels");
}

#[test]
fn scan_past_65535_workgroups() {
    let (gpu, scan) = gpu_and(ExclusiveScan::new);
    // The reduce and downsweep passes launch one workgroup per 2048-element block.
    let n = MAX_GROUPS_PER_ROW as usize * SCAN_BLOCK + 1;
    let data: Vec<u32> = (0..n as u32).map(|i| i % 3).collect();
    check(&gpu, &scan, &data, false, "past the row limit");
}

#[test]
fn scan_with_the_count_on_the_gpu() {
    let (gpu, scan) = gpu_and(ExclusiveScan::new);
    let capacity = 5_000_000;
    let mut rng = Rng::new(5);
    let data: Vec<u32> = (0..capacity).map(|_| rng.next_u32() % 17).collect();
    let src = upload(&gpu, &data, "scan src");
    let scratch = alloc(&gpu, scan.scratch_requirements(capacity), "scratch");
    for count in [0u32, 1, 2048, 2049, 1_234_567, 4_194_305, capacity as u32, u32::MAX] {
        let sentinel = vec![0xDEAD_BEEFu32; capacity];
        let dst = upload(&gpu, &sentinel, "scan dst");
        let count_buffer = upload(&gpu, &[count], "count");
        let total = alloc(&gpu, 1, "total");
        let n = GpuCount::new(count_buffer.whole(), capacity);
        let [got, total_back] = record_and_read(&gpu, [&dst, &total], |rec| {
            scan.record_indirect(rec, &src, &dst, n, Some(total.whole()), &scratch)
        });
        let used = (count as usize).min(capacity);
        let (expected, expected_total) = exclusive_scan_cpu(&data[..used]);
        assert!(got[..used] == expected[..], "indirect scan of {used} differs");
        assert!(got[used..].iter().all(|&v| v == 0xDEAD_BEEF), "indirect scan of {used} wrote past its count");
        assert_eq!(total_back[0], expected_total, "indirect total for {used}");
    }
}

#[test]
#[should_panic(expected = "scratch words")]
fn undersized_scratch_is_a_caller_bug_with_a_message() {
    record_unsubmitted(|gpu, rec| {
        let scan = ExclusiveScan::new(gpu).unwrap();
        let src = alloc(gpu, 10_000, "src");
        scan.record(rec, &src, &src, 10_000, None, &alloc(gpu, 1, "scratch"));
    });
}
