//! Grid topology and UV layout of the procedural head.
//!
//! Takes a [`Shape`] and a resolution (columns around, rows from pole to pole) and returns
//! a closed, consistently outward-oriented triangle mesh: `columns × (rows − 2)` ring
//! vertices plus one vertex per pole, two triangles per grid quad and a triangle fan at each
//! pole.
//!
//! UV layout: one chart. `u` follows the angle around the head (seam at the back, θ = ±π,
//! where the ring's first vertex gets a second UV at `u = 1 − margin`), `v` follows the
//! rows bottom to top (v up, as in OBJ). Pole fans get one UV corner per face, at the
//! middle of its column, so no two UV triangles overlap. Everything lies in
//! `[margin, 1 − margin]²`.
//!
//! Vertex order: vertices are numbered in order of first use by the face list, so an OBJ
//! reader that re-indexes by first use (tobj does) keeps the file's order.

use super::shape::{theta_at, RowParam, Rows, Shape};
use glam::Vec3;

pub const UV_MARGIN: f32 = 0.004;

/// Where a vertex sits on the parametric surface.
#[derive(Clone, Copy, Debug)]
pub struct VertexParam {
    pub theta: f32,
    pub row: RowParam,
}

/// The mesh before deformation.
#[derive(Clone, Debug)]
pub struct GridMesh {
    pub positions: Vec<Vec3>,
    pub params: Vec<VertexParam>,
    pub uvs: Vec<[f32; 2]>,
    pub faces: Vec<[u32; 3]>,
    pub face_uvs: Vec<[u32; 3]>,
    pub rows: Rows,
}

pub fn build(shape: &Shape, columns: usize, rows: usize) -> GridMesh {
    let columns = columns.max(8);
    let layout = Rows::new(shape, rows, UV_MARGIN);
    let nr = layout.rows.len();
    let ring_rows = nr - 2;
    let u_of = |i: usize| UV_MARGIN + (1.0 - 2.0 * UV_MARGIN) * i as f32 / columns as f32;

    // Natural numbering first: bottom pole, rings bottom to top, top pole.
    let mut params = vec![VertexParam { theta: 0.0, row: layout.rows[0] }];
    for j in 1..nr - 1 {
        for i in 0..columns {
            params.push(VertexParam { theta: theta_at(u_of(i), layout.rows[j].k, UV_MARGIN), row: layout.rows[j] });
        }
    }
    params.push(VertexParam { theta: 0.0, row: layout.rows[nr - 1] });
    let bottom = 0u32;
    let top = (params.len() - 1) as u32;
    let vid = |j: usize, i: usize| (1 + j * columns + i % columns) as u32;

    // UVs: the ring grid with a duplicated seam column, then one pole corner per fan face.
    let mut uvs = Vec::new();
    for j in 1..nr - 1 {
        for i in 0..=columns {
            uvs.push([u_of(i), layout.v[j]]);
        }
    }
    let uid = |j: usize, i: usize| (j * (columns + 1) + i) as u32;
    let pole_uv_base = uvs.len() as u32;
    for &v in &[layout.v[0], layout.v[nr - 1]] {
        for i in 0..columns {
            uvs.push([0.5 * (u_of(i) + u_of(i + 1)), v]);
        }
    }

    let mut faces = Vec::new();
    let mut face_uvs = Vec::new();
    for i in 0..columns {
        faces.push([vid(0, i), bottom, vid(0, i + 1)]);
        face_uvs.push([uid(0, i), pole_uv_base + i as u32, uid(0, i + 1)]);
    }
    for j in 0..ring_rows - 1 {
        for i in 0..columns {
            let (a, b, c, d) = (vid(j, i), vid(j, i + 1), vid(j + 1, i + 1), vid(j + 1, i));
            let (ua, ub, uc, ud) = (uid(j, i), uid(j, i + 1), uid(j + 1, i + 1), uid(j + 1, i));
            faces.push([a, b, c]);
            face_uvs.push([ua, ub, uc]);
            faces.push([a, c, d]);
            face_uvs.push([ua, uc, ud]);
        }
    }
    let last = ring_rows - 1;
    for i in 0..columns {
        faces.push([vid(last, i), vid(last, i + 1), top]);
        face_uvs.push([uid(last, i), uid(last, i + 1), pole_uv_base + (columns + i) as u32]);
    }

    // Renumber vertices (and UVs) by first use so the OBJ order survives tobj's re-indexing.
    let order = renumber_by_first_use(&mut faces, params.len());
    assert_eq!(order.len(), params.len(), "every vertex is used by a face");
    let uv_order = renumber_by_first_use(&mut face_uvs, uvs.len());
    let uvs: Vec<[f32; 2]> = uv_order.iter().map(|&o| uvs[o]).collect();
    let params: Vec<VertexParam> = order.iter().map(|&o| params[o]).collect();
    let positions = params.iter().map(|p| shape.point(p.theta, &p.row)).collect();
    GridMesh { positions, params, uvs, faces, face_uvs, rows: layout }
}

/// Renumbers the `count` indices `faces` refer to in the order each is first used, in place;
/// returns the old index of each new one.
fn renumber_by_first_use(faces: &mut [[u32; 3]], count: usize) -> Vec<usize> {
    let mut new_of_old = vec![u32::MAX; count];
    let mut order = Vec::with_capacity(count);
    for f in faces {
        for v in f.iter_mut() {
            if new_of_old[*v as usize] == u32::MAX {
                new_of_old[*v as usize] = order.len() as u32;
                order.push(*v as usize);
            }
            *v = new_of_old[*v as usize];
        }
    }
    order
}
