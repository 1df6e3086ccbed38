//! The FMA throughput probe does the arithmetic it claims: its per-invocation sums match a CPU
//! evaluation of the same recurrence (so a benchmark's "fraction of peak" divides by real work).

use engine::kernels::probe::FmaPeak;
use engine::{Buffer, MemoryKind};
use texavatars_tests::gpu;

fn probe_cpu(i: usize, rounds: u32, scale: f32, offset: f32) -> f32 {
    let seed = (i & 1023) as f32 * 1e-3;
    let mut total = 0.0f32;
    let mut lanes = [0.0f32; 4];
    for k in 0..8 {
        let kf = k as f32;
        let mut acc = [seed + kf, seed - kf, seed * kf, seed + 0.5];
        for _ in 0..rounds {
            for a in &mut acc {
                *a = a.mul_add(scale, offset);
            }
        }
        for (lane, a) in lanes.iter_mut().zip(acc) {
            *lane += a;
        }
    }
    for lane in lanes {
        total += lane;
    }
    total
}

#[test]
fn probe_sums_match_the_cpu_recurrence() {
    let ctx = gpu();
    let probe = FmaPeak::new(&ctx).unwrap();
    for (n, rounds) in [(1usize, 1u32), (257, 3), (1000, 40)] {
        let sink = Buffer::<f32>::new(&ctx, n, MemoryKind::DeviceLocal, "sink").unwrap();
        let mut rec = ctx.recorder().unwrap();
        let flop = probe.record(&mut rec, &sink, rounds);
        ctx.submit(rec).unwrap().wait().unwrap();
        assert_eq!(flop, n as u64 * u64::from(rounds) * FmaPeak::FLOP_PER_ROUND);
        let got = ctx.download(&sink).unwrap();
        for (i, g) in got.iter().enumerate() {
            let want = probe_cpu(i, rounds, 0.999_9, 1e-4);
            assert!(
                (g - want).abs() <= 1e-5 * (1.0 + want.abs()),
                "n {n} rounds {rounds} invocation {i}: {g} vs {want}"
            );
        }
    }
}
