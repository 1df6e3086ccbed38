//! One timestep's `flame_param/*.npz` of a VHAP/GaussianAvatars export → [`FlameParams`].
//!
//! Keys and accepted shapes (a leading batch axis of 1 is optional everywhere):
//! `translation`, `rotation`, `neck_pose`, `jaw_pose` `[1, 3]`; `eyes_pose` `[1, 6]`
//! (left | right); `shape` `[S]` with `S ≤` the model's shape count; `expr` `[1, E]` with
//! `E ≤` its expression count (fewer are zero-padded); optional `static_offset` and
//! `dynamic_offset` `[1, V, 3]`. VHAP's FLAME appends 120 teeth vertices after FLAME's own,
//! so offsets with `V + 120` rows are accepted and the teeth rows dropped (the model file
//! has no teeth). Anything else is an error naming the file, the key and the shape wanted.

use super::ImportError;
use crate::flame::{FlameModel, FlameParams};
use crate::npz::{read_npz, NpyArray};
use std::collections::BTreeMap;
use std::path::Path;

/// Vertices VHAP's `add_teeth` appends to FLAME.
pub const VHAP_TEETH_VERTICES: usize = 120;

fn bad(path: &Path, message: String) -> ImportError {
    ImportError { path: path.to_path_buf(), message }
}

fn get<'a>(
    path: &Path,
    a: &'a BTreeMap<String, NpyArray>,
    key: &str,
    wanted: &str,
) -> Result<&'a NpyArray, ImportError> {
    a.get(key).ok_or_else(|| {
        let have: Vec<&str> = a.keys().map(String::as_str).collect();
        bad(path, format!("missing array `{key}` (expected shape {wanted}); the file has {have:?}"))
    })
}

/// A vector of `n` values (or at most `n` when `up_to`), shape `[n]` or `[1, n]`.
fn vector(
    path: &Path,
    a: &BTreeMap<String, NpyArray>,
    key: &str,
    n: usize,
    up_to: bool,
) -> Result<Vec<f64>, ImportError> {
    let wanted = if up_to { format!("[1, ≤{n}]") } else { format!("[1, {n}]") };
    let arr = get(path, a, key, &wanted)?;
    let len = match arr.shape.as_slice() {
        [len] | [1, len] => *len,
        _ => usize::MAX,
    };
    if len == usize::MAX || (up_to && len > n) || (!up_to && len != n) {
        return Err(bad(
            path,
            format!("array `{key}` has shape {:?}, expected {wanted} (or without the leading 1)", arr.shape),
        ));
    }
    Ok(arr.values.clone())
}

fn offsets(
    path: &Path,
    a: &BTreeMap<String, NpyArray>,
    key: &str,
    nv: usize,
) -> Result<Option<Vec<[f64; 3]>>, ImportError> {
    let Some(arr) = a.get(key) else { return Ok(None) };
    let rows = match arr.shape.as_slice() {
        [rows, 3] | [1, rows, 3] => *rows,
        _ => 0,
    };
    if rows != nv && rows != nv + VHAP_TEETH_VERTICES {
        return Err(bad(
            path,
            format!(
                "array `{key}` has shape {:?}, expected [1, {nv}, 3] (or [1, {}, 3] with VHAP's teeth)",
                arr.shape,
                nv + VHAP_TEETH_VERTICES
            ),
        ));
    }
    Ok(Some(arr.values.chunks_exact(3).take(nv).map(|c| [c[0], c[1], c[2]]).collect()))
}

/// Reads one parameter file for `model`.
pub fn read_flame_params(path: &Path, model: &FlameModel) -> Result<FlameParams, ImportError> {
    let a = read_npz(path)?;
    let three = |key: &str| -> Result<[f64; 3], ImportError> {
        Ok(vector(path, &a, key, 3, false)?.try_into().expect("checked length"))
    };
    let params = FlameParams {
        shape: vector(path, &a, "shape", model.n_shape, true)?,
        expr: vector(path, &a, "expr", model.n_expr, true)?,
        rotation: three("rotation")?,
        neck: three("neck_pose")?,
        jaw: three("jaw_pose")?,
        eyes: vector(path, &a, "eyes_pose", 6, false)?.try_into().expect("checked length"),
        translation: three("translation")?,
        static_offset: offsets(path, &a, "static_offset", model.vertex_count())?,
        dynamic_offset: offsets(path, &a, "dynamic_offset", model.vertex_count())?,
    };
    let all = params
        .shape
        .iter()
        .chain(&params.expr)
        .chain(&params.rotation)
        .chain(&params.neck)
        .chain(&params.jaw)
        .chain(&params.eyes)
        .chain(&params.translation);
    if all
        .chain(params.static_offset.iter().flatten().flatten())
        .chain(params.dynamic_offset.iter().flatten().flatten())
        .any(|v| !v.is_finite())
    {
        return Err(bad(path, "non-finite FLAME parameter".into()));
    }
    Ok(params)
}
