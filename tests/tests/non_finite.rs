//! The non-finite count against its CPU reference at the edge sizes of DESIGN §9 (0, 1, 255,
//! 256, 257, one past 65,535 workgroups), with NaN, ±∞ and the largest finite values and
//! denormals (which must not count) mixed in, an offset window, and counts adding up over calls
//! into one slot while the other slots stay as they were.

use engine::kernels::fill::Fill;
use engine::kernels::nn::layer::at;
use engine::kernels::non_finite::{non_finite_cpu, NonFinite};
use engine::recorder::MAX_GROUPS_PER_ROW;
use engine::{Buffer, MemoryKind};
use texavatars_tests::{gpu, Rng};

const PAST_ROW_LIMIT: usize = MAX_GROUPS_PER_ROW as usize * 256 + 1;

#[test]
fn non_finite_count_matches_the_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let kernel = NonFinite::new(&gpu).unwrap();
    let fill = Fill::new(&gpu).unwrap();
    let specials = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        f32::MIN,
        f32::MIN_POSITIVE / 4.0,
        -0.0,
        f32::from_bits(0x7fc0_1234),
    ];
    for n in [0, 1, 255, 256, 257, PAST_ROW_LIMIT] {
        let offset = 5;
        let mut rng = Rng::new(n as u64 + 1);
        let mut data = rng.noise(n + offset + 3, 1.0);
        // Specials inside the window at a stride, and non-finite guards outside it, which must
        // not be counted.
        for (k, i) in (offset..offset + n).step_by(97).enumerate() {
            data[i] = specials[k % specials.len()];
        }
        data[offset - 1] = f32::NAN;
        data[offset + n] = f32::INFINITY;
        let src = Buffer::from_slice(&gpu, &data, MemoryKind::DeviceLocal, "non-finite src").unwrap();
        let count = Buffer::from_slice(&gpu, &[7u32, 0, 9], MemoryKind::DeviceLocal, "counts").unwrap();
        let mut rec = gpu.recorder().unwrap();
        fill.record(&mut rec, &count, 1, 1, 0);
        kernel.record(&mut rec, at(&src, offset), n, &count, 1);
        kernel.record(&mut rec, at(&src, offset), n, &count, 1);
        let readback = rec.download(&count).unwrap();
        gpu.submit(rec).unwrap().wait().unwrap();
        let expected = non_finite_cpu(&data, offset, n);
        assert_eq!(readback.read(), vec![7, 2 * expected, 9], "n = {n}");
        if n >= 257 {
            assert!(expected >= 2, "the window holds NaN and infinities: {expected}");
        }
    }
}
