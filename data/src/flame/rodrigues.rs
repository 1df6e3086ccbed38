//! Axis-angle to rotation matrix (Rodrigues' formula), float64.
//!
//! Input: an axis-angle vector `r` (angle `|r|` in radians about `r/|r|`). Output: the
//! row-major 3×3 rotation `R = I + sin θ K + (1 − cos θ) K²`, `K` the cross-product matrix
//! of the unit axis. The zero vector gives the identity exactly. No epsilon is added to
//! the angle (some PyTorch ports add 1e-8, which moves results by ~1e-8 relative; the
//! reference vectors were made without it).

pub fn rodrigues(r: [f64; 3]) -> [[f64; 3]; 3] {
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if theta == 0.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let [x, y, z] = r.map(|c| c / theta);
    let (s, c) = theta.sin_cos();
    let k = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]];
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let k2: f64 = (0..3).map(|l| k[i][l] * k[l][j]).sum();
            m[i][j] = f64::from(u8::from(i == j)) + s * k[i][j] + (1.0 - c) * k2;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::rodrigues;

    #[test]
    fn quarter_turn_about_z_and_orthonormality() {
        let r = rodrigues([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let e = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        for i in 0..3 {
            for j in 0..3 {
                assert!((r[i][j] - e[i][j]).abs() < 1e-15, "{r:?}");
            }
        }
        let r = rodrigues([0.3, -1.1, 0.7]);
        for i in 0..3 {
            for j in 0..3 {
                let d: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                assert!((d - f64::from(u8::from(i == j))).abs() < 1e-14);
            }
        }
        assert_eq!(rodrigues([0.0; 3]), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    }
}
