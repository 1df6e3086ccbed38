//! Mip-Splatting's 3D smoothing filter: the float64 CPU reference's adjoint against central
//! differences, the GPU's rates, filter and adjoint against it at edge sizes up to more than
//! 65,535 workgroups, the fallbacks of the rate (seen by no camera, in front of none), and the
//! filter's meaning (a large Gaussian keeps its opacity, one far below the finest pixel grows to
//! it and dims).

use engine::kernels::splat::filter3d::{Filter3d, FilterCameras, FilterGaussians, FILTER3D_VARIANCE_SCALE};
use engine::kernels::splat::filter3d_cpu::{filter_backward_cpu, filter_cpu, rate_cpu};
use engine::kernels::splat::ProjectCamera;
use texavatars_tests::{
    alloc, assert_close, assert_derivative, central_difference, gpu, record_and_read, upload, Gpu, Rng,
};

const S: f64 = FILTER3D_VARIANCE_SCALE as f64;

fn uniform(rng: &mut Rng) -> f64 {
    f64::from(rng.next_u32() >> 8) / f64::from(1u32 << 24)
}

/// Three cameras around the origin, one of them looking away from it; 64×48 images.
fn cameras() -> Vec<ProjectCamera> {
    let at = |angle: f32, distance: f32, focal: f32| {
        let (s, c) = (angle.sin(), angle.cos());
        let view = [[c, 0.0, -s, 0.0], [0.0, 1.0, 0.0, 0.0], [s, 0.0, c, distance], [0.0, 0.0, 0.0, 1.0]];
        ProjectCamera::new(view, focal, 0.9 * focal, 32.0, 24.0, 64, 48)
    };
    // The second camera's own near plane cuts through the scene: each camera's is its own.
    let mut second = at(0.5, 2.5, 90.0);
    second.near = 2.3;
    vec![at(0.0, 2.0, 60.0), second, at(std::f32::consts::PI, -4.0, 60.0)]
}

/// A random covariance of about `scale²`, positive definite, rounded to float32.
fn covariance(rng: &mut Rng, scale: f64) -> [f64; 6] {
    let a: Vec<f64> = (0..9).map(|_| (uniform(rng) - 0.5) * scale).collect();
    let m = |r: usize, c: usize| {
        (0..3).map(|k| a[3 * r + k] * a[3 * c + k]).sum::<f64>() + if r == c { 0.05 * scale * scale } else { 0.0 }
    };
    [m(0, 0), m(0, 1), m(0, 2), m(1, 1), m(1, 2), m(2, 2)].map(|v| f64::from(v as f32))
}

/// `n` Gaussians: means planar `[3][N]` around the origin (some behind every camera, far off),
/// covariances planar `[6][N]` from 1e-3 to 1e-1 in scale, opacities.
fn scene(rng: &mut Rng, n: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut means = vec![0.0f32; 3 * n];
    let mut cov = vec![0.0f32; 6 * n];
    let mut opacities = vec![0.0f32; n];
    for i in 0..n {
        let far = if i % 23 == 0 { 40.0 } else { 1.0 };
        for k in 0..3 {
            means[k * n + i] = ((uniform(rng) - 0.5) * far) as f32;
        }
        let size = 10f64.powf(-3.0 + 2.0 * uniform(rng));
        let c = covariance(rng, size);
        for k in 0..6 {
            cov[k * n + i] = c[k] as f32;
        }
        opacities[i] = (0.05 + 0.9 * uniform(rng)) as f32;
    }
    (means, cov, opacities)
}

fn column<const K: usize>(planes: &[f32], n: usize, i: usize) -> [f64; K] {
    std::array::from_fn(|k| f64::from(planes[k * n + i]))
}

#[test]
fn cpu_adjoint_matches_central_differences() {
    let mut rng = Rng::new(5);
    let mut dimmed = 0;
    for i in 0..60 {
        let size = 10f64.powf(-2.5 + 1.5 * uniform(&mut rng));
        let c = covariance(&mut rng, size);
        let (opacity, rate) = (0.2 + 0.7 * uniform(&mut rng), 20.0 + 60.0 * uniform(&mut rng));
        let d_cov: [f64; 6] = std::array::from_fn(|_| uniform(&mut rng) - 0.5);
        let d_op = uniform(&mut rng) - 0.5;
        let objective = |c: [f64; 6], o: f64| {
            let (fc, fo) = filter_cpu(c, o, rate, S);
            (0..6).map(|k| fc[k] * d_cov[k]).sum::<f64>() + fo * d_op
        };
        let (gc, go) = filter_backward_cpu(c, opacity, rate, S, (d_cov, d_op));
        dimmed += usize::from(filter_cpu(c, opacity, rate, S).1 < 0.95 * opacity);
        let h = 1e-4 * c[0].abs().max(c[3].abs()).max(c[5].abs());
        for (k, &analytic) in gc.iter().enumerate() {
            let fd = central_difference(&c, k, h, |c| objective(*c, opacity));
            assert_derivative(format_args!("case {i} d_cov[{k}]"), analytic, fd, 1e-5);
        }
        let fd = central_difference(&[opacity], 0, 1e-6, |o| objective(c, o[0]));
        assert_derivative(format_args!("case {i} d_opacity"), go, fd, 1e-6);
    }
    assert!(dimmed > 10, "only {dimmed} cases the filter dims: its derivative would go unchecked");
}

/// The rate's three cases, and the filter's meaning.
#[test]
fn rates_fall_back_and_the_filter_bounds_the_size() {
    let cams = cameras();
    // In front of cameras 0 and 1 and inside both images: the finer one's rate.
    let seen = rate_cpu([0.0, 0.0, 0.0], &cams);
    assert!((seen - 90.0 / 2.5).abs() < 1e-9, "{seen}");
    // In front of camera 0 only, far outside its image: its rate, the in-front fallback.
    let aside = rate_cpu([30.0, 0.0, 0.0], &cams[..1]);
    assert!((aside - 60.0 / 2.0).abs() < 1e-9, "{aside}");
    // Behind every camera: no filter.
    let only_first = &cams[..1];
    assert_eq!(rate_cpu([0.0, 0.0, -5.0], only_first), 0.0);
    assert_eq!(filter_cpu([1e-6, 0.0, 0.0, 1e-6, 0.0, 1e-6], 0.5, 0.0, S), ([1e-6, 0.0, 0.0, 1e-6, 0.0, 1e-6], 0.5));
    // Far larger than the finest pixel's footprint (1/30): unchanged opacity; far smaller: grown
    // to the footprint and dimmed by about the volume ratio.
    let footprint = S / (30.0f64 * 30.0);
    let (_, large) = filter_cpu([1.0, 0.0, 0.0, 1.0, 0.0, 1.0], 0.8, 30.0, S);
    assert!(large > 0.8 * 0.999, "{large}");
    let tiny = 1e-3 * footprint;
    let (grown, dimmed) = filter_cpu([tiny, 0.0, 0.0, tiny, 0.0, tiny], 0.8, 30.0, S);
    assert!(grown[0] > footprint && dimmed < 0.8 * 1e-3, "{grown:?} {dimmed}");
}

/// GPU rates, filter and adjoint for `n` Gaussians against the CPU reference at every
/// `stride`-th one.
fn check(gpu: &Gpu, filter: &Filter3d, n: usize, seed: u64, stride: usize) {
    let mut rng = Rng::new(seed);
    let (means, cov, opacities) = scene(&mut rng, n);
    let cams = cameras();
    let table = FilterCameras::new(gpu, &cams).unwrap();
    let d_cov: Vec<f32> = (0..6 * n).map(|_| (uniform(&mut rng) - 0.5) as f32).collect();
    let d_op: Vec<f32> = (0..n).map(|_| (uniform(&mut rng) - 0.5) as f32).collect();
    let up = |v: &[f32], name: &str| upload(gpu, if v.is_empty() { &[0.0] } else { v }, name);
    let (mb, cb, ob, gcb, gob) =
        (up(&means, "means"), up(&cov, "cov"), up(&opacities, "opacities"), up(&d_cov, "d_f_cov"), up(&d_op, "d_f_op"));
    let len = |k: usize| (k * n).max(1);
    let (rates, fc, fo, dc, dop) = (
        alloc(gpu, len(1), "rates"),
        alloc(gpu, len(6), "f_cov"),
        alloc(gpu, len(1), "f_op"),
        alloc(gpu, len(6), "d_cov"),
        alloc(gpu, len(1), "d_op"),
    );
    let input = FilterGaussians { covariances: &cb, opacities: &ob };
    let [r, fc_v, fo_v, dc_v, do_v] = record_and_read(gpu, [&rates, &fc, &fo, &dc, &dop], |rec| {
        filter.record(rec, &mb, &table, input, &rates, FilterGaussians { covariances: &fc, opacities: &fo }, n);
        let d_out = FilterGaussians { covariances: &gcb, opacities: &gob };
        filter.record_backward(rec, input, &rates, d_out, FilterGaussians { covariances: &dc, opacities: &dop }, n);
    });
    let mut cases = [0usize; 3];
    for i in (0..n).step_by(stride.max(1)).chain(n.checked_sub(1)) {
        let p = column::<3>(&means, n, i);
        let rate = rate_cpu(p, &cams);
        cases[if rate == 0.0 {
            0
        } else if rate_cpu(p, &cams[..2]) == rate {
            1
        } else {
            2
        }] += 1;
        assert_close(&format!("rate {i}"), &r[i..=i], &[rate as f32], 1e-5, 1e-5);
        // The GPU's own rate, so that a rate at an ulp's difference does not move the reference.
        let rate = f64::from(r[i]);
        let (c, o) = (column::<6>(&cov, n, i), f64::from(opacities[i]));
        let (want_c, want_o) = filter_cpu(c, o, rate, S);
        let got_c: Vec<f32> = (0..6).map(|k| fc_v[k * n + i]).collect();
        let scale = want_c.iter().fold(0.0f64, |a, x| a.max(x.abs())) as f32;
        assert_close(&format!("filtered cov {i}"), &got_c, &want_c.map(|x| x as f32), 1e-6 * scale, 1e-4);
        assert_close(&format!("filtered opacity {i}"), &fo_v[i..=i], &[want_o as f32], 1e-6, 1e-4);
        let upstream = (column::<6>(&d_cov, n, i), f64::from(d_op[i]));
        let (want_dc, want_do) = filter_backward_cpu(c, o, rate, S, upstream);
        let got_dc: Vec<f32> = (0..6).map(|k| dc_v[k * n + i]).collect();
        let scale = want_dc.iter().fold(0.0f64, |a, x| a.max(x.abs())) as f32;
        assert_close(&format!("d_cov {i}"), &got_dc, &want_dc.map(|x| x as f32), 1e-4 + 2e-3 * scale, 2e-3);
        assert_close(&format!("d_opacity {i}"), &do_v[i..=i], &[want_do as f32], 1e-6, 1e-4);
    }
    if n > 500 {
        assert!(cases.iter().all(|&c| c > 0), "rate cases (none, seen by the first two, the third only): {cases:?}");
    }
}

#[test]
fn gpu_matches_cpu_at_edge_sizes() {
    let gpu = gpu();
    let filter = Filter3d::new(&gpu, FILTER3D_VARIANCE_SCALE).unwrap();
    for (seed, n) in [(1u64, 0usize), (2, 1), (3, 63), (4, 65), (5, 3001)] {
        check(&gpu, &filter, n, seed, 1);
    }
}

#[test]
fn filter_past_65535_workgroups() {
    let gpu = gpu();
    let filter = Filter3d::new(&gpu, FILTER3D_VARIANCE_SCALE).unwrap();
    let n = 65_536 * engine::kernels::splat::filter3d::FILTER3D_WORKGROUP + 77;
    check(&gpu, &filter, n, 9, 9973);
}

/// A variance scale of 0 passes every Gaussian through bit for bit; a negative or non-finite one,
/// and no cameras, are refused naming the problem.
#[test]
fn zero_passes_through_and_bad_constants_are_refused() {
    let gpu = gpu();
    for bad in [-0.1f32, f32::NAN, f32::INFINITY] {
        let e = Filter3d::new(&gpu, bad).unwrap_err().to_string();
        assert!(e.contains("variance scale") && e.contains("finite and ≥ 0"), "{bad}: {e}");
    }
    assert!(FilterCameras::new(&gpu, &[]).unwrap_err().to_string().contains("needs the training cameras"));
    for (k, set) in [(0usize, 0.0f32), (2, -60.0), (1, f32::NAN)] {
        let mut cams = cameras();
        cams[k].fy = set;
        let e = FilterCameras::new(&gpu, &cams).unwrap_err().to_string();
        assert!(e.contains(&format!("camera {k} has")) && e.contains("must be finite and > 0"), "{e}");
    }
    let mut cams = cameras();
    cams[2].near = f32::INFINITY;
    assert!(FilterCameras::new(&gpu, &cams).unwrap_err().to_string().contains("camera 2 has"));
    let filter = Filter3d::new(&gpu, 0.0).unwrap();
    let n = 100;
    let (means, cov, opacities) = scene(&mut Rng::new(3), n);
    let table = FilterCameras::new(&gpu, &cameras()).unwrap();
    let (mb, cb, ob) = (upload(&gpu, &means, "means"), upload(&gpu, &cov, "cov"), upload(&gpu, &opacities, "op"));
    let (rates, fc, fo) = (alloc(&gpu, n, "rates"), alloc(&gpu, 6 * n, "f_cov"), alloc(&gpu, n, "f_op"));
    let [fc_v, fo_v] = record_and_read(&gpu, [&fc, &fo], |rec| {
        let out = FilterGaussians { covariances: &fc, opacities: &fo };
        filter.record(rec, &mb, &table, FilterGaussians { covariances: &cb, opacities: &ob }, &rates, out, n);
    });
    assert!(fc_v.iter().map(|x| x.to_bits()).eq(cov.iter().map(|x| x.to_bits())), "covariances changed");
    assert!(fo_v.iter().map(|x| x.to_bits()).eq(opacities.iter().map(|x| x.to_bits())), "opacities changed");
}
