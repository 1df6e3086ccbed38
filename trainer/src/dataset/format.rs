//! The JSON schema of `dataset.json`, version 1, exactly as DESIGN §8 spells it.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub version: u32,
    pub template: String,
    pub background: [f32; 3],
    pub cameras: Vec<CameraJson>,
    pub frames: Vec<FrameJson>,
    pub splits: SplitsJson,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraJson {
    pub id: String,
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub world_to_camera: [[f32; 4]; 4],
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

impl From<&crate::camera::Camera> for CameraJson {
    fn from(c: &crate::camera::Camera) -> Self {
        CameraJson {
            id: c.id.clone(),
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            world_to_camera: c.world_to_camera,
        }
    }
}
