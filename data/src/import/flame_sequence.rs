//! A FLAME-parameter sequence file → one [`FlameFrame`] per timestep, to drive an avatar.
//!
//! The file is an `.npz` in the layout of GaussianAvatars' tracked `flame_param.npz`: `T` rows
//! of `expr [T, E]`, `rotation [T, 3]`, `neck_pose [T, 3]`, `jaw_pose [T, 3]`, `eyes_pose
//! [T, 6]` (left | right) and `translation [T, 3]`, timesteps `0..T`. `shape`, `static_offset`
//! and `dynamic_offset` may be present and are not used: driving keeps the avatar's own
//! identity, so the driver's head shape is exactly what this reader drops. Any other shape of
//! the six arrays, rows that disagree in `T`, `E` above the model's count or a non-finite value
//! is an error naming the file and the array.

use std::collections::BTreeMap;
use std::path::Path;

use super::ImportError;
use crate::flame::FlameFrame;
use crate::npz::{read_npz, NpyArray};

/// The arrays a sequence must have, with their row widths (`None`: the expression, any width).
const ARRAYS: [(&str, Option<usize>); 6] = [
    ("expr", None),
    ("rotation", Some(3)),
    ("neck_pose", Some(3)),
    ("jaw_pose", Some(3)),
    ("eyes_pose", Some(6)),
    ("translation", Some(3)),
];

fn bad(path: &Path, message: String) -> ImportError {
    ImportError { path: path.to_path_buf(), message }
}

/// Reads the sequence at `path`; `n_expr` is the driving model's expression count.
pub fn read_flame_sequence(path: &Path, n_expr: usize) -> Result<Vec<FlameFrame>, ImportError> {
    let a = read_npz(path)?;
    parse_flame_sequence(path, &a, n_expr)
}

/// [`read_flame_sequence`] of already parsed arrays.
pub fn parse_flame_sequence(
    path: &Path,
    a: &BTreeMap<String, NpyArray>,
    n_expr: usize,
) -> Result<Vec<FlameFrame>, ImportError> {
    let mut rows: Vec<(usize, &NpyArray)> = Vec::new();
    let mut frames: Option<(usize, &str)> = None;
    for (key, width) in ARRAYS {
        let arr = a.get(key).ok_or_else(|| {
            let have: Vec<&str> = a.keys().map(String::as_str).collect();
            bad(path, format!("missing array `{key}` (a FLAME sequence has expr, rotation, neck_pose, jaw_pose, eyes_pose and translation, one row per timestep); the file has {have:?}"))
        })?;
        let [t, w] = arr.shape[..] else {
            return Err(bad(
                path,
                format!(
                    "array `{key}` has shape {:?}, expected [T, {}]",
                    arr.shape,
                    width.map_or("E".into(), |w| w.to_string())
                ),
            ));
        };
        if let Some(want) = width.filter(|&want| want != w) {
            return Err(bad(path, format!("array `{key}` has shape {:?}, expected [T, {want}]", arr.shape)));
        }
        if width.is_none() && w > n_expr {
            return Err(bad(path, format!("array `expr` has {w} components per row; the FLAME model has {n_expr}")));
        }
        match frames {
            Some((t0, first)) if t0 != t => {
                return Err(bad(
                    path,
                    format!("array `{key}` has {t} rows but `{first}` has {t0}: one row per timestep"),
                ))
            }
            None => frames = Some((t, key)),
            _ => {}
        }
        if let Some(k) = arr.values.iter().position(|x| !x.is_finite()) {
            return Err(bad(path, format!("array `{key}`: element {k} is not finite ({})", arr.values[k])));
        }
        rows.push((w, arr));
    }
    let t = frames.map_or(0, |(t, _)| t);
    let row = |k: usize, i: usize| {
        let (w, arr) = rows[k];
        &arr.values[i * w..(i + 1) * w]
    };
    let three = |k: usize, i: usize| -> [f64; 3] { row(k, i).try_into().expect("width 3") };
    Ok((0..t)
        .map(|i| FlameFrame {
            expr: row(0, i).to_vec(),
            rotation: three(1, i),
            neck: three(2, i),
            jaw: three(3, i),
            eyes: row(4, i).try_into().expect("width 6"),
            translation: three(5, i),
        })
        .collect())
}
