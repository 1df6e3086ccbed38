//! Grid sample forward and adjoint: the shared reference vectors, the float64 CPU reference at
//! edge sizes, points outside [−1, 1], on texel borders and at exact texel centres, central
//! finite differences of the point gradient; the inverse map behind the map gradient's gather
//! against a host construction, past 65,535 workgroups, and run-to-run determinism.

use engine::kernels::texel::grid_sample::{
    grid_sample_backward_cpu, grid_sample_cpu, GridSample, GridSampleInverse, MapShape, SampleInputs,
};
use texavatars_tests::{alloc, assert_close, f32s, f64s, gpu, gpu_and, record_and_read, upload, Gpu, Reference, Rng};

/// `n` values uniform in [−0.5, 0.5).
fn centred(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.unit() - 0.5).collect()
}

fn transpose(rows: &[f32], n: usize, c: usize) -> Vec<f32> {
    (0..c).flat_map(|ch| (0..n).map(move |i| rows[i * c + ch])).collect()
}

struct Outputs {
    samples: Vec<f32>,
    d_map: Vec<f32>,
    d_points: Vec<f32>,
}

fn run(gpu: &Gpu, kernel: &GridSample, map: &[f32], shape: MapShape, points: &[f32], d_samples: &[f32]) -> Outputs {
    let n = points.len() / 2;
    let map_buffer = upload(gpu, map, "map");
    let points_buffer = upload(gpu, points, "points");
    let d_samples_buffer = upload(gpu, d_samples, "d_samples");
    let samples = alloc(gpu, shape.channels * n, "samples");
    let d_map = alloc(gpu, shape.len(), "d_map");
    let d_points = alloc(gpu, 2 * n, "d_points");
    let inverse = GridSampleInverse::new(gpu, kernel, shape.height, shape.width, n).unwrap();
    let [samples, d_map, d_points] = record_and_read(gpu, [&samples, &d_map, &d_points], |rec| {
        kernel.record(rec, SampleInputs { map: &map_buffer, shape, points: &points_buffer, n }, &samples);
        kernel.record_inverse(rec, &points_buffer, &inverse);
        kernel.record_backward(
            rec,
            SampleInputs { map: &map_buffer, shape, points: &points_buffer, n },
            &inverse,
            &d_samples_buffer,
            &d_map,
            &d_points,
        );
    });
    Outputs { samples, d_map, d_points }
}

#[test]
fn grid_sample_matches_the_reference_vectors() {
    let reference = Reference::open("grid_sample");
    let (input, shape_of) = reference.f32_shaped("input");
    let shape = MapShape { channels: shape_of[0], height: shape_of[1], width: shape_of[2] };
    let (grid, grid_shape) = reference.f32_shaped("grid");
    let n = grid_shape[0];
    let (gpu, kernel) = gpu_and(GridSample::new);
    let out = run(&gpu, &kernel, &input, shape, &grid, &transpose(&reference.f32("d_output"), n, shape.channels));
    assert_close("output", &out.samples, &transpose(&reference.f32("output"), n, shape.channels), 1e-5, 1e-4);
    assert_close("d_input", &out.d_map, &reference.f32("d_input"), 1e-4, 1e-3);
    assert_close("d_grid", &out.d_points, &reference.f32("d_grid"), 1e-4, 1e-3);
}

/// Random points in [−1.3, 1.3)² (some outside), plus exact texel centres, texel borders and
/// the corners of the map.
fn points_for(shape: MapShape, n: usize, rng: &mut Rng) -> Vec<[f32; 2]> {
    let (w, h) = (shape.width as f32, shape.height as f32);
    // x_pix integer (texel centre) ⇔ x = (2k + 1)/W − 1; half-integer (border) ⇔ x = 2k/W − 1.
    let mut special = vec![
        [-1.0, -1.0],
        [1.0, 1.0],
        [-1.0, 1.0],
        [0.0, 0.0],
        [1.0 / w - 1.0, 1.0 / h - 1.0],
        [2.0 / w - 1.0, 4.0 / h - 1.0],
        [5.0, 0.0],
        [0.0, -7.0],
    ];
    special.truncate(n);
    let mut out = special;
    while out.len() < n {
        let u = |rng: &mut Rng| rng.unit() * 2.6 - 1.3;
        out.push([u(rng), u(rng)]);
    }
    out
}

#[test]
fn grid_sample_matches_the_cpu_reference_at_edge_sizes() {
    let gpu = gpu();
    let shape = MapShape { channels: 13, height: 37, width: 29 };
    let mut rng = Rng::new(13);
    let map = centred(&mut rng, shape.len());
    let map64 = f64s(&map);
    let kernel = GridSample::new(&gpu).unwrap();
    {
        for n in [0usize, 1, 255, 256, 257, 1_000_000] {
            let points = points_for(shape, n, &mut rng);
            let flat: Vec<f32> = points.iter().flatten().copied().collect();
            let d_samples = centred(&mut rng, shape.channels * n);
            let out = run(&gpu, &kernel, &map, shape, &flat, &d_samples);
            let p64: Vec<[f64; 2]> = points.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
            let d64 = f64s(&d_samples);
            let want = grid_sample_cpu(&map64, shape, &p64);
            let (want_d_map, want_d_points) = grid_sample_backward_cpu(&map64, shape, &p64, &d64);
            assert_close(&format!("samples, n = {n}"), &out.samples, &f32s(&want), 1e-5, 1e-4);
            assert_close(&format!("d_map, n = {n}"), &out.d_map, &f32s(&want_d_map), 1e-4, 1e-3);
            // The point gradient jumps where x_pix or y_pix crosses an integer (a texel-centre
            // line): within float32 rounding of one, GPU and float64 may take different sides.
            // Those points are compared nowhere but counted, and must be rare.
            let near_kink = |p: &[f64; 2]| {
                let xp = ((p[0] + 1.0) * shape.width as f64 - 1.0) / 2.0;
                let yp = ((p[1] + 1.0) * shape.height as f64 - 1.0) / 2.0;
                (xp - xp.round()).abs() < 1e-4 || (yp - yp.round()).abs() < 1e-4
            };
            let keep: Vec<usize> = (0..n).filter(|&i| !near_kink(&p64[i])).collect();
            assert!(n - keep.len() <= 8 + n / 1000, "{} of {n} points sit on texel-centre lines", n - keep.len());
            let pick = |v: &[f32]| keep.iter().flat_map(|&i| [v[2 * i], v[2 * i + 1]]).collect::<Vec<f32>>();
            let flat_d: Vec<f32> = want_d_points.iter().flatten().map(|&x| x as f32).collect();
            assert_close(&format!("d_points, n = {n}"), &pick(&out.d_points), &pick(&flat_d), 1e-4, 1e-3);
        }
    }
}

#[test]
fn point_gradients_match_central_finite_differences() {
    let (gpu, kernel) = gpu_and(GridSample::new);
    let shape = MapShape { channels: 5, height: 11, width: 17 };
    let mut rng = Rng::new(99);
    let map: Vec<f32> = (0..shape.len()).map(|_| rng.unit()).collect();
    let map64 = f64s(&map);
    let n = 200;
    let mut points = Vec::new();
    // Keep away from texel-centre lines, where the bilinear map has a kink.
    while points.len() < n {
        let p = [rng.unit() * 2.2 - 1.1, rng.unit() * 2.2 - 1.1];
        let xp = ((f64::from(p[0]) + 1.0) * 17.0 - 1.0) / 2.0;
        let yp = ((f64::from(p[1]) + 1.0) * 11.0 - 1.0) / 2.0;
        if (xp - xp.round()).abs() > 1e-3 && (yp - yp.round()).abs() > 1e-3 {
            points.push(p);
        }
    }
    let d_samples = centred(&mut rng, shape.channels * n);
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    let out = run(&gpu, &kernel, &map, shape, &flat, &d_samples);
    let h = 1e-7;
    for (s, p) in points.iter().enumerate() {
        for axis in 0..2 {
            let loss = |delta: f64| {
                let mut q = [f64::from(p[0]), f64::from(p[1])];
                q[axis] += delta;
                let samples = grid_sample_cpu(&map64, shape, &[q]);
                (0..shape.channels).map(|c| samples[c] * f64::from(d_samples[c * n + s])).sum::<f64>()
            };
            let fd = (loss(h) - loss(-h)) / (2.0 * h);
            let got = f64::from(out.d_points[2 * s + axis]);
            assert!(
                (got - fd).abs() <= 1e-4 + 1e-3 * fd.abs(),
                "point {s} axis {axis}: adjoint {got}, finite difference {fd}"
            );
        }
    }
    // The map gradient is linear in the upstream gradient: finite differences are exact, so
    // compare it with the float64 adjoint directly (done in the edge-size test) and check
    // one entry by perturbing the map.
    let entry = shape.len() / 2;
    let loss_map = |delta: f64| {
        let mut m = map64.clone();
        m[entry] += delta;
        let p64: Vec<[f64; 2]> = points.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
        grid_sample_cpu(&m, shape, &p64).iter().zip(&d_samples).map(|(a, &b)| a * f64::from(b)).sum::<f64>()
    };
    let fd = (loss_map(1e-3) - loss_map(-1e-3)) / 2e-3;
    assert!(
        (f64::from(out.d_map[entry]) - fd).abs() <= 1e-4 + 1e-3 * fd.abs(),
        "d_map[{entry}] = {}, finite difference {fd}",
        out.d_map[entry]
    );
}

/// The texel each corner of a point reads (`None` outside the map), in the kernel's float32
/// operations and corner order `(x0, y0), (x1, y0), (x0, y1), (x1, y1)`.
fn corner_texels(shape: MapShape, p: [f32; 2]) -> [Option<usize>; 4] {
    let (w, h) = (shape.width as i64, shape.height as i64);
    let xp = ((p[0] + 1.0) * shape.width as f32 - 1.0) * 0.5;
    let yp = ((p[1] + 1.0) * shape.height as f32 - 1.0) * 0.5;
    let x0 = xp.floor().clamp(-2.0, shape.width as f32 + 1.0) as i64;
    let y0 = yp.floor().clamp(-2.0, shape.height as f32 + 1.0) as i64;
    [(x0, y0), (x0 + 1, y0), (x0, y0 + 1), (x0 + 1, y0 + 1)]
        .map(|(x, y)| (x >= 0 && x < w && y >= 0 && y < h).then(|| (y * w + x) as usize))
}

#[test]
fn the_inverse_map_lists_each_texels_readers_in_point_order() {
    let (gpu, kernel) = gpu_and(GridSample::new);
    let mut rng = Rng::new(31);
    for (shape, n) in [
        (MapShape { channels: 1, height: 1, width: 1 }, 1usize),
        (MapShape { channels: 1, height: 7, width: 5 }, 0),
        (MapShape { channels: 1, height: 37, width: 29 }, 3000),
        (MapShape { channels: 1, height: 64, width: 64 }, 64 * 64),
    ] {
        let points = points_for(shape, n, &mut rng);
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        let buffer = upload(&gpu, &if n == 0 { vec![0.0; 2] } else { flat }, "points");
        let inverse = GridSampleInverse::new(&gpu, &kernel, shape.height, shape.width, n).unwrap();
        let [ranges, entries] = record_and_read(&gpu, [&inverse.texel_ranges, &inverse.sorted_entries], |rec| {
            kernel.record_inverse(rec, &buffer, &inverse)
        });
        let texels = shape.height * shape.width;
        let mut want = vec![Vec::new(); texels];
        for (s, p) in points.iter().enumerate() {
            for (k, texel) in corner_texels(shape, *p).into_iter().enumerate() {
                if let Some(t) = texel {
                    want[t].push((4 * s + k) as u32);
                }
            }
        }
        let listed: usize = want.iter().map(Vec::len).sum();
        for (t, want) in want.iter().enumerate() {
            let (first, end) = (ranges[2 * t] as usize, ranges[2 * t + 1] as usize);
            let got = if want.is_empty() { &[][..] } else { &entries[first..end] };
            assert_eq!(got, &want[..], "{shape:?}, N = {n}: texel {t} lists the wrong entries");
        }
        assert!(n == 0 || listed > 0, "{shape:?}: no corner inside the map, the check is vacuous");
    }
}

#[test]
fn the_map_gradient_past_65535_workgroups_and_run_to_run() {
    let (gpu, kernel) = gpu_and(GridSample::new);
    // 4.2M points: the inverse map's 16.8M entries take more than 65,535 workgroups of 256.
    let shape = MapShape { channels: 2, height: 37, width: 29 };
    let n = (65_536 * 256) / 4 + 1000;
    let mut rng = Rng::new(65);
    let map = centred(&mut rng, shape.len());
    let points = points_for(shape, n, &mut rng);
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    let d_samples = centred(&mut rng, shape.channels * n);
    let first = run(&gpu, &kernel, &map, shape, &flat, &d_samples);
    let map64 = f64s(&map);
    let p64: Vec<[f64; 2]> = points.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
    let d64 = f64s(&d_samples);
    let (want, _) = grid_sample_backward_cpu(&map64, shape, &p64, &d64);
    // Each texel sums ~15,000 terms of either sign in float32.
    assert_close("d_map past 65,535 workgroups", &first.d_map, &f32s(&want), 2e-3, 1e-3);
    let second = run(&gpu, &kernel, &map, shape, &flat, &d_samples);
    assert!(
        first.d_map.iter().zip(&second.d_map).all(|(a, b)| a.to_bits() == b.to_bits())
            && first.d_points.iter().zip(&second.d_points).all(|(a, b)| a.to_bits() == b.to_bits()),
        "two runs of the adjoint on the same inputs differ"
    );
}
