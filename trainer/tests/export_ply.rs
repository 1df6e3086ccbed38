//! The 3DGS PLY export: the covariance → (rotation, scales) decomposition reconstructs the
//! covariance, quaternions round-trip, files read back with the right count and values, and bad
//! Gaussians are refused without touching an existing file.

use texavatars::export::eigen::{quat_from_rotation, rotation_from_quat, sym_eigen, sym_from_six};
use texavatars::export::{
    decode_3dgs_ply, encode_3dgs_ply, write_3dgs_ply, Gaussians3d, PlyError, PLY_PROPERTIES, SH_DC,
};

struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
}

fn covariance(q: [f64; 4], log_scales: [f64; 3]) -> [[f64; 3]; 3] {
    let r = rotation_from_quat(q);
    let var = log_scales.map(|s| (2.0 * s).exp());
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| r[i][k] * var[k] * r[j][k]).sum();
        }
    }
    c
}

fn six(c: [[f64; 3]; 3]) -> [f64; 6] {
    [c[0][0], c[0][1], c[0][2], c[1][1], c[1][2], c[2][2]]
}

fn max_abs_diff(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> f64 {
    (0..9).map(|k| (a[k / 3][k % 3] - b[k / 3][k % 3]).abs()).fold(0.0, f64::max)
}

fn det(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

#[test]
fn eigen_decomposition_reconstructs_random_and_degenerate_covariances() {
    let mut rng = Rng(7);
    let mut cases: Vec<([f64; 4], [f64; 3])> = (0..500)
        .map(|_| {
            (
                [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)],
                [rng.range(-9.0, 2.0), rng.range(-9.0, 2.0), rng.range(-9.0, 2.0)],
            )
        })
        .collect();
    // Repeated eigenvalues (isotropic, and two equal axes) and the identity rotation.
    cases.push(([1.0, 0.0, 0.0, 0.0], [-1.0, -1.0, -1.0]));
    cases.push(([0.3, 0.1, -0.7, 0.2], [-2.0, -2.0, 0.5]));
    cases.push(([1.0, 0.0, 0.0, 0.0], [0.0, -3.0, -6.0]));
    for (i, (q, s)) in cases.into_iter().enumerate() {
        let c = covariance(q, s);
        let (values, r) = sym_eigen(c);
        assert!(values[0] >= values[1] && values[1] >= values[2], "case {i}: eigenvalues not descending: {values:?}");
        assert!((det(r) - 1.0).abs() < 1e-12, "case {i}: det R = {}", det(r));
        let rebuilt = {
            let mut m = [[0.0; 3]; 3];
            for a in 0..3 {
                for b in 0..3 {
                    m[a][b] = (0..3).map(|k| r[a][k] * values[k] * r[b][k]).sum();
                }
            }
            m
        };
        let scale = values[0].abs();
        assert!(
            max_abs_diff(rebuilt, c) <= 1e-12 * scale,
            "case {i}: reconstruction off by {:e} (scale {scale:e})",
            max_abs_diff(rebuilt, c)
        );
        let mut expected: Vec<f64> = s.iter().map(|x| (2.0 * x).exp()).collect();
        expected.sort_by(|a, b| b.total_cmp(a));
        for k in 0..3 {
            assert!(
                (values[k] - expected[k]).abs() <= 1e-12 * scale,
                "case {i}: eigenvalue {k}: {} vs {}",
                values[k],
                expected[k]
            );
        }
        // The quaternion of the eigenvector frame rebuilds the same rotation.
        let back = rotation_from_quat(quat_from_rotation(r));
        assert!(max_abs_diff(back, r) < 1e-12, "case {i}: quaternion round trip off by {:e}", max_abs_diff(back, r));
    }
}

#[test]
fn quaternions_round_trip_up_to_sign() {
    let mut rng = Rng(11);
    for i in 0..1000 {
        let q = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
        let back = quat_from_rotation(rotation_from_quat(q));
        for k in 0..4 {
            assert!((back[k] - sign * q[k] / n).abs() < 1e-12, "case {i}: {back:?} vs {q:?}");
        }
    }
}

fn random_gaussians(n: usize, seed: u64) -> (Gaussians3d, Vec<[[f64; 3]; 3]>) {
    let mut rng = Rng(seed);
    let mut g = Gaussians3d::default();
    let mut covs = Vec::new();
    for _ in 0..n {
        let q = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
        let c = covariance(q, [rng.range(-6.0, -1.0), rng.range(-6.0, -1.0), rng.range(-6.0, -1.0)]);
        g.means.push([rng.range(-1.0, 1.0) as f32, rng.range(-1.0, 1.0) as f32, rng.range(0.0, 3.0) as f32]);
        g.covariances.push(six(c).map(|x| x as f32));
        g.colors.push([rng.uniform() as f32, rng.uniform() as f32, rng.uniform() as f32]);
        g.opacities.push(rng.range(0.01, 0.99) as f32);
        covs.push(sym_from_six(six(c).map(|x| f64::from(x as f32))));
    }
    (g, covs)
}

#[test]
fn files_read_back_with_the_count_and_the_gaussians_written() {
    for n in [0usize, 1, 257] {
        let (g, covs) = random_gaussians(n, 3 + n as u64);
        let dir = std::env::temp_dir().join(format!("texavatars-ply-{}-{n}", std::process::id()));
        let path = dir.join("frame.ply");
        write_3dgs_ply(&path, &g).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let header_end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap();
        let header = std::str::from_utf8(&bytes[..header_end]).unwrap();
        assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
        assert!(header.contains(&format!("element vertex {n}\n")));
        for name in ["x", "f_dc_0", "f_rest_44", "opacity", "scale_2", "rot_3"] {
            assert!(header.contains(&format!("property float {name}\n")), "missing {name}");
        }
        let rows = decode_3dgs_ply(&bytes).unwrap();
        assert_eq!(rows.len(), n);
        for (i, p) in rows.iter().enumerate() {
            assert!(p.iter().all(|v| v.is_finite()), "Gaussian {i}: non-finite property");
            assert_eq!(&p[..3], &g.means[i]);
            for c in 0..3 {
                let rgb = 0.5 + SH_DC * f64::from(p[6 + c]);
                assert!((rgb - f64::from(g.colors[i][c])).abs() < 1e-6, "Gaussian {i}: colour {c}");
            }
            let base = PLY_PROPERTIES - 8;
            let opacity = 1.0 / (1.0 + (-f64::from(p[base])).exp());
            assert!((opacity - f64::from(g.opacities[i])).abs() < 1e-6, "Gaussian {i}: opacity {opacity}");
            let q = [p[base + 4], p[base + 5], p[base + 6], p[base + 7]].map(f64::from);
            let s = [p[base + 1], p[base + 2], p[base + 3]].map(f64::from);
            let rebuilt = covariance(q, s);
            let scale = covs[i].iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(
                max_abs_diff(rebuilt, covs[i]) <= 1e-5 * scale,
                "Gaussian {i}: covariance from the file off by {:e} (scale {scale:e})",
                max_abs_diff(rebuilt, covs[i])
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn bad_gaussians_are_refused_by_index_and_leave_the_old_file() {
    let (good, _) = random_gaussians(4, 5);
    let dir = std::env::temp_dir().join(format!("texavatars-ply-bad-{}", std::process::id()));
    let path = dir.join("frame.ply");
    write_3dgs_ply(&path, &good).unwrap();
    let before = std::fs::read(&path).unwrap();

    let mut nan = good.clone();
    nan.covariances[2][4] = f32::NAN;
    let e = write_3dgs_ply(&path, &nan).unwrap_err();
    assert!(matches!(e, PlyError::NonFinite { index: 2, what: "covariance" }), "{e}");
    assert!(e.to_string().contains("Gaussian 2"), "{e}");

    let mut inf = good.clone();
    inf.means[1][0] = f32::INFINITY;
    assert!(matches!(write_3dgs_ply(&path, &inf).unwrap_err(), PlyError::NonFinite { index: 1, what: "mean" }));

    let mut negative = good.clone();
    negative.covariances[3] = [-1.0, 0.0, 0.0, 1.0, 0.0, 1.0];
    let e = write_3dgs_ply(&path, &negative).unwrap_err();
    assert!(matches!(e, PlyError::NotPositive { index: 3, .. }), "{e}");

    let mut short = good.clone();
    short.opacities.pop();
    let e = encode_3dgs_ply(&short).unwrap_err();
    assert!(e.to_string().contains("3 opacities"), "{e}");

    assert_eq!(std::fs::read(&path).unwrap(), before, "a refused export changed the existing file");
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers.len(), 1, "temporary files left behind: {leftovers:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_flat_gaussian_gets_a_finite_log_scale() {
    let g = Gaussians3d {
        means: vec![[0.0; 3]],
        covariances: vec![[1e-2, 0.0, 0.0, 1e-2, 0.0, 0.0]],
        colors: vec![[0.2, 0.4, 0.6]],
        opacities: vec![1.0],
    };
    let rows = decode_3dgs_ply(&encode_3dgs_ply(&g).unwrap()).unwrap();
    assert!(rows[0].iter().all(|v| v.is_finite()), "{:?}", &rows[0][PLY_PROPERTIES - 8..]);
}
