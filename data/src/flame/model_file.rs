//! The FLAME model file: a `.safetensors` file the user makes once with
//! `scripts/convert_flame.py` from their own FLAME pickle.
//!
//! Arrays (float64 or float32 for reals; int32, int64 or uint32 for indices), `V` vertices,
//! `F` faces, `T` texture coordinates:
//!
//! | name | shape | meaning |
//! |---|---|---|
//! | `v_template` | `[V, 3]` | template vertices |
//! | `shapedirs` | `[V, 3, S+E]` | shape (first `S`), then expression blendshapes |
//! | `posedirs` | `[36, V·3]` | pose-corrective blendshapes (index `v·3 + c`) |
//! | `J_regressor` | `[5, V]` | dense joint regressor |
//! | `weights` | `[V, 5]` | skinning weights |
//! | `faces` | `[F, 3]` | triangles (0-based vertex indices) |
//! | `uvs`, `face_uvs` | `[T, 2]`, `[F, 3]` | optional texture coordinates and per-corner indices |
//!
//! `S` is the header metadata `n_shape` (default 300, FLAME's count). A missing array, a
//! wrong shape, an index out of range or a non-finite value is an error naming the file,
//! the array and the shape expected.

use super::{FlameError, FlameModel, DEFAULT_SHAPE_COMPONENTS, JOINTS, POSE_FEATURES};
use safetensors::{Dtype, SafeTensors};
use std::path::{Path, PathBuf};

/// Faces and (optionally) texture coordinates of the FLAME mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Topology {
    pub faces: Vec<[u32; 3]>,
    pub uvs: Option<Uvs>,
}

/// Texture coordinates `[T]` and, per face, indices into them `[F]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Uvs {
    pub uvs: Vec<[f32; 2]>,
    pub face_uvs: Vec<[u32; 3]>,
}

/// A loaded model file.
#[derive(Clone, Debug, PartialEq)]
pub struct FlameFile {
    pub path: PathBuf,
    pub model: FlameModel,
    pub topology: Topology,
}

const HINT: &str = "make the model file with scripts/convert_flame.py (docs/flame.md)";

fn fail(path: &Path, message: String) -> FlameError {
    FlameError { path: path.to_path_buf(), message }
}

/// Reads array `name`; `want` is the expected shape (`None` = any size), `text` the same
/// shape spelled with symbols for the message.
fn array(
    path: &Path,
    st: &SafeTensors,
    name: &str,
    want: &[Option<usize>],
    text: &str,
) -> Result<(Vec<usize>, Vec<f64>), FlameError> {
    let spelled = || {
        let dims: Vec<String> = want.iter().map(|d| d.map_or("_".into(), |n| n.to_string())).collect();
        format!("[{}] ({text})", dims.join(", "))
    };
    let view = st
        .tensor(name)
        .map_err(|_| fail(path, format!("missing array `{name}` (expected shape {}); {HINT}", spelled())))?;
    let shape = view.shape().to_vec();
    if shape.len() != want.len() || shape.iter().zip(want).any(|(s, w)| w.is_some_and(|w| w != *s)) {
        return Err(fail(path, format!("array `{name}` has shape {shape:?}, expected {}", spelled())));
    }
    let d = view.data();
    let values: Vec<f64> = match view.dtype() {
        Dtype::F64 => d.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect(),
        Dtype::F32 => d.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64).collect(),
        Dtype::I32 => d.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().expect("4 bytes")) as f64).collect(),
        Dtype::U32 => d.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")) as f64).collect(),
        Dtype::I64 => d.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as f64).collect(),
        other => {
            return Err(fail(path, format!("array `{name}` has dtype {other:?}, expected F64, F32 or an integer type")))
        }
    };
    if values.iter().any(|v| !v.is_finite()) {
        return Err(fail(path, format!("array `{name}` has non-finite values")));
    }
    Ok((shape, values))
}

fn indices(
    path: &Path,
    st: &SafeTensors,
    name: &str,
    rows: Option<usize>,
    bound: usize,
    text: &str,
) -> Result<Vec<[u32; 3]>, FlameError> {
    let (_, v) = array(path, st, name, &[rows, Some(3)], text)?;
    if let Some(bad) = v.iter().find(|&&i| i < 0.0 || i >= bound as f64 || i.fract() != 0.0) {
        return Err(fail(path, format!("array `{name}` holds index {bad}, outside 0..{bound}")));
    }
    Ok(v.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect())
}

impl FlameModel {
    /// The LBS arrays of a safetensors buffer (`path` names it in errors). Also reads
    /// the reference vectors, whose model arrays use the same names.
    pub fn from_safetensors(path: &Path, bytes: &[u8]) -> Result<FlameModel, FlameError> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| fail(path, format!("not a valid safetensors file ({e:?}); {HINT}")))?;
        let n_shape = match SafeTensors::read_metadata(bytes)
            .ok()
            .and_then(|(_, m)| m.metadata().as_ref().and_then(|m| m.get("n_shape").cloned()))
        {
            None => DEFAULT_SHAPE_COMPONENTS,
            Some(s) => s.parse().map_err(|_| fail(path, format!("metadata n_shape = {s:?} is not a count")))?,
        };
        let (shape, v_template) = array(path, &st, "v_template", &[None, Some(3)], "[V, 3]")?;
        let nv = shape[0];
        let (shape, shapedirs) = array(
            path,
            &st,
            "shapedirs",
            &[Some(nv), Some(3), None],
            "[V, 3, S+E], S shape then E expression components",
        )?;
        if shape[2] <= n_shape {
            return Err(fail(path, format!("array `shapedirs` has {} components, expected more than the {n_shape} shape ones ([V, 3, S+E], E ≥ 1)", shape[2])));
        }
        let (_, posedirs) = array(path, &st, "posedirs", &[Some(POSE_FEATURES), Some(nv * 3)], "[(J-1)*9, V*3]")?;
        let (_, j_regressor) = array(path, &st, "J_regressor", &[Some(JOINTS), Some(nv)], "[J, V], dense")?;
        let (_, weights) = array(path, &st, "weights", &[Some(nv), Some(JOINTS)], "[V, J]")?;
        Ok(FlameModel {
            v_template: v_template.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            shapedirs,
            n_shape,
            n_expr: shape[2] - n_shape,
            posedirs,
            j_regressor,
            weights,
        })
    }
}

impl FlameFile {
    pub fn load(path: &Path) -> Result<FlameFile, FlameError> {
        let bytes =
            std::fs::read(path).map_err(|e| fail(path, format!("cannot read the FLAME model file: {e}; {HINT}")))?;
        let model = FlameModel::from_safetensors(path, &bytes)?;
        let st = SafeTensors::deserialize(&bytes).map_err(|e| fail(path, format!("{e:?}")))?;
        let nv = model.vertex_count();
        let faces = indices(path, &st, "faces", None, nv, "[F, 3], vertex indices")?;
        let names = st.names();
        let uvs = match (names.contains(&&"uvs".to_string()), names.contains(&&"face_uvs".to_string())) {
            (false, false) => None,
            (true, true) => {
                let (shape, uv) = array(path, &st, "uvs", &[None, Some(2)], "[T, 2]")?;
                let face_uvs = indices(path, &st, "face_uvs", Some(faces.len()), shape[0], "[F, 3], indices into uvs")?;
                Some(Uvs { uvs: uv.chunks_exact(2).map(|c| [c[0] as f32, c[1] as f32]).collect(), face_uvs })
            }
            _ => return Err(fail(path, "has only one of `uvs` [T, 2] and `face_uvs` [F, 3]; both or neither".into())),
        };
        Ok(FlameFile { path: path.to_path_buf(), model, topology: Topology { faces, uvs } })
    }
}
