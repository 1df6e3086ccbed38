//! The implicit-GEMM tile choices ([`conv_tiles`], [`wgrad_tiles`]) for the device limits of
//! every kind of device the engine runs on (subgroups of 4 to 64 lanes, 16 to 64 KiB of shared
//! memory, 64 to 256 invocations) and every gather map: workgroups of whole subgroups within
//! the invocations, stages within shared memory (and the 32 KiB default budget), register
//! blocks of whole vec4s, packed weights within their device-independent bound and laid out
//! independently of the image size (frozen weights are packed once). No device needed: the
//! choices are plain functions of the limits; the GPU tests (nn_layers, perceptual) run them.

use engine::kernels::nn::gemm::{
    conv_tiles, packed_len, packed_len_bound, wgrad_chunks, wgrad_tiles, DeviceLimits, GatherMap, GatherShape, TN_MAX,
    TN_ONE_BLOCK_LOADS_PER_LANE,
};
use engine::kernels::nn::layer::{adjoint_gather, forward_gather};
use engine::kernels::nn::LayerShape;
use engine::LoadPath;

fn layers() -> Vec<LayerShape> {
    let mut v = Vec::new();
    for (cin, cout) in [(1, 1), (3, 64), (6, 16), (32, 11), (64, 3), (128, 128), (160, 128), (256, 256), (512, 512)] {
        for (h, w) in [(1, 1), (3, 7), (8, 8), (32, 32), (128, 128), (802, 550)] {
            v.push(LayerShape::conv3x3(cin, cout, h, w, 1));
            v.push(LayerShape::conv3x3(cin, cout, h, w, 2));
            v.push(LayerShape::conv_transpose(cin, cout, h.min(256), w.min(256)));
        }
    }
    v
}

fn limits() -> Vec<DeviceLimits> {
    let mut v = Vec::new();
    for subgroup_size in [4, 8, 16, 32, 64] {
        for max_shared_bytes in [16384, 32768, 49152, 65536] {
            for max_invocations in [64, 128, 256] {
                if max_invocations >= 2 * subgroup_size {
                    for loads_per_lane in [false, true] {
                        v.push(DeviceLimits {
                            subgroup_size,
                            max_shared_bytes,
                            max_invocations,
                            loads_per_lane,
                            load_path: if loads_per_lane { LoadPath::Fetch } else { LoadPath::Staged },
                            max_texel_elements: 1 << 27,
                        });
                    }
                }
            }
        }
    }
    v
}

fn stage_bytes(shape: &GatherShape, gx: u32, gy: u32, tm: u32, cb: u32) -> u32 {
    let (s, tu) = (shape.map.input_stride() as u32, shape.map.taps_per_axis() as u32);
    let p = u32::from(shape.map.phased());
    let ph = (gy - 1) * s + tu + p;
    let pw4 = ((gx * tm - 1) * s + tu + p).div_ceil(4);
    cb * ph * pw4 * 16
}

#[test]
fn product_tiles_fit_every_device() {
    for l in limits() {
        let budget = l.max_shared_bytes.min(32 * 1024);
        for layer in layers() {
            for g in [forward_gather(&layer), adjoint_gather(&layer)] {
                let t = conv_tiles(&l, &g);
                let py = if g.map.phased() { 2 } else { 1 };
                let what = format!("{l:?} {g:?} → {t:?}");
                assert_eq!(t.sg, l.subgroup_size, "{what}");
                assert_eq!(t.wg, t.gx * t.gy * t.ns_blocks * py, "{what}");
                assert!(t.wg <= l.max_invocations, "{what}: too many invocations");
                assert_eq!(t.gx * t.gy % t.sg, 0, "{what}: a subgroup would span two channel blocks");
                assert!(t.tm.is_multiple_of(4) && t.tm <= 16, "{what}: positions per block");
                assert!(
                    t.tn.is_multiple_of(4)
                        && t.tn as usize
                            <= l.tn_max().max(g.out_channels.next_multiple_of(4).min(TN_ONE_BLOCK_LOADS_PER_LANE))
                        && l.tn_max() <= TN_MAX,
                    "{what}: channels per block"
                );
                assert!(t.tn as usize >= g.out_channels.min(l.tn_max()), "{what}: a wider block is free");
                assert!((1..=8).contains(&t.cb), "{what}: stage depth");
                assert!(stage_bytes(&g, t.gx, t.gy, t.tm, t.cb) <= budget, "{what}: stage over the shared budget");
                assert!(packed_len(&t, &g) <= packed_len_bound(&g), "{what}: packed weights over their bound");
                assert_eq!(packed_len(&t, &g) % 4, 0, "{what}: packed weights are vec4s");
            }
        }
    }
}

#[test]
fn packed_layout_does_not_depend_on_the_image_size() {
    for l in limits() {
        for (cin, cout) in [(3, 64), (64, 64), (64, 128), (256, 512), (512, 512)] {
            let small = forward_gather(&LayerShape::conv3x3(cin, cout, 2, 3, 1));
            let large = forward_gather(&LayerShape::conv3x3(cin, cout, 802, 550, 1));
            let (a, b) = (conv_tiles(&l, &small), conv_tiles(&l, &large));
            assert_eq!((a.tn, a.ns_blocks), (b.tn, b.ns_blocks), "{l:?} {cin}→{cout}");
            assert_eq!(packed_len(&a, &small), packed_len(&b, &large));
        }
    }
}

#[test]
fn weight_gradient_tiles_fit_every_device() {
    for l in limits() {
        let budget = l.max_shared_bytes.min(32 * 1024);
        for layer in layers() {
            let g = forward_gather(&layer);
            let t = wgrad_tiles(&l, &g);
            let (px, py) = if g.map.phased() { (2, 2) } else { (1, 1) };
            let what = format!("{l:?} {g:?} → {t:?}");
            assert_eq!(t.wg, t.sg * t.gn * t.gc * py, "{what}");
            assert!(t.wg <= l.max_invocations, "{what}");
            assert!(t.tm.is_multiple_of(4) && t.tn.is_multiple_of(4) && t.gx >= 1 && t.gy >= 1, "{what}");
            let (s, tu) = (g.map.input_stride() as u32, g.map.taps_per_axis() as u32);
            let ph = (t.gy - 1) * s + tu + py - 1;
            let pw4 = ((t.gx * t.tm - 1) * s + tu + px - 1).div_ceil(4);
            let bytes = (t.sg * t.gc * ph * pw4 + t.tn * t.gn * py * t.gy * px * t.gx) * 16;
            assert!(bytes <= budget, "{what}: {bytes} bytes of shared memory");
        }
    }
}

#[test]
fn weight_gradient_chunks_cover_every_row_once_within_the_caps() {
    for layer in layers() {
        let g = forward_gather(&layer);
        let (chunks, rows) = wgrad_chunks(&g, layer.weight_len());
        let (npy, _) = g.phase_grid();
        assert!((1..=65_535).contains(&chunks), "{layer:?}");
        assert!(
            chunks * rows >= npy && (chunks - 1) * rows < npy,
            "{layer:?}: {chunks} chunks of {rows} rows for {npy}"
        );
        assert!(chunks == 1 || chunks * layer.weight_len() <= 1 << 22, "{layer:?}: partials over the cap");
    }
}

#[test]
fn gather_maps_have_their_correlation_forms() {
    let m = |ksize, stride, transposed| GatherMap { ksize, stride, transposed };
    // (map) → (taps per axis, input stride, phases)
    for (map, form) in [
        (m(3, 1, false), (3, 1, 1)),
        (m(3, 2, false), (3, 2, 1)),
        (m(4, 2, false), (4, 2, 1)),
        (m(3, 1, true), (3, 1, 1)),
        (m(3, 2, true), (2, 1, 4)),
        (m(4, 2, true), (2, 1, 4)),
    ] {
        assert_eq!((map.taps_per_axis(), map.input_stride(), map.phases()), form, "{map:?}");
    }
}
