//! The FLAME head model on the CPU: model file, linear blend skinning, Rodrigues, and the
//! float32 rig tables of the GPU skinning kernel ([`FlameRig`]).
//!
//! FLAME is licence-gated, so nothing here ships it: the user converts their own
//! `generic_model.pkl`/`flame2023.pkl` once with `scripts/convert_flame.py` (see
//! `docs/flame.md`) and points the importer at the resulting `.safetensors` file.
//!
//! Convention (the contract of `tests/reference/flame_lbs.safetensors`, float64):
//! * 5 joints (global, neck, jaw, left eye, right eye), parents `[-1, 0, 1, 1, 1]`.
//! * `v_shaped = v_template + static_offset (+ dynamic_offset) + shapedirs[..., :S]·shape
//!   + shapedirs[..., S:]·expr` with `S` = [`FlameModel::n_shape`] (300 in FLAME).
//! * `J = J_regressor · v_shaped`; `R_k = rodrigues(pose_k)` for the axis-angle pose
//!   `[rotation, neck, jaw, left eye, right eye]`; pose feature `flatten(R_1..4 − I)`
//!   (36 values, row-major per joint); `v_posed = v_shaped + posedirsᵀ · feature`.
//! * World transforms along the chain with joint-relative translations, made relative to
//!   the rest joints; `v = Σ_k w_k (G_k v_posed) + translation`.
//!
//! Array layouts (row-major, as stored in the model file): `v_template [V,3]`,
//! `shapedirs [V,3,S+E]`, `posedirs [36, V·3]` (index `v·3 + c`), `J_regressor [5,V]`
//! dense, `weights [V,5]`. See [`model_file`] for the file itself.

mod lbs;
pub mod model_file;
mod rig;
mod rodrigues;

pub use lbs::{FlameParams, LbsOutput};
pub use model_file::{FlameFile, Topology, Uvs};
pub use rig::{pack_frame, FlameFrame, FlameIdentity, FlameRig, FRAME_POSE_VALUES};
pub use rodrigues::rodrigues;

use std::path::PathBuf;

/// Joints of FLAME: global, neck, jaw, left eye, right eye.
pub const JOINTS: usize = 5;
/// Parent of each joint (`-1`: root).
pub const PARENTS: [i32; JOINTS] = [-1, 0, 1, 1, 1];
/// Shape components in FLAME 2020/2023 (`shapedirs` holds these, then the expression ones).
pub const DEFAULT_SHAPE_COMPONENTS: usize = 300;
/// Pose-corrective features: 9 per non-root joint.
pub const POSE_FEATURES: usize = (JOINTS - 1) * 9;

/// A FLAME model's arrays (float64), shapes checked when built.
#[derive(Clone, Debug, PartialEq)]
pub struct FlameModel {
    pub v_template: Vec<[f64; 3]>,
    /// `[V, 3, n_shape + n_expr]`, row-major.
    pub shapedirs: Vec<f64>,
    pub n_shape: usize,
    pub n_expr: usize,
    /// `[36, V·3]`, row-major.
    pub posedirs: Vec<f64>,
    /// `[5, V]`, row-major.
    pub j_regressor: Vec<f64>,
    /// `[V, 5]`, row-major.
    pub weights: Vec<f64>,
}

impl FlameModel {
    pub fn vertex_count(&self) -> usize {
        self.v_template.len()
    }
}

/// A problem with a FLAME model file or with parameters given to it. `path` names the
/// file concerned (the model file, or the parameter file the values came from).
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{path}: {message}", path = .path.display())]
pub struct FlameError {
    pub path: PathBuf,
    pub message: String,
}

/// Parameters a model cannot take: a coefficient count or an offset shape that does not match
/// it. The message names the parameter and both sizes.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{0}")]
pub struct ParamError(pub String);
