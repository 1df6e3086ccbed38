//! The mouth on any dataset of tracked meshes, for the sheet's zoom: the 1 % of template
//! vertices whose positions vary most over the dataset's frames once each frame's rigid motion is
//! taken out (a least-squares rotation and translation onto the template) — expressions move the
//! jaw and lips far more than anything else on a face — and their centroid projected into a view.

use glam::{DMat3, DVec3};

use crate::dataset::Dataset;

/// The orthogonal factor of `m`'s polar decomposition (Newton's iteration `Q ← (Q + Q⁻ᵀ)/2`),
/// the rotation closest to `m`.
fn closest_rotation(m: DMat3) -> DMat3 {
    let mut q = m;
    for _ in 0..30 {
        if q.determinant().abs() < 1e-300 {
            return DMat3::IDENTITY;
        }
        q = (q + q.inverse().transpose()) * 0.5;
    }
    q
}

/// The mouth's template vertices (module docs): the 1 % of `rest`'s vertices (at least one)
/// whose positions in `frames` vary most once each frame's rigid motion is taken out.
pub fn most_deforming(rest: &[[f32; 3]], frames: &[&[[f32; 3]]]) -> Vec<usize> {
    let to64 = |p: &[f32; 3]| DVec3::new(p[0].into(), p[1].into(), p[2].into());
    let rest: Vec<DVec3> = rest.iter().map(to64).collect();
    let v = rest.len();
    if v == 0 || frames.is_empty() {
        return Vec::new();
    }
    let rest_centre = rest.iter().copied().sum::<DVec3>() / v as f64;
    let (mut sum, mut sum_sq) = (vec![DVec3::ZERO; v], vec![0.0; v]);
    for frame in frames {
        let x: Vec<DVec3> = frame.iter().map(to64).collect();
        let centre = x.iter().copied().sum::<DVec3>() / v as f64;
        // R minimizes Σ |R (x − c) − (y − c_y)|²: the orthogonal polar factor of Σ (y − c_y)(x − c)ᵀ.
        let mut h = DMat3::ZERO;
        for (xi, yi) in x.iter().zip(&rest) {
            let (a, b) = (*xi - centre, *yi - rest_centre);
            h += DMat3::from_cols(b * a.x, b * a.y, b * a.z);
        }
        let r = closest_rotation(h);
        for (k, (xi, yi)) in x.iter().zip(&rest).enumerate() {
            let d = r * (*xi - centre) + rest_centre - *yi;
            sum[k] += d;
            sum_sq[k] += d.length_squared();
        }
    }
    let n = frames.len() as f64;
    let variance: Vec<f64> = (0..v).map(|k| sum_sq[k] / n - (sum[k] / n).length_squared()).collect();
    let mut order: Vec<usize> = (0..v).collect();
    order.sort_by(|&a, &b| variance[b].total_cmp(&variance[a]));
    order.truncate((v / 100).max(1));
    order
}

/// The mouth's pixel in view `(f, c)` at downscale `d`, when it is in front of the camera.
pub fn mouth_pixel(ds: &Dataset, mouth: &[usize], f: usize, c: usize, d: u32) -> Option<(f64, f64)> {
    if mouth.is_empty() {
        return None;
    }
    let vertices = &ds.frames[f].vertices;
    let centroid = mouth.iter().map(|&k| glam::Vec3::from(vertices[k])).sum::<glam::Vec3>() / mouth.len() as f32;
    let cam = &ds.cameras[c];
    let p = cam.to_camera(centroid);
    (p.z > 0.0).then(|| {
        let s = f64::from(d);
        (f64::from(cam.fx * p.x / p.z + cam.cx) / s, f64::from(cam.fy * p.y / p.z + cam.cy) / s)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rigid_motion_is_taken_out_and_the_deforming_part_found() {
        // A cloud of 400 points; frames move it rigidly and push points 0..4 (the "mouth") around.
        let mut state = 1u64;
        let mut unit = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f32 / (1u64 << 53) as f32 - 0.5
        };
        let rest: Vec<[f32; 3]> = (0..400).map(|_| [unit(), unit(), unit()]).collect();
        let frames: Vec<Vec<[f32; 3]>> = (0..12)
            .map(|t| {
                let r = glam::Mat3::from_euler(glam::EulerRot::XYZ, 0.3 * t as f32, -0.2 * t as f32, 0.1);
                let shift = glam::Vec3::new(t as f32, 2.0, -0.5 * t as f32);
                rest.iter()
                    .enumerate()
                    .map(|(k, p)| {
                        let mut q = glam::Vec3::from(*p);
                        if k < 4 {
                            q.y += 0.05 * ((t % 3) as f32 - 1.0);
                        }
                        (r * q + shift).to_array()
                    })
                    .collect()
            })
            .collect();
        let views: Vec<&[[f32; 3]]> = frames.iter().map(|f| f.as_slice()).collect();
        let mut found = most_deforming(&rest, &views);
        found.sort_unstable();
        assert_eq!(found, [0, 1, 2, 3], "1 % of 400 vertices: the four that deform");
        let r = closest_rotation(DMat3::from_cols_array(&[2.0, 0.1, 0.0, -0.1, 3.0, 0.0, 0.0, 0.0, 1.5]));
        assert!((r.transpose() * r - DMat3::IDENTITY).abs().to_cols_array().iter().all(|&e| e < 1e-12));
        assert!((r.determinant() - 1.0).abs() < 1e-12);
    }
}
