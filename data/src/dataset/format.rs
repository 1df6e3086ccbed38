//! The JSON schema of `dataset.json`, version 1, exactly as DESIGN §8 spells it.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub version: u32,
    pub template: String,
    pub background: [f32; 3],
    pub cameras: Vec<crate::camera::Camera>,
    pub frames: Vec<FrameJson>,
    pub splits: SplitsJson,
    /// The subject's FLAME identity, when its meshes are FLAME fits (optional; then every
    /// frame carries `translation`, and `expression` / `pose` are its FLAME parameters).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flame: Option<FlameJson>,
}

/// `"flame": { "shape": [β…], "static_offset": [[x, y, z], …] }` (offset optional, one row
/// per template vertex).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlameJson {
    pub shape: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_offset: Option<Vec<[f64; 3]>>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameJson {
    pub timestep: u32,
    pub mesh: String,
    #[serde(default)]
    pub expression: Vec<f32>,
    #[serde(default)]
    pub pose: Vec<f32>,
    #[serde(default)]
    pub emotion: Vec<f32>,
    pub images: BTreeMap<String, String>,
    /// FLAME's global translation (only with the manifest's `flame`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation: Option<[f64; 3]>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct SplitJson {
    pub timesteps: Vec<u32>,
    pub cameras: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct SplitsJson {
    pub train: SplitJson,
    pub novel_view: SplitJson,
    pub novel_expression: SplitJson,
}
