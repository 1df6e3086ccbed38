//! OBJ meshes: writing the template and frame meshes, reading them back through `tobj`.
//!
//! Written files hold one object: `v` lines (positions, shortest round-trip decimal so f32
//! values survive exactly), for the template `vt` lines, then triangular `f` lines
//! (`f v/vt` in the template, `f v` in frame meshes; 1-based).
//!
//! Reading: face indices must be 1-based absolute numbers (checked before tobj sees them, see
//! [`parse_obj`]). tobj numbers vertices in order of first use by the faces (and drops unused
//! ones). The loader relies only on frames and template being numbered the same way, which
//! holds when they share the face list (checked). Meshes written here are numbered by first
//! use already, so the order after reading is also the file's order.

use super::error::DatasetError;
use std::fmt::Write as _;
use std::path::Path;

/// A triangle mesh as read; `face_uvs` is empty when the file has no texture coordinates.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ObjMesh {
    pub positions: Vec<[f32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub faces: Vec<[u32; 3]>,
    pub face_uvs: Vec<[u32; 3]>,
}

/// Per-corner texture coordinates: the UV list and, per face, indices into it.
pub type FaceUvs<'a> = (&'a [[f32; 2]], &'a [[u32; 3]]);

/// OBJ text for a mesh; UVs are optional.
pub fn to_obj_string(positions: &[[f32; 3]], faces: &[[u32; 3]], uvs: Option<FaceUvs>) -> String {
    let mut s = String::with_capacity(positions.len() * 36 + faces.len() * 28 + 64);
    s.push_str("# texavatars dataset v1\n");
    for p in positions {
        let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
    }
    match uvs {
        Some((uv, face_uvs)) => {
            for t in uv {
                let _ = writeln!(s, "vt {} {}", t[0], t[1]);
            }
            for (f, fu) in faces.iter().zip(face_uvs) {
                let _ =
                    writeln!(s, "f {}/{} {}/{} {}/{}", f[0] + 1, fu[0] + 1, f[1] + 1, fu[1] + 1, f[2] + 1, fu[2] + 1);
            }
        }
        None => {
            for f in faces {
                let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
            }
        }
    }
    s
}

/// Refuses a face index that is not a 1-based absolute number below 2^32, naming its line. tobj
/// resolves relative (negative) indices and scales indices without overflow checks, so one past
/// the start of the file or near `usize::MAX` wraps (a panic with overflow checks, another
/// vertex without); the format writes absolute indices only.
fn check_face_indices(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    for (n, line) in bytes.split(|&b| b == b'\n').enumerate() {
        let line = line.trim_ascii_start();
        let Some(corners) = line.strip_prefix(b"f").filter(|r| r.first().is_some_and(u8::is_ascii_whitespace)) else {
            continue;
        };
        for corner in corners.split(u8::is_ascii_whitespace).filter(|c| !c.is_empty()) {
            for part in corner.split(|&b| b == b'/').filter(|p| !p.is_empty()) {
                let index = std::str::from_utf8(part).ok().and_then(|s| s.parse::<u32>().ok());
                if index.is_none_or(|i| i == 0) {
                    return Err(DatasetError::BadMesh {
                        path: path.to_path_buf(),
                        message: format!(
                            "line {}: face index {:?} is not a 1-based vertex number below 2^32 (relative indices are not read)",
                            n + 1,
                            String::from_utf8_lossy(part)
                        ),
                    });
                }
            }
        }
    }
    Ok(())
}

/// Parses OBJ bytes (`path` only names the file in errors).
pub fn parse_obj(path: &Path, bytes: &[u8]) -> Result<ObjMesh, DatasetError> {
    check_face_indices(path, bytes)?;
    let opts = tobj::LoadOptions { triangulate: true, ignore_points: true, ignore_lines: true, ..Default::default() };
    let (models, _materials) =
        tobj::load_obj_buf(&mut std::io::BufReader::new(bytes), &opts, |_| Ok((Vec::new(), Default::default())))
            .map_err(|e| DatasetError::BadMesh { path: path.to_path_buf(), message: e.to_string() })?;
    if models.is_empty() {
        return Err(DatasetError::BadMesh { path: path.to_path_buf(), message: "no faces".into() });
    }
    let mut out = ObjMesh::default();
    let mut all_have_uvs = true;
    for m in &models {
        let mesh = &m.mesh;
        let v0 = out.positions.len() as u32;
        let t0 = out.uvs.len() as u32;
        out.positions.extend(mesh.positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        out.faces.extend(mesh.indices.chunks_exact(3).map(|c| [c[0] + v0, c[1] + v0, c[2] + v0]));
        if mesh.texcoord_indices.len() == mesh.indices.len() && !mesh.texcoords.is_empty() {
            out.uvs.extend(mesh.texcoords.chunks_exact(2).map(|c| [c[0], c[1]]));
            out.face_uvs.extend(mesh.texcoord_indices.chunks_exact(3).map(|c| [c[0] + t0, c[1] + t0, c[2] + t0]));
        } else {
            all_have_uvs = false;
        }
    }
    if !all_have_uvs {
        out.uvs.clear();
        out.face_uvs.clear();
    }
    Ok(out)
}

/// Reads and parses an OBJ file.
pub fn read_obj(path: &Path) -> Result<ObjMesh, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| super::load::io_error(path, "", e))?;
    parse_obj(path, &bytes)
}
