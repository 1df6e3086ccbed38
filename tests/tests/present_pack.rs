//! The present pack (planar RGB float → 8-bit RGBA/BGRA words) against its CPU reference at the
//! edge sizes of DESIGN §9 — 0, 1, odd, one past a workgroup, one past 65,535 workgroups — with
//! values outside [0, 1], NaN, infinities and the rounding ties of every byte; the words past
//! the packed pixels are left alone. That the reference rounds as the PNG writers do is shown end
//! to end by the viewer's test (a screenshot against `texavatars play`'s PNG).

use engine::kernels::present::{pack_cpu, unpack_rgb8, ByteOrder, PlanarImage, PresentPack};
use engine::recorder::MAX_GROUPS_PER_ROW;
use texavatars_tests::{gpu, record_and_read, upload, Rng};

const PAST_ROW_LIMIT: usize = MAX_GROUPS_PER_ROW as usize * 256 + 1;

/// Random values in [-0.25, 1.25], with the special values and every tie `(k + ½) / 255` mixed in.
fn image(pixels: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    let specials = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 0.0, 1.0, 2.0, -1.0];
    (0..3 * pixels)
        .map(|i| match i % 7 {
            0 => specials[(i / 7) % specials.len()],
            1 => ((i / 7) % 255) as f32 / 255.0 + 0.5 / 255.0,
            _ => rng.next_u32() as f32 / u32::MAX as f32 * 1.5 - 0.25,
        })
        .collect()
}

#[test]
fn the_pack_matches_the_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let pack = PresentPack::new(&gpu).unwrap();
    for n in [0, 1, 255, 257, 1_000_003, PAST_ROW_LIMIT] {
        for order in [ByteOrder::Rgba, ByteOrder::Bgra] {
            let data = image(n, n as u64 ^ 0x9E37);
            let src = upload(&gpu, &data, "pack image");
            // Three guard words past the pixels must keep their values.
            let guard = vec![0xDEAD_BEEFu32; n + 3];
            let dst = upload(&gpu, &guard, "pack pixels");
            let [got] = record_and_read(&gpu, [&dst], |rec| {
                pack.record(rec, PlanarImage { planes: &src, pixels: n }, order, &dst)
            });
            let want = pack_cpu(&data, order);
            // GPU float rounding at the exact ties may land one step away (stated in the kernel's
            // contract); everything else is bit-exact.
            let mut off_by_one = 0;
            for (p, (&g, &w)) in got[..n].iter().zip(&want).enumerate() {
                for (b, (gb, wb)) in g.to_le_bytes().iter().zip(w.to_le_bytes()).enumerate() {
                    let d = (i32::from(*gb) - i32::from(wb)).abs();
                    assert!(d <= 1, "{order:?} n = {n}: pixel {p} byte {b}: {gb} vs {wb}");
                    off_by_one += d;
                }
            }
            assert!(off_by_one as usize <= n / 7 + 1, "{order:?} n = {n}: {off_by_one} bytes one step off");
            assert!(got[n..].iter().all(|&w| w == 0xDEAD_BEEF), "{order:?} n = {n}: a guard word was written");
        }
    }
}

#[test]
fn the_reference_rounds_as_the_png_writers_and_orders_the_bytes() {
    let planar = [0.0, 0.5, f32::NAN, 1.0, 0.25, 2.0, -1.0, 0.75, 0.2];
    let rgba = pack_cpu(&planar, ByteOrder::Rgba);
    let bgra = pack_cpu(&planar, ByteOrder::Bgra);
    // Pixel 0: r = 0, g = 1.0 → 255, b = -1 → 0; pixel 1: r = 0.5 → 128, g = 0.25 → 64, b = 0.75 → 191.
    assert_eq!(rgba[0].to_le_bytes(), [0, 255, 0, 255]);
    assert_eq!(rgba[1].to_le_bytes(), [128, 64, 191, 255]);
    assert_eq!(bgra[1].to_le_bytes(), [191, 64, 128, 255]);
    // NaN → 0, above 1 → 255.
    assert_eq!(rgba[2].to_le_bytes(), [0, 255, 51, 255]);
    let rgb = unpack_rgb8(&bgra, ByteOrder::Bgra);
    assert_eq!(rgb, unpack_rgb8(&rgba, ByteOrder::Rgba));
    assert_eq!(rgb, [0, 255, 0, 128, 64, 191, 0, 255, 51]);
}
