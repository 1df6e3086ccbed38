//! The reference renderer against analytic cases.

use glam::Vec3;
use texavatars::camera::Camera;
use texavatars::render_ref::{render, Mesh, Settings, Texture};

const W: u32 = 64;
const H: u32 = 64;
const F: f32 = 100.0;

/// Camera at the origin looking down +z (identity extrinsics), principal point centred.
fn camera() -> Camera {
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    Camera { id: "c".into(), width: W, height: H, fx: F, fy: F, cx: 32.0, cy: 32.0, world_to_camera: m }
}

fn flat(ssaa: u32) -> Settings {
    Settings {
        ssaa,
        background: [0.0, 0.0, 1.0],
        ambient: 1.0,
        diffuse: 0.0,
        cull_backfaces: false,
        threads: 2,
        ..Settings::default()
    }
}

/// A quad at depth z whose pixel-space corners are (x0, y0)–(x1, y1); UV (0,1) at the top left.
/// Winding makes its normal point at the camera (−z).
fn quad(x0: f32, y0: f32, x1: f32, y1: f32, z: f32) -> (Vec<Vec3>, Vec<[u32; 3]>, Vec<[f32; 2]>) {
    let back = |px: f32, py: f32| Vec3::new((px - 32.0) * z / F, (py - 32.0) * z / F, z);
    let p = vec![back(x0, y0), back(x1, y0), back(x1, y1), back(x0, y1)];
    let uv = vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
    (p, vec![[0, 2, 1], [0, 3, 2]], uv)
}

fn quadrant_texture() -> (Texture, [[f32; 3]; 4]) {
    let cols = [[0.9, 0.1, 0.1], [0.1, 0.8, 0.2], [0.2, 0.3, 0.7], [0.6, 0.6, 0.1]];
    let mut t = Vec::new();
    for r in 0..8 {
        for c in 0..8 {
            t.push(cols[(r / 4) * 2 + c / 4]);
        }
    }
    (Texture::new(8, 8, t), cols)
}

fn close(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn textured_quad_covers_exact_pixels_with_texture_orientation() {
    let (p, f, uv) = quad(16.0, 20.0, 48.0, 44.0, 2.0);
    let mesh = Mesh { positions: &p, faces: &f, uvs: &uv, face_uvs: &f };
    let (tex, cols) = quadrant_texture();
    let img = render(&mesh, &tex, &camera(), &flat(4));
    for i in 0..H as usize {
        for j in 0..W as usize {
            let px = img.at(i, j);
            if !(16..48).contains(&j) || !(20..44).contains(&i) {
                assert_eq!(px, [0.0, 0.0, 1.0], "pixel ({i},{j}) outside the quad");
                continue;
            }
            // Away from the quadrant boundaries (texel centres ±1 texel) the texture is constant.
            let (ti, tj) = (i - 20, j - 16);
            if (ti as i32 - 12).abs() < 6 || (tj as i32 - 16).abs() < 8 {
                continue;
            }
            // Texture row 0 (top quadrants) is at v = 1, which the quad puts at the image top.
            let q = (ti / 12) * 2 + tj / 16;
            assert!(close(px, cols[q], 1e-5), "pixel ({i},{j}) = {px:?}, want {:?}", cols[q]);
        }
    }
    // No crack along the shared diagonal: every interior pixel is covered by some face.
    let covered = img.pixels.iter().filter(|p| **p != [0.0, 0.0, 1.0]).count();
    assert_eq!(covered, 32 * 24);
}

#[test]
fn partially_covered_pixels_average_their_samples() {
    // Right edge at x = 40.5: pixel column 40 has half its samples inside.
    let (p, f, uv) = quad(8.0, 8.0, 40.5, 56.0, 3.0);
    let mesh = Mesh { positions: &p, faces: &f, uvs: &uv, face_uvs: &f };
    let img = render(&mesh, &Texture::constant([1.0, 1.0, 1.0]), &camera(), &flat(4));
    for i in 8..56 {
        assert!(close(img.at(i, 40), [0.5, 0.5, 1.0], 1e-6), "row {i}: {:?}", img.at(i, 40));
        assert_eq!(img.at(i, 39), [1.0, 1.0, 1.0]);
        assert_eq!(img.at(i, 41), [0.0, 0.0, 1.0]);
    }
}

#[test]
fn perspective_correct_interpolation_on_a_tilted_plane() {
    // Plane x = z/2 − 1 from z = 1 to z = 3, u = (z − 1)/2; texture R = u exactly (a linear
    // ramp reproduces under bilinear filtering), so each sample's R is the analytic u of the
    // ray through it.
    let tex = Texture::new(64, 1, (0..64).map(|c| [(c as f32 + 0.5) / 64.0, 0.0, 0.0]).collect());
    let at = |s: f32, y: f32| {
        let z = 1.0 + 2.0 * s;
        Vec3::new(z / 2.0 - 1.0, y * z, z)
    };
    let p = vec![at(0.0, -0.25), at(1.0, -0.25), at(1.0, 0.25), at(0.0, 0.25)];
    let uv = vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
    let f = vec![[0, 2, 1], [0, 3, 2]];
    let mesh = Mesh { positions: &p, faces: &f, uvs: &uv, face_uvs: &f };
    let s = 3u32;
    let img = render(&mesh, &tex, &camera(), &flat(s));
    let mut checked = 0;
    let mut worst_affine = 0.0f32;
    for i in 26..38usize {
        for j in 0..W as usize {
            let mut expect = 0.0;
            let mut inside = true;
            for _row_sample in 0..s {
                for b in 0..s {
                    let x = j as f32 + (b as f32 + 0.5) / s as f32;
                    let dx = (x - 32.0) / F;
                    let z = 1.0 / (0.5 - dx);
                    let u = (z - 1.0) / 2.0;
                    inside &= u > 0.05 && u < 0.95;
                    expect += u / (s * s) as f32;
                }
            }
            if !inside {
                continue;
            }
            let got = img.at(i, j)[0];
            assert!((got - expect).abs() < 2e-4, "pixel ({i},{j}): {got} vs {expect}");
            // What screen-space (affine) interpolation would give, to show the test can tell.
            let (x0, x1) = (32.0 + F * (-0.5), 32.0 + F * (0.5 / 3.0));
            let affine = ((j as f32 + 0.5 - x0) / (x1 - x0)).clamp(0.0, 1.0);
            worst_affine = worst_affine.max((affine - expect).abs());
            checked += 1;
        }
    }
    assert!(checked > 100, "checked {checked} pixels");
    assert!(worst_affine > 0.05, "the case must separate perspective from affine ({worst_affine})");
}

#[test]
fn nearer_surface_occludes_regardless_of_order() {
    let (mut p, mut f, mut uv) = quad(20.0, 20.0, 44.0, 44.0, 2.0);
    let (p2, f2, uv2) = quad(8.0, 8.0, 56.0, 56.0, 4.0);
    let n = p.len() as u32;
    p.extend(p2);
    uv.extend(uv2);
    // Far quad: v in [0, 0.4] → green bottom half of the texture; near: v in [0.6, 1], red
    // top half (bilinear filtering stays inside each half).
    for t in uv.iter_mut().skip(4) {
        t[1] *= 0.4;
    }
    for t in uv.iter_mut().take(4) {
        t[1] = 0.6 + 0.4 * t[1];
    }
    f.extend(f2.iter().map(|t| t.map(|i| i + n)));
    let tex = Texture::new(1, 8, (0..8).map(|r| if r < 4 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] }).collect());
    let mut reversed = f.clone();
    reversed.reverse();
    for faces in [&f, &reversed] {
        let mesh = Mesh { positions: &p, faces, uvs: &uv, face_uvs: faces };
        let img = render(&mesh, &tex, &camera(), &flat(2));
        assert_eq!(img.at(32, 32), [1.0, 0.0, 0.0], "near quad in front");
        assert_eq!(img.at(10, 10), [0.0, 1.0, 0.0], "far quad where uncovered");
        assert_eq!(img.at(2, 2), [0.0, 0.0, 1.0], "background");
        assert_eq!(img.at(21, 43), [1.0, 0.0, 0.0]);
        assert_eq!(img.at(19, 43), [0.0, 1.0, 0.0]);
    }
}

#[test]
fn lambert_shading_and_backface_culling() {
    let (p, f, uv) = quad(16.0, 16.0, 48.0, 48.0, 2.0);
    let mesh = Mesh { positions: &p, faces: &f, uvs: &uv, face_uvs: &f };
    let tex = Texture::constant([0.8, 0.6, 0.4]);
    // Light 60° off the quad normal (−z): cos = 0.5.
    let light = Vec3::new(0.0, -(60f32.to_radians().sin()), -(60f32.to_radians().cos()));
    let s = Settings {
        ssaa: 1,
        background: [0.0; 3],
        light_dir: light,
        ambient: 0.2,
        diffuse: 0.6,
        cull_backfaces: true,
        threads: 1,
        near: 0.01,
    };
    let img = render(&mesh, &tex, &camera(), &s);
    let shade = 0.2 + 0.6 * 0.5;
    assert!(close(img.at(32, 32), [0.8 * shade, 0.6 * shade, 0.4 * shade], 1e-5), "{:?}", img.at(32, 32));
    // The same quad wound the other way faces away and is culled.
    let back: Vec<[u32; 3]> = f.iter().map(|t| [t[0], t[2], t[1]]).collect();
    let mesh = Mesh { positions: &p, faces: &back, uvs: &uv, face_uvs: &back };
    assert_eq!(render(&mesh, &tex, &camera(), &s).at(32, 32), [0.0; 3]);
}

#[test]
fn thread_count_does_not_change_the_image() {
    let (p, f, uv) = quad(3.3, 5.1, 60.2, 50.7, 2.5);
    let mesh = Mesh { positions: &p, faces: &f, uvs: &uv, face_uvs: &f };
    let (tex, _) = quadrant_texture();
    let a = render(&mesh, &tex, &camera(), &Settings { threads: 1, ..flat(3) });
    let b = render(&mesh, &tex, &camera(), &Settings { threads: 3, ..flat(3) });
    assert_eq!(a, b);
}
