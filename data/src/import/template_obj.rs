//! Reading a UV template OBJ (e.g. FLAME's `head_template_mesh.obj`) in file order.
//!
//! Input: OBJ text with `v x y z`, `vt u v` and triangular `f v/vt[/vn]` lines (1-based,
//! negative indices unsupported). Output: positions, UVs, faces and per-corner UV indices,
//! 0-based, with vertices numbered exactly as in the file. The dataset's own reader (tobj)
//! renumbers vertices by first use, which would break the correspondence with the FLAME
//! model's vertex order that the importer needs, hence this small parser.

use crate::dataset::Template;

/// Parses `text`; the error is a message with the line number.
pub fn parse_template_obj(text: &str) -> Result<Template, String> {
    let mut t = Template { positions: Vec::new(), uvs: Vec::new(), faces: Vec::new(), face_uvs: Vec::new() };
    for (n, line) in text.lines().enumerate() {
        let mut parts = line.split_whitespace();
        let tag = parts.next();
        let rest: Vec<&str> = parts.collect();
        let floats = |k: usize| -> Result<Vec<f32>, String> {
            let v: Vec<f32> = rest
                .iter()
                .take(k)
                .map(|s| s.parse::<f32>())
                .collect::<Result<_, _>>()
                .map_err(|_| format!("line {}: bad number in {line:?}", n + 1))?;
            if v.len() < k {
                Err(format!("line {}: expected {k} numbers in {line:?}", n + 1))
            } else {
                Ok(v)
            }
        };
        match tag {
            Some("v") => {
                let v = floats(3)?;
                t.positions.push([v[0], v[1], v[2]]);
            }
            Some("vt") => {
                let v = floats(2)?;
                t.uvs.push([v[0], v[1]]);
            }
            Some("f") => {
                if rest.len() != 3 {
                    return Err(format!("line {}: only triangles are supported, found {} corners", n + 1, rest.len()));
                }
                let mut f = [0u32; 3];
                let mut fu = [0u32; 3];
                for (k, corner) in rest.iter().enumerate() {
                    let mut idx = corner.split('/');
                    let index =
                        |s: Option<&str>| s.and_then(|s| s.parse::<u32>().ok()).filter(|&i| i >= 1).map(|i| i - 1);
                    f[k] =
                        index(idx.next()).ok_or_else(|| format!("line {}: bad vertex index in {corner:?}", n + 1))?;
                    fu[k] = index(idx.next()).ok_or_else(|| {
                        format!("line {}: corner {corner:?} has no texture coordinate (need f v/vt)", n + 1)
                    })?;
                }
                t.faces.push(f);
                t.face_uvs.push(fu);
            }
            _ => {}
        }
    }
    if t.faces.is_empty() {
        return Err("no faces".into());
    }
    if let Some(bad) = t.faces.iter().flatten().find(|&&i| i as usize >= t.positions.len()) {
        return Err(format!("face refers to vertex {} but there are {} vertices", bad + 1, t.positions.len()));
    }
    if let Some(bad) = t.face_uvs.iter().flatten().find(|&&i| i as usize >= t.uvs.len()) {
        return Err(format!("face refers to texture coordinate {} but there are {}", bad + 1, t.uvs.len()));
    }
    Ok(t)
}
