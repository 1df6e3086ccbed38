//! The procedural head: topology, UV layout, facial structure, expressions, pose, texture.

use glam::Vec3;
use std::collections::HashSet;
use std::sync::OnceLock;
use texavatars::synth::{rig, Code, HeadModel, N_EXPR};

fn head() -> &'static HeadModel {
    static H: OnceLock<HeadModel> = OnceLock::new();
    // Default mesh resolution (what the dataset ships), small texture (painting is the slow part).
    H.get_or_init(|| HeadModel::new(3, 96, 80, 128, 0))
}

fn code(expr: &[(usize, f32)], pose: &[(usize, f32)]) -> Code {
    let mut c = Code { expression: vec![0.0; N_EXPR], pose: [0.0; 15] };
    for &(k, v) in expr {
        c.expression[k] = v;
    }
    for &(k, v) in pose {
        c.pose[k] = v;
    }
    c
}

/// Index of the rest vertex nearest to `target`.
fn nearest(p: &[Vec3], target: Vec3) -> usize {
    (0..p.len()).min_by(|&a, &b| (p[a] - target).length().total_cmp(&(p[b] - target).length())).unwrap()
}

#[test]
fn mesh_is_closed_outward_and_several_thousand_faces() {
    let m = &head().mesh;
    assert!(m.faces.len() > 5000, "{} faces", m.faces.len());
    let mut edges = HashSet::new();
    for f in &m.faces {
        for k in 0..3 {
            assert!(edges.insert((f[k], f[(k + 1) % 3])), "directed edge used twice: inconsistent orientation");
        }
    }
    for &(a, b) in &edges {
        assert!(edges.contains(&(b, a)), "edge {a}-{b} is a boundary: mesh not closed");
    }
    // Divergence theorem: positive enclosed volume means normals point outward.
    let vol: f32 = m
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| m.positions[i as usize]);
            a.dot(b.cross(c)) / 6.0
        })
        .sum();
    assert!(vol > 0.002 && vol < 0.01, "volume {vol} m³");
    let lo = m.positions.iter().fold(Vec3::splat(f32::MAX), |a, b| a.min(*b));
    let hi = m.positions.iter().fold(Vec3::splat(f32::MIN), |a, b| a.max(*b));
    let size = hi - lo;
    assert!((0.15..0.25).contains(&size.x), "width {}", size.x);
    assert!((0.28..0.40).contains(&size.y), "height with neck {}", size.y);
    assert!((0.17..0.26).contains(&size.z), "depth {}", size.z);
}

/// Rasterizes UV triangles onto an R×R texel grid with a tie rule that gives each texel
/// centre on a shared edge to exactly one triangle; returns per-texel coverage counts.
fn uv_coverage(uvs: &[[f32; 2]], tris: &[[u32; 3]], r: usize) -> Vec<u8> {
    let mut count = vec![0u8; r * r];
    for t in tris {
        let mut p = t.map(|i| (uvs[i as usize][0] as f64 * r as f64, uvs[i as usize][1] as f64 * r as f64));
        let area = (p[1].0 - p[0].0) * (p[2].1 - p[0].1) - (p[1].1 - p[0].1) * (p[2].0 - p[0].0);
        if area < 0.0 {
            p.swap(1, 2);
        }
        let e = [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])].map(|(a, b)| [a.1 - b.1, b.0 - a.0, a.0 * b.1 - b.0 * a.1]);
        let xs = p.map(|q| q.0);
        let ys = p.map(|q| q.1);
        let x0 = (xs.iter().cloned().fold(f64::MAX, f64::min) - 0.5).ceil().max(0.0) as usize;
        let x1 = ((xs.iter().cloned().fold(f64::MIN, f64::max) - 0.5).floor() as usize).min(r - 1);
        let y0 = (ys.iter().cloned().fold(f64::MAX, f64::min) - 0.5).ceil().max(0.0) as usize;
        let y1 = ((ys.iter().cloned().fold(f64::MIN, f64::max) - 0.5).floor() as usize).min(r - 1);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let inside = e.iter().all(|k| {
                    let w = k[0] * px + k[1] * py + k[2];
                    w > 0.0 || (w == 0.0 && (k[0] > 0.0 || (k[0] == 0.0 && k[1] > 0.0)))
                });
                if inside {
                    count[y * r + x] += 1;
                }
            }
        }
    }
    count
}

#[test]
fn uv_layout_has_no_overlaps() {
    let m = &head().mesh;
    assert!(m.uvs.iter().flatten().all(|v| (0.0..=1.0).contains(v)), "UVs leave [0,1]²");
    let r = 2048;
    let cov = uv_coverage(&m.uvs, &m.face_uvs, r);
    let twice = cov.iter().filter(|c| **c > 1).count();
    assert_eq!(twice, 0, "{twice} texels covered more than once");
    // The count must match the UV area, so the rasterizer above really covered the layout.
    let area: f64 = m
        .face_uvs
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| m.uvs[i as usize]);
            0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs() as f64
        })
        .sum();
    let covered = cov.iter().filter(|c| **c == 1).count() as f64 / (r * r) as f64;
    assert!(area > 0.9, "UV area {area}");
    assert!((covered - area).abs() < 0.005, "covered {covered} vs area {area}");
    // All UV triangles share one orientation (a flipped one would be a fold).
    let pos = m
        .face_uvs
        .iter()
        .filter(|t| {
            let [a, b, c] = t.map(|i| m.uvs[i as usize]);
            (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > 0.0
        })
        .count();
    assert_eq!(pos, m.face_uvs.len());
}

#[test]
fn overlap_check_detects_an_overlap() {
    let uvs = [[0.1, 0.1], [0.6, 0.1], [0.1, 0.6], [0.3, 0.3], [0.9, 0.3], [0.3, 0.9]];
    let cov = uv_coverage(&uvs, &[[0, 1, 2], [3, 4, 5]], 64);
    assert!(cov.iter().any(|c| *c > 1));
}

#[test]
fn face_has_nose_eye_sockets_lips_and_ears() {
    let p = &head().mesh.positions;
    let s = &head().shape;
    let front = |x: f32, y: f32| {
        // Frontmost surface point near (x, y).
        p.iter()
            .filter(|q| (q.x - x).abs() < 0.004 && (q.y - y).abs() < 0.004 && q.z > 0.0)
            .map(|q| q.z)
            .fold(f32::MIN, f32::max)
    };
    let tip = p.iter().fold(Vec3::splat(f32::MIN), |a, b| if b.z > a.z { *b } else { a });
    assert!(tip.x.abs() < 0.006 && (-0.025..0.0).contains(&tip.y), "most forward point {tip} is not the nose tip");
    assert!(front(0.0, -0.01) > front(0.03, -0.01) + 0.015, "nose sticks out of the cheeks");
    assert!(front(s.eye_x, s.eye_y + 0.012) < front(s.eye_x, 0.031) - 0.002, "upper socket sits behind the brow");
    assert!(front(0.0, -0.052) > front(0.0, -0.064) + 0.001, "lower lip in front of the fold below it");
    let widest = p.iter().fold(Vec3::ZERO, |a, b| if b.x.abs() > a.x.abs() { *b } else { a });
    assert!((-0.03..0.04).contains(&widest.y) && widest.z < 0.02, "widest point {widest} is not an ear");
}

#[test]
fn expressions_move_the_right_parts() {
    let h = head();
    let rest = &h.mesh.positions;
    let s = &h.shape;
    let chin = nearest(rest, Vec3::new(0.0, -0.085, 0.12));
    let open = h.vertices(&code(&[(0, 1.0)], &[]));
    assert!(rest[chin].y - open[chin].y > 0.01, "jaw open lowers the chin");
    // The mouth band sinks in: some vertex near the lips moves back by > 1 cm.
    let sink = (0..rest.len())
        .filter(|&v| rest[v].x.abs() < 0.01 && (rest[v].y + 0.046).abs() < 0.003)
        .map(|v| rest[v].z - open[v].z)
        .fold(f32::MIN, f32::max);
    assert!(sink > 0.01, "mouth cavity depth {sink}");
    let forehead = nearest(rest, Vec3::new(0.0, 0.05, 0.12));
    assert!((open[forehead] - rest[forehead]).length() < 1e-4, "jaw leaves the forehead");

    // Blink: the vertices inside the eye opening (centre column) are squeezed to a sliver,
    // so the lid skin above covers the eye; the other eye is untouched.
    let opening = |v: &[Vec3], x: f32| {
        let ys: Vec<f32> = (0..rest.len())
            .filter(|&i| (rest[i].x - x).abs() < 0.002 && (rest[i].y - s.eye_y).abs() < 0.005 && rest[i].z > 0.05)
            .map(|i| v[i].y)
            .collect();
        assert!(ys.len() >= 2, "eye column has {} vertices", ys.len());
        ys.iter().cloned().fold(f32::MIN, f32::max) - ys.iter().cloned().fold(f32::MAX, f32::min)
    };
    let blink = h.vertices(&code(&[(3, 1.0)], &[]));
    let (before, after) = (opening(rest, s.eye_x), opening(&blink, s.eye_x));
    assert!(after < 0.2 * before, "left eye closes: {after} vs {before}");
    assert!((opening(&blink, -s.eye_x) - opening(rest, -s.eye_x)).abs() < 1e-6, "right eye stays open");

    let corner = nearest(rest, Vec3::new(0.025, -0.046, 0.1));
    let smile = h.vertices(&code(&[(1, 1.0)], &[]));
    assert!(smile[corner].y - rest[corner].y > 0.003, "smile raises the mouth corner");
    let brow = nearest(rest, Vec3::new(s.eye_x, s.eye_y + 0.02, 0.1));
    let raise = h.vertices(&code(&[(2, 1.0)], &[]));
    assert!(raise[brow].y - rest[brow].y > 0.004, "brow raise lifts the brow");

    // Sneer is asymmetric: the left side moves, the right barely.
    let sneer = h.blendshape_norms(5);
    let (l, r) = sneer
        .iter()
        .zip(rest)
        .fold((0.0f32, 0.0f32), |(l, r), (d, p)| if p.x > 0.0 { (l.max(*d), r) } else { (l, r.max(*d)) });
    assert!(l > 0.003 && r < 0.1 * l, "sneer_left: left {l}, right {r}");
}

trait Norms {
    fn blendshape_norms(&self, k: usize) -> Vec<f32>;
}
impl Norms for HeadModel {
    fn blendshape_norms(&self, k: usize) -> Vec<f32> {
        self.rig.blendshape(k).iter().map(|d| d.length()).collect()
    }
}

#[test]
fn pose_rotations_behave() {
    let h = head();
    let rest = &h.mesh.positions;
    let g = h.vertices(&code(&[], &[(0, 0.3), (1, -0.4), (2, 0.2)]));
    // Global rotation is rigid.
    for (a, b) in [(0, 100), (5, 3000), (17, rest.len() - 1)] {
        let (d0, d1) = ((rest[a] - rest[b]).length(), (g[a] - g[b]).length());
        assert!((d0 - d1).abs() < 1e-5, "distance {d0} → {d1}");
    }
    let nose = nearest(rest, Vec3::new(0.0, -0.01, 0.13));
    assert!((g[nose] - rest[nose]).length() > 0.02);
    // Neck rotation moves the head but not the base of the neck.
    let n = h.vertices(&code(&[], &[(4, 0.4)]));
    let base = nearest(rest, Vec3::new(0.0, -0.19, 0.03));
    assert!((n[base] - rest[base]).length() < 1e-6);
    assert!((n[nose] - rest[nose]).length() > 0.02);
    // Eye rotation moves the iris sideways and leaves the nose alone.
    let s = &h.shape;
    let iris = nearest(rest, Vec3::new(s.eye_x, s.eye_y, 0.1));
    let e = h.vertices(&code(&[], &[(10, 0.3)]));
    assert!((e[iris] - rest[iris]).x.abs() > 0.001);
    assert!((e[nose] - rest[nose]).length() < 1e-6);
    // Jaw pose opens the mouth like the jaw blendshape.
    let chin = nearest(rest, Vec3::new(0.0, -0.085, 0.12));
    let j = h.vertices(&code(&[], &[(6, 0.3)]));
    assert!(rest[chin].y - j[chin].y > 0.01);
}

#[test]
fn brow_raise_darkens_forehead_texture_only() {
    let h = head();
    let t0 = h.albedo(&[0.0; N_EXPR]);
    let mut e = vec![0.0; N_EXPR];
    e[2] = 1.0;
    let t1 = h.albedo(&e);
    let lum = |t: &[f32; 3]| t[0] + t[1] + t[2];
    let changed: Vec<usize> = (0..t0.texels.len()).filter(|&i| t0.texels[i] != t1.texels[i]).collect();
    assert!(!changed.is_empty());
    assert!(changed.iter().all(|&i| lum(&t1.texels[i]) <= lum(&t0.texels[i])), "wrinkles only darken");
    let drop: f32 =
        changed.iter().map(|&i| lum(&t0.texels[i]) - lum(&t1.texels[i])).sum::<f32>() / changed.len() as f32;
    assert!(drop > 0.05, "mean darkening {drop}");
    // Changed texels are on the forehead: the upper middle of the UV chart (front = u ≈ 0.5).
    let n = t0.width;
    for &i in &changed {
        let (r, c) = (i / n, i % n);
        let (u, v) = ((c as f32 + 0.5) / n as f32, 1.0 - (r as f32 + 0.5) / n as f32);
        assert!((u - 0.5).abs() < 0.2 && v > 0.5, "texel at uv ({u}, {v}) changed");
    }
}

#[test]
fn open_mouth_shows_a_dark_interior_to_the_frontal_camera() {
    let h = head();
    let cams = rig::cameras(160, 160);
    let cam = &cams[7];
    let settings = texavatars::render_ref::Settings { ssaa: 2, ..Default::default() };
    let dark = |c: &Code| {
        let img = h.render(&h.vertices(c), &h.albedo(&c.expression), cam, &settings);
        img.pixels.iter().filter(|p| p[0] < 0.45 && p[1] < 0.2 && p[0] > p[1] + 0.05).count()
    };
    let closed = dark(&code(&[], &[]));
    let open = dark(&code(&[(0, 1.0)], &[]));
    assert!(open > closed + 25, "mouth-interior pixels: closed {closed}, open {open}");
}

#[test]
fn head_is_deterministic_and_seeded() {
    let a = HeadModel::new(11, 32, 24, 32, 1);
    let b = HeadModel::new(11, 32, 24, 32, 2);
    let c = HeadModel::new(12, 32, 24, 32, 1);
    assert_eq!(a.mesh.positions, b.mesh.positions);
    assert_eq!(a.texture.base, b.texture.base);
    assert_ne!(a.mesh.positions, c.mesh.positions);
    assert_ne!(a.texture.base, c.texture.base);
}

/// Area (m²) and smallest angle (degrees) of every triangle of `faces` over vertices `v`.
fn face_quality(v: &[Vec3], faces: &[[u32; 3]]) -> Vec<(f32, f32)> {
    faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| v[i as usize].as_dvec3());
            let area = 0.5 * (b - a).cross(c - a).length();
            let ang = |p: glam::DVec3, q: glam::DVec3, r: glam::DVec3| (q - p).angle_between(r - p).to_degrees();
            let min_angle = ang(a, b, c).min(ang(b, c, a)).min(ang(c, a, b));
            (area as f32, if min_angle.is_nan() { 0.0 } else { min_angle as f32 })
        })
        .collect()
}

/// Codes that stress the mesh: rest, the jaw fully open (blendshape and pose), every
/// expression component at the free sequence's peak (±1) alone and on top of strong poses.
fn stress_codes() -> Vec<Code> {
    let strong =
        [(0, 0.2), (1, 0.38), (2, 0.1), (3, 0.25), (4, -0.35), (6, 0.32), (9, 0.3), (10, -0.3), (12, 0.3), (13, 0.3)];
    let mut codes = vec![
        code(&[], &[]),
        code(&[(0, 1.0)], &[]),
        code(&[], &[(6, 0.32)]),
        code(&[(0, 1.0), (2, 1.0)], &[(6, 0.32)]),
    ];
    for k in 0..N_EXPR {
        for a in [1.0, -1.0] {
            codes.push(code(&[(k, a)], &[]));
        }
        codes.push(code(&[(k, 1.0)], &strong));
    }
    // The free sequence itself (its strongest frames included).
    codes.extend(texavatars::synth::sequence::free(16));
    codes
}

#[test]
fn no_degenerate_or_needle_faces_in_any_frame() {
    // Floors: the head is ~0.2 m wide with a median face of ~1e-5 m²; 1e-8 m² (a 0.14 mm
    // square) is 1/1000 of that and far above f32 rounding of the vertex positions
    // (~1e-11 m² for mm-sized edges), so J = [e1, e2, n/√|n|] stays invertible.
    const MIN_AREA: f32 = 1e-8;
    // Rest mesh ≥ 2.5°; the rig's own squeezes (blink lid, under the chin and the mouth
    // corners with the jaw wide open) bring posed frames down to ~0.4°; the old mouth band
    // had 0° (zero-length edges).
    const MIN_ANGLE: f32 = 0.25;
    let h = head();
    let mut meshes = vec![h.mesh.positions.clone()];
    meshes.extend(stress_codes().iter().map(|c| h.vertices(c)));
    let (mut worst_area, mut worst_angle) = (f32::MAX, f32::MAX);
    for v in &meshes {
        for (a, g) in face_quality(v, &h.mesh.faces) {
            worst_area = worst_area.min(a);
            worst_angle = worst_angle.min(g);
        }
    }
    assert!(worst_area >= MIN_AREA, "smallest face {worst_area:e} m²");
    assert!(worst_angle >= MIN_ANGLE, "smallest angle {worst_angle}°");
}
