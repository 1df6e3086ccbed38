//! Radix sort against a stable CPU sort: sizes 0, 1, 2, odd, past one tile, 2^20 and 2^24;
//! random, all-equal, sorted, reverse-sorted and few-distinct keys; every `key_bits` from 1 to
//! 32 (one-pass 9- and 10-bit digits among them) and 64-bit keys whose digits straddle the
//! words; stability (depth then tile composes to (tile, depth)); the count on the GPU; float
//! keys; the pass plan. Every GPU case runs with both ways of writing tiles ([`TileWrite`]).

use engine::kernels::radix_sort::{
    f32_to_ordered_u32, ordered_u32_to_f32, passes, passes_u64, positive_f32_to_u32, radix_sort_cpu,
    radix_sort_u64_cpu, FloatKeyMode, RadixSort, SortIo, TileWrite, MAX_PASS_BITS,
};
use engine::kernels::GpuCount;
use engine::{Buffer, DeviceProfile, Recorder};
use texavatars_tests::{alloc, gpu, record_and_read, record_unsubmitted, upload, Gpu, Rng};

/// A sort's buffers: keys and values in and out, its scratch, and how many it sorts: `n`, or
/// with `count` as many as that says (at most `n`).
struct SortBuffers<K: bytemuck::Pod> {
    keys_in: Buffer<K>,
    values_in: Buffer<u32>,
    keys_out: Buffer<K>,
    values_out: Buffer<u32>,
    scratch: Buffer<u32>,
    n: usize,
    count: Option<Buffer<u32>>,
}

/// What differs between the 32- and 64-bit key sorts (the scratch they need, their CPU
/// reference), so each case is written once for both.
trait TestKey: engine::kernels::radix_sort::SortKey + PartialEq + std::fmt::Debug + std::fmt::LowerHex {
    fn scratch_requirements(sort: &RadixSort, n: usize) -> usize;
    fn sort_cpu(keys: &[Self], values: &[u32], key_bits: u32) -> (Vec<Self>, Vec<u32>);
}

impl TestKey for u32 {
    fn scratch_requirements(sort: &RadixSort, n: usize) -> usize {
        sort.scratch_requirements(n)
    }

    fn sort_cpu(keys: &[Self], values: &[u32], key_bits: u32) -> (Vec<Self>, Vec<u32>) {
        radix_sort_cpu(keys, values, key_bits)
    }
}

impl TestKey for u64 {
    fn scratch_requirements(sort: &RadixSort, n: usize) -> usize {
        sort.scratch_requirements_u64(n)
    }

    fn sort_cpu(keys: &[Self], values: &[u32], key_bits: u32) -> (Vec<Self>, Vec<u32>) {
        radix_sort_u64_cpu(keys, values, key_bits)
    }
}

/// Records the sort of `b`: of `b.n` pairs, or of as many as its GPU count says.
fn record_sort<K: TestKey>(sort: &RadixSort, rec: &mut Recorder, b: &SortBuffers<K>, key_bits: u32) {
    let io = SortIo::new(&b.keys_in, &b.values_in, &b.keys_out, &b.values_out);
    match &b.count {
        None => sort.record(rec, io, b.n, key_bits, &b.scratch),
        Some(count) => sort.record_indirect(rec, io, GpuCount::new(count.whole(), b.n), key_bits, &b.scratch),
    }
}

/// Sorts on the GPU and checks that the input keys are left as they were.
fn sort_on_gpu<K: TestKey>(
    gpu: &Gpu,
    sort: &RadixSort,
    keys: &[K],
    values: &[u32],
    key_bits: u32,
) -> (Vec<K>, Vec<u32>) {
    let n = keys.len();
    let b = SortBuffers {
        keys_in: upload(gpu, keys, "keys in"),
        values_in: upload(gpu, values, "values in"),
        keys_out: alloc(gpu, n, "keys out"),
        values_out: alloc(gpu, n, "values out"),
        scratch: alloc(gpu, K::scratch_requirements(sort, n), "sort scratch"),
        n,
        count: None,
    };
    let (k, v, unchanged) = gpu
        .run(|rec| {
            record_sort(sort, rec, &b, key_bits);
            (
                rec.download(&b.keys_out).unwrap(),
                rec.download(&b.values_out).unwrap(),
                rec.download(&b.keys_in).unwrap(),
            )
        })
        .unwrap()
        .0;
    assert_eq!(unchanged.read(), keys, "the sort modified its input keys");
    (k.read(), v.read())
}

/// The sort in both tile-write variants (the device's default first).
fn sorts(gpu: &Gpu) -> Vec<RadixSort> {
    let default = RadixSort::new(gpu).unwrap();
    let other = match default.tile_write() {
        TileWrite::Reorder => TileWrite::Direct,
        TileWrite::Direct => TileWrite::Reorder,
    };
    vec![default, RadixSort::with_tile_write(gpu, other).unwrap()]
}

/// Runs `case` on one context with the sort in both tile-write variants.
fn with_both_sorts(case: impl Fn(&Gpu, &RadixSort)) {
    let gpu = gpu();
    for sort in sorts(&gpu) {
        case(&gpu, &sort);
    }
}

fn check<K: TestKey>(gpu: &Gpu, sort: &RadixSort, keys: &[K], key_bits: u32, what: &str) {
    // Values are the original positions, so equal keys in input order prove stability.
    let values: Vec<u32> = (0..keys.len() as u32).collect();
    let (got_keys, got_values) = sort_on_gpu(gpu, sort, keys, &values, key_bits);
    let (want_keys, want_values) = K::sort_cpu(keys, &values, key_bits);
    if let Some(i) = got_values.iter().zip(&want_values).position(|(a, b)| a != b) {
        panic!(
            "{what}, n = {}, key_bits = {key_bits}, {:?}: first difference at {i}: got value {} (key {:#x}), expected {} (key {:#x})",
            keys.len(), sort.tile_write(), got_values[i], got_keys[i], want_values[i], want_keys[i]
        );
    }
    assert!(got_keys == want_keys, "{what}: keys differ though values match");
}

/// Sorts `keys` with each count read on the GPU into outputs that hold `sentinel` (keys, values):
/// the first `count` (at most all) sorted, the rest untouched.
fn count_from_the_gpu<K: TestKey>(
    gpu: &Gpu,
    sort: &RadixSort,
    keys: &[K],
    key_bits: u32,
    counts: &[u32],
    sentinel: (K, u32),
) {
    let capacity = keys.len();
    let values: Vec<u32> = (0..capacity as u32).collect();
    let (keys_in, values_in) = (upload(gpu, keys, "keys in"), upload(gpu, &values, "values in"));
    let scratch = alloc(gpu, K::scratch_requirements(sort, capacity), "scratch");
    for &count in counts {
        let b = SortBuffers {
            keys_in: keys_in.clone(),
            values_in: values_in.clone(),
            keys_out: upload(gpu, &vec![sentinel.0; capacity], "keys out"),
            values_out: upload(gpu, &vec![sentinel.1; capacity], "values out"),
            scratch: scratch.clone(),
            n: capacity,
            count: Some(upload(gpu, &[count], "count")),
        };
        let (k, v) = gpu
            .run(|rec| {
                record_sort(sort, rec, &b, key_bits);
                (rec.download(&b.keys_out).unwrap(), rec.download(&b.values_out).unwrap())
            })
            .unwrap()
            .0;
        let used = (count as usize).min(capacity);
        let (want_keys, want_values) = K::sort_cpu(&keys[..used], &values[..used], key_bits);
        let (got_keys, got_values) = (k.read(), v.read());
        assert!(
            got_values[..used] == want_values[..] && got_keys[..used] == want_keys[..],
            "indirect {key_bits}-bit sort of {used} {}-bit keys, {:?}",
            8 * size_of::<K>(),
            sort.tile_write()
        );
        assert!(
            got_keys[used..].iter().all(|&w| w == sentinel.0) && got_values[used..].iter().all(|&w| w == sentinel.1),
            "indirect sort of {used} wrote past its count"
        );
    }
}

#[test]
fn small_and_odd_sizes() {
    with_both_sorts(|gpu, sort| {
        for n in [0usize, 1, 2, 3, 7, 255, 256, 257, 2047, 2048, 2049, 6001, 100_003] {
            let keys = Rng::new(n as u64).words(n);
            check(gpu, sort, &keys, 32, "random keys");
        }
    });
}

#[test]
fn every_key_bits_from_1_to_32() {
    let keys = Rng::new(3).words(5003);
    with_both_sorts(|gpu, sort| {
        for key_bits in 1..=32 {
            check(gpu, sort, &keys, key_bits, "random keys, masked");
        }
    });
}

/// Keys of up to 10 bits sort in one pass (two 5-bit rounds for 9 and 10): many tiles, the
/// partial last tile, digits that fill the histogram, and few distinct keys.
#[test]
fn one_pass_digits_of_9_and_10_bits() {
    let n = 100_003;
    let mut rng = Rng::new(910);
    let random = rng.words(n);
    let few: Vec<u32> = (0..n).map(|_| [0u32, 1023, 512, 3][rng.next_u32() as usize % 4]).collect();
    let descending: Vec<u32> = (0..n as u32).rev().collect();
    with_both_sorts(|gpu, sort| {
        for key_bits in [8, 9, 10] {
            check(gpu, sort, &random, key_bits, "random keys, one pass");
            check(gpu, sort, &few, key_bits, "four distinct keys, one pass");
            check(gpu, sort, &descending, key_bits, "descending keys, one pass");
        }
    });
}

#[test]
fn the_pass_plan_covers_the_key_bits() {
    for key_bits in 1..=64u32 {
        for (plan, single) in
            [(passes(key_bits), if key_bits <= 32 { MAX_PASS_BITS } else { 8 }), (passes_u64(key_bits), 8)]
        {
            let expected = if key_bits <= single { 1 } else { key_bits.div_ceil(8) as usize };
            assert_eq!(plan.len(), expected, "passes for {key_bits} bits: {plan:?}");
            let mut shift = 0;
            for &(s, bits) in &plan {
                assert_eq!(s, shift, "passes for {key_bits} bits are not contiguous: {plan:?}");
                assert!(bits >= 1 && (bits <= 8 || plan.len() == 1), "pass width in {plan:?}");
                shift += bits;
            }
            assert_eq!(shift, key_bits, "passes for {key_bits} bits: {plan:?}");
            let widths: Vec<u32> = plan.iter().map(|p| p.1).collect();
            assert!(widths.iter().max().unwrap() - widths.iter().min().unwrap() <= 1, "unbalanced {plan:?}");
        }
    }
    assert_eq!(passes(10), vec![(0, 10)]);
    assert_eq!(passes(32), vec![(0, 8), (8, 8), (16, 8), (24, 8)]);
    assert_eq!(passes_u64(10), vec![(0, 5), (5, 5)]);
    assert_eq!(passes_u64(42).len(), 6);
}

#[test]
fn adversarial_key_distributions() {
    let n = 40_001;
    let mut rng = Rng::new(11);
    let random = rng.words(n);
    let mut sorted = random.clone();
    sorted.sort_unstable();
    let reversed: Vec<u32> = sorted.iter().rev().copied().collect();
    let few: Vec<u32> = (0..n).map(|_| [7u32, 0xFFFF_FFFF, 0, 1 << 31][rng.next_u32() as usize % 4]).collect();
    let cases: [(&str, Vec<u32>); 5] = [
        ("all equal", vec![0xABCD_1234; n]),
        ("already sorted", sorted),
        ("reverse sorted", reversed),
        ("few distinct", few),
        ("all ones", vec![u32::MAX; n]),
    ];
    with_both_sorts(|gpu, sort| {
        for (what, keys) in &cases {
            for key_bits in [32, 16, 10, 5] {
                check(gpu, sort, keys, key_bits, what);
            }
        }
    });
}

/// The ids sorted by their 32-bit depth keys, then stably by their (10-bit) tiles: (tile, depth)
/// order, as the renderer's two sorts give it.
fn depth_then_tile(gpu: &Gpu, sort: &RadixSort, depth_keys: &[u32], tiles: &[u32]) -> Vec<u32> {
    let ids: Vec<u32> = (0..depth_keys.len() as u32).collect();
    let (_, by_depth) = sort_on_gpu(gpu, sort, depth_keys, &ids, 32);
    let tile_keys: Vec<u32> = by_depth.iter().map(|&i| tiles[i as usize]).collect();
    sort_on_gpu(gpu, sort, &tile_keys, &by_depth, 10).1
}

#[test]
fn stable_sorts_compose_depth_then_tile() {
    let mut rng = Rng::new(21);
    let tiles: Vec<u32> = (0..30_000).map(|_| rng.next_u32() % 600).collect();
    let depths: Vec<f32> = tiles.iter().map(|_| rng.unit() * 50.0 + 0.01).collect();
    let depth_keys: Vec<u32> = depths.iter().map(|&d| positive_f32_to_u32(d)).collect();
    let mut expected: Vec<u32> = (0..tiles.len() as u32).collect();
    expected.sort_by(|&a, &b| {
        (tiles[a as usize], depths[a as usize])
            .partial_cmp(&(tiles[b as usize], depths[b as usize]))
            .unwrap()
            .then(a.cmp(&b))
    });
    with_both_sorts(|gpu, sort| {
        let order = depth_then_tile(gpu, sort, &depth_keys, &tiles);
        assert_eq!(order, expected, "depth sort then stable tile sort is not (tile, depth) order");
    });
}

#[test]
fn two_to_the_20_and_24() {
    with_both_sorts(|gpu, sort| {
        for log_n in [20, 24] {
            let keys = Rng::new(log_n).words(1 << log_n);
            check(gpu, sort, &keys, 32, "random keys, large");
        }
        let keys = Rng::new(1010).words(1 << 20);
        check(gpu, sort, &keys, 10, "random keys, large, one pass");
    });
}

#[test]
fn the_count_can_come_from_the_gpu() {
    let keys = Rng::new(8).words(50_000);
    let counts = [0u32, 1, 2047, 2049, 31_337, keys.len() as u32, u32::MAX];
    with_both_sorts(|gpu, sort| {
        for key_bits in [24, 10] {
            count_from_the_gpu(gpu, sort, &keys, key_bits, &counts, (0xDEAD_BEEF, 0xDEAD_BEEF));
        }
    });
}

#[test]
fn float_key_maps_preserve_order_on_cpu_and_gpu() {
    let specials = [
        f32::NEG_INFINITY,
        -f32::MAX,
        -1.5,
        -f32::MIN_POSITIVE,
        -1e-45,
        -0.0,
        0.0,
        1e-45,
        f32::MIN_POSITIVE,
        0.01,
        1.0,
        3.5,
        f32::MAX,
        f32::INFINITY,
    ];
    let keys: Vec<u32> = specials.iter().map(|&f| f32_to_ordered_u32(f)).collect();
    assert!(keys.windows(2).all(|w| w[0] < w[1]), "general map is not strictly increasing: {keys:x?}");
    for &f in &specials {
        assert_eq!(ordered_u32_to_f32(f32_to_ordered_u32(f)).to_bits(), f.to_bits(), "round trip of {f}");
    }
    let positives: Vec<u32> = specials[6..].iter().map(|&f| positive_f32_to_u32(f)).collect();
    assert!(positives.windows(2).all(|w| w[0] < w[1]), "positive map is not increasing");
    let mut rng = Rng::new(77);
    let mut floats: Vec<f32> = (0..20_000).map(|_| f32::from_bits(rng.next_u32())).filter(|f| !f.is_nan()).collect();
    floats.extend_from_slice(&specials);
    let mut sorted = floats.clone();
    sorted.sort_by(f32::total_cmp);
    let mut by_key = floats.clone();
    by_key.sort_by_key(|&f| f32_to_ordered_u32(f));
    assert!(sorted.iter().zip(&by_key).all(|(a, b)| a.to_bits() == b.to_bits()), "key order differs from total order");

    let gpu = gpu();
    let sort = RadixSort::new(&gpu).unwrap();
    let input = upload(&gpu, &floats, "floats");
    let out = alloc::<u32>(&gpu, floats.len(), "keys");
    for mode in [FloatKeyMode::General, FloatKeyMode::Positive] {
        let [back] = record_and_read(&gpu, [&out], |rec| sort.float_keys(rec, &input, &out, floats.len(), mode));
        let expected: Vec<u32> = match mode {
            FloatKeyMode::General => floats.iter().map(|&f| f32_to_ordered_u32(f)).collect(),
            FloatKeyMode::Positive => floats.iter().map(|&f| positive_f32_to_u32(f)).collect(),
        };
        assert_eq!(back, expected, "{mode:?}");
    }
}

#[test]
#[should_panic(expected = "must not alias")]
fn aliased_outputs_are_a_caller_bug() {
    record_unsubmitted(|gpu, rec| {
        let sort = RadixSort::new(gpu).unwrap();
        let (keys, values) = (alloc::<u32>(gpu, 10, "keys"), alloc::<u32>(gpu, 10, "values"));
        sort.record(
            rec,
            SortIo::new(&keys, &values, &keys, &values),
            10,
            32,
            &alloc(gpu, sort.scratch_requirements(10), "scratch"),
        );
    });
}

#[test]
/// 33, 42, 57 and 63 bits have digits that straddle the two words (balanced widths).
fn sixty_four_bit_keys() {
    with_both_sorts(|gpu, sort| {
        for n in [0usize, 1, 2, 2049, 30_001] {
            let mut rng = Rng::new(40 + n as u64);
            let keys: Vec<u64> = (0..n).map(|_| rng.next_u64()).collect();
            for key_bits in [1, 8, 10, 31, 32, 33, 40, 42, 57, 63, 64] {
                check(gpu, sort, &keys, key_bits, "64-bit keys");
            }
        }
    });
}

#[test]
fn a_packed_tile_depth_key_gives_the_same_order_as_two_sorts() {
    let mut rng = Rng::new(5150);
    let tiles: Vec<u32> = (0..20_000).map(|_| rng.next_u32() % 1000).collect();
    let depths: Vec<u32> =
        tiles.iter().map(|_| positive_f32_to_u32((rng.next_u32() >> 9) as f32 * 1e-4 + 0.01)).collect();
    let packed: Vec<u64> = tiles.iter().zip(&depths).map(|(&t, &d)| (u64::from(t) << 32) | u64::from(d)).collect();
    let ids: Vec<u32> = (0..tiles.len() as u32).collect();
    with_both_sorts(|gpu, sort| {
        let (_, one_sort) = sort_on_gpu(gpu, sort, &packed, &ids, 42);
        assert_eq!(one_sort, depth_then_tile(gpu, sort, &depths, &tiles));
    });
}

#[test]
fn sixty_four_bit_keys_with_the_count_on_the_gpu() {
    let mut rng = Rng::new(64);
    let keys: Vec<u64> = (0..9000).map(|_| rng.next_u64()).collect();
    let counts = [0u32, 1, 4097, keys.len() as u32 + 5];
    with_both_sorts(|gpu, sort| count_from_the_gpu(gpu, sort, &keys, 48, &counts, (u64::MAX, u32::MAX)));
}

#[test]
fn cpu_devices_write_tiles_directly() {
    let gpu = gpu();
    let sort = RadixSort::new(&gpu).unwrap();
    let expected = if gpu.caps().profile() == DeviceProfile::Cpu { TileWrite::Direct } else { TileWrite::Reorder };
    assert_eq!(sort.tile_write(), expected);
    assert_eq!(TileWrite::for_device(gpu.caps()), expected);
}
