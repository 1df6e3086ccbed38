//! The rasterizer behind [`super::render`]: setup, banded z-buffer, deferred shading and
//! box downsampling.

use super::{vertex_normals, Camera, Image, Mesh, Settings, Texture};
use glam::Vec3;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// A face ready for rasterization, in supersample coordinates, oriented so that its
/// inside has non-negative edge functions.
#[derive(Clone, Copy, Debug)]
struct Setup {
    face: u32,
    /// Edge functions `a·x + b·y + c`, edge `k` opposite corner `k`.
    e: [[f64; 3]; 3],
    inv_area: f64,
    inv_z: [f32; 3],
    /// Corner order after orientation (indices 0..3 into the face).
    corner: [usize; 3],
    y0: i64,
    y1: i64,
    x0: i64,
    x1: i64,
}

/// Shares of a sample: exclusive on edges owned by the neighbour (see `covers`).
fn edge(p: (f64, f64), q: (f64, f64)) -> [f64; 3] {
    // c as a cross product so the reversed edge gives exactly the negated function.
    [p.1 - q.1, q.0 - p.0, p.0 * q.1 - q.0 * p.1]
}

#[inline]
fn covers(e: &[f64; 3], w: f64) -> bool {
    w > 0.0 || (w == 0.0 && (e[0] > 0.0 || (e[0] == 0.0 && e[1] > 0.0)))
}

fn setup(mesh: &Mesh, camera: &Camera, settings: &Settings, s: f64, w: i64, h: i64) -> Vec<Setup> {
    let r = camera.rotation();
    let t = camera.translation();
    let cam: Vec<Vec3> = mesh.positions.iter().map(|p| r * *p + t).collect();
    let mut out = Vec::with_capacity(mesh.faces.len());
    for (fi, f) in mesh.faces.iter().enumerate() {
        let pc = f.map(|i| cam[i as usize]);
        if pc.iter().any(|p| p.z.partial_cmp(&settings.near) != Some(std::cmp::Ordering::Greater) || !p.is_finite()) {
            continue;
        }
        let scr = pc.map(|p| {
            let (x, y) = camera.project_camera_space(p);
            (x as f64 * s, y as f64 * s)
        });
        let area2 = (scr[1].0 - scr[0].0) * (scr[2].1 - scr[0].1) - (scr[1].1 - scr[0].1) * (scr[2].0 - scr[0].0);
        if area2 == 0.0 || !area2.is_finite() {
            continue;
        }
        // With y down, an outward face seen from outside has negative area.
        if settings.cull_backfaces && area2 > 0.0 {
            continue;
        }
        let corner = if area2 < 0.0 { [0, 2, 1] } else { [0, 1, 2] };
        let v = corner.map(|c| scr[c]);
        let e = [edge(v[1], v[2]), edge(v[2], v[0]), edge(v[0], v[1])];
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &v {
            xmin = xmin.min(p.0);
            xmax = xmax.max(p.0);
            ymin = ymin.min(p.1);
            ymax = ymax.max(p.1);
        }
        // Samples sit at integer + 0.5 in supersample units.
        let x0 = ((xmin - 0.5).ceil() as i64).max(0);
        let x1 = ((xmax - 0.5).floor() as i64).min(w - 1);
        let y0 = ((ymin - 0.5).ceil() as i64).max(0);
        let y1 = ((ymax - 0.5).floor() as i64).min(h - 1);
        if x0 > x1 || y0 > y1 {
            continue;
        }
        out.push(Setup {
            face: fi as u32,
            e,
            inv_area: 1.0 / area2.abs(),
            inv_z: corner.map(|c| 1.0 / pc[c].z),
            corner,
            y0,
            y1,
            x0,
            x1,
        });
    }
    out
}

#[derive(Clone, Copy)]
struct Hit {
    inv_z: f32,
    face: u32,
    /// Perspective-correct weights of the oriented corners 1 and 2.
    w1: f32,
    w2: f32,
    setup: u32,
}

pub fn render(mesh: &Mesh, texture: &Texture, camera: &Camera, settings: &Settings) -> Image {
    let s = settings.ssaa.max(1) as usize;
    let (w, h) = (camera.width as usize, camera.height as usize);
    let (sw, sh) = (w * s, h * s);
    let setups = setup(mesh, camera, settings, s as f64, sw as i64, sh as i64);
    let normals = vertex_normals(mesh.positions, mesh.faces);
    let light = settings.light_dir.normalize_or(Vec3::Z);

    // Bands of pixel rows, handed out to threads through an atomic counter.
    let band_rows = 8usize;
    let nbands = h.div_ceil(band_rows);
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); nbands];
    for (k, st) in setups.iter().enumerate() {
        let b0 = st.y0 as usize / (band_rows * s);
        let b1 = st.y1 as usize / (band_rows * s);
        for bin in bins.iter_mut().take(b1 + 1).skip(b0) {
            bin.push(k as u32);
        }
    }
    let threads = if settings.threads == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        settings.threads
    }
    .clamp(1, nbands.max(1));
    let next = AtomicUsize::new(0);
    let out = Mutex::new(vec![[0.0f32; 3]; w * h]);
    let work = || {
        let mut buf: Vec<Option<Hit>> = Vec::new();
        loop {
            let band = next.fetch_add(1, Ordering::Relaxed);
            if band >= nbands {
                break;
            }
            let r0 = band * band_rows;
            let r1 = (r0 + band_rows).min(h);
            let (sy0, sy1) = (r0 * s, r1 * s);
            buf.clear();
            buf.resize((sy1 - sy0) * sw, None);
            for &k in &bins[band] {
                let st = &setups[k as usize];
                let ya = (st.y0 as usize).max(sy0);
                let yb = (st.y1 as usize).min(sy1 - 1);
                for sy in ya..=yb {
                    let py = sy as f64 + 0.5;
                    for sx in st.x0 as usize..=st.x1 as usize {
                        let px = sx as f64 + 0.5;
                        let ev = st.e.map(|e| e[0] * px + e[1] * py + e[2]);
                        if !(0..3).all(|i| covers(&st.e[i], ev[i])) {
                            continue;
                        }
                        let l = ev.map(|x| (x * st.inv_area) as f32);
                        let q = [l[0] * st.inv_z[0], l[1] * st.inv_z[1], l[2] * st.inv_z[2]];
                        let inv_z = q[0] + q[1] + q[2];
                        let slot = &mut buf[(sy - sy0) * sw + sx];
                        if slot.is_none_or(|hit| inv_z > hit.inv_z) {
                            *slot = Some(Hit { inv_z, face: st.face, w1: q[1] / inv_z, w2: q[2] / inv_z, setup: k });
                        }
                    }
                }
            }
            // Shade each sample, then box-filter into pixels.
            let mut rows = vec![[0.0f32; 3]; (r1 - r0) * w];
            let norm = 1.0 / (s * s) as f32;
            for (i, slot) in buf.iter().enumerate() {
                let c = match slot {
                    None => settings.background,
                    Some(hit) => {
                        let st = &setups[hit.setup as usize];
                        let f = mesh.faces[hit.face as usize];
                        let fu = mesh.face_uvs[hit.face as usize];
                        let wts = [1.0 - hit.w1 - hit.w2, hit.w1, hit.w2];
                        let (mut u, mut v, mut n) = (0.0, 0.0, Vec3::ZERO);
                        for (k, &c) in st.corner.iter().enumerate() {
                            let uv = mesh.uvs[fu[c] as usize];
                            u += wts[k] * uv[0];
                            v += wts[k] * uv[1];
                            n += wts[k] * normals[f[c] as usize];
                        }
                        let albedo = texture.sample(u, v);
                        let shade = settings.ambient + settings.diffuse * n.normalize_or_zero().dot(light).max(0.0);
                        albedo.map(|a| a * shade)
                    }
                };
                let (sy, sx) = (i / sw, i % sw);
                let px = &mut rows[(sy / s) * w + sx / s];
                for k in 0..3 {
                    px[k] += c[k] * norm;
                }
            }
            out.lock().expect("no thread panicked")[r0 * w..r1 * w].copy_from_slice(&rows);
        }
    };
    std::thread::scope(|scope| {
        for _ in 1..threads {
            scope.spawn(work);
        }
        work();
    });
    Image { width: w, height: h, pixels: out.into_inner().expect("no thread panicked") }
}
