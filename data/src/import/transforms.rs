//! `transforms_{train,val,test}.json` of a GaussianAvatars/VHAP NeRSemble export, and the
//! conversion of its cameras to the project's convention.
//!
//! Input: one JSON file with `frames[]`, each with `timestep_index`, `camera_index`,
//! optional `camera_id`, `fl_x fl_y cx cy w h` (per frame, else the file's top-level
//! values), `transform_matrix` (4×4 camera-to-world in OpenGL axes: x right, y up, z
//! backward), `file_path`, `flame_param_path` (and `fg_mask_path`, not used: dataset v1
//! has no mask slot and the export's images are already composited over white).
//!
//! Output: [`ExportFrame`]s, and through [`ExportFrame::camera`] a [`Camera`] in OpenCV
//! axes, world-to-camera. The export's principal point is in OpenGL image axes (VHAP
//! flips it with `cy → H − cy` when it converts its cameras, pixel edges at 0 and H), so
//! the conversion flips it back: `cy_opencv = H − cy_export`; `cx` is unchanged.

use super::ImportError;
use crate::camera::Camera;
use serde_json::Value;
use std::path::Path;

/// One `frames[]` entry, values as in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportFrame {
    pub timestep: u32,
    pub camera_index: u32,
    pub camera_id: Option<String>,
    pub fl_x: f64,
    pub fl_y: f64,
    pub cx: f64,
    pub cy: f64,
    pub w: u32,
    pub h: u32,
    pub c2w_opengl: [[f64; 4]; 4],
    pub file_path: String,
    pub flame_param_path: String,
}

fn bad(path: &Path, message: String) -> ImportError {
    ImportError { path: path.to_path_buf(), message }
}

/// Parses a transforms file.
pub fn read_transforms(path: &Path) -> Result<Vec<ExportFrame>, ImportError> {
    let text = std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    let root: Value = serde_json::from_str(&text).map_err(|e| bad(path, format!("not valid JSON: {e}")))?;
    let frames = root.get("frames").and_then(Value::as_array).ok_or_else(|| bad(path, "no `frames` array".into()))?;
    frames.iter().enumerate().map(|(i, f)| parse_frame(path, &root, i, f)).collect()
}

fn parse_frame(path: &Path, root: &Value, i: usize, f: &Value) -> Result<ExportFrame, ImportError> {
    let at = |key: &str| format!("frames[{i}]: `{key}`");
    let number = |key: &str| -> Result<f64, ImportError> {
        let v = f
            .get(key)
            .or_else(|| root.get(key))
            .ok_or_else(|| bad(path, format!("{} missing (in the frame and at the top level)", at(key))))?;
        v.as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad(path, format!("{} is {v}, expected a finite number", at(key))))
    };
    let count = |key: &str| -> Result<u32, ImportError> {
        let x = number(key)?;
        if x < 0.0 || x.fract() != 0.0 || x > u32::MAX as f64 {
            return Err(bad(path, format!("{} is {x}, expected a non-negative integer", at(key))));
        }
        Ok(x as u32)
    };
    let string = |key: &str| -> Result<String, ImportError> {
        f.get(key)
            .and_then(Value::as_str)
            .map(str::to_string)
            .ok_or_else(|| bad(path, format!("{} missing or not a string", at(key))))
    };
    let m = f
        .get("transform_matrix")
        .and_then(Value::as_array)
        .ok_or_else(|| bad(path, format!("{} missing", at("transform_matrix"))))?;
    let rows: Vec<Vec<f64>> = m
        .iter()
        .map(|r| r.as_array().map(|r| r.iter().filter_map(Value::as_f64).collect()).unwrap_or_default())
        .collect();
    if rows.len() != 4 || rows.iter().any(|r| r.len() != 4 || r.iter().any(|x| !x.is_finite())) {
        return Err(bad(path, format!("{} is not a 4×4 matrix of finite numbers", at("transform_matrix"))));
    }
    let c2w_opengl = std::array::from_fn(|r| std::array::from_fn(|c| rows[r][c]));
    let camera_id = match f.get("camera_id") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) => Some(s.clone()),
        Some(other) => Some(other.to_string()),
    };
    Ok(ExportFrame {
        timestep: count("timestep_index")?,
        camera_index: count("camera_index")?,
        camera_id,
        fl_x: number("fl_x")?,
        fl_y: number("fl_y")?,
        cx: number("cx")?,
        cy: number("cy")?,
        w: count("w")?,
        h: count("h")?,
        c2w_opengl,
        file_path: string("file_path")?,
        flame_param_path: string("flame_param_path")?,
    })
}

impl ExportFrame {
    /// The camera's id in the dataset: the export's `camera_id`, else `cam{index:02}`.
    pub fn camera_name(&self) -> String {
        self.camera_id.clone().unwrap_or_else(|| format!("cam{:02}", self.camera_index))
    }

    /// The camera in the project's convention (OpenCV axes, world-to-camera, `cy` flipped
    /// back); an error message if `transform_matrix` is not a rigid transform.
    pub fn camera(&self) -> Result<Camera, String> {
        let m = &self.c2w_opengl;
        if m[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(format!("transform_matrix last row is {:?}, not [0, 0, 0, 1]", m[3]));
        }
        // OpenGL → OpenCV camera axes: negate the y and z columns of camera-to-world.
        let r: [[f64; 3]; 3] = std::array::from_fn(|i| [m[i][0], -m[i][1], -m[i][2]]);
        let t = [m[0][3], m[1][3], m[2][3]];
        let mut worst = 0.0f64;
        for i in 0..3 {
            for j in 0..3 {
                let d: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                worst = worst.max((d - f64::from(u8::from(i == j))).abs());
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1]) - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if worst > 1e-4 || det < 0.0 {
            return Err(format!("transform_matrix rotation is not orthonormal with determinant +1 (max |RᵀR − I| = {worst:.2e}, det = {det:.4})"));
        }
        if self.fl_x <= 0.0 || self.fl_y <= 0.0 || self.w == 0 || self.h == 0 {
            return Err(format!(
                "needs positive fl_x, fl_y, w, h (got {}, {}, {}, {})",
                self.fl_x, self.fl_y, self.w, self.h
            ));
        }
        // world-to-camera = inverse of the rigid camera-to-world: [Rᵀ | −Rᵀ t].
        let mut w2c = [[0.0f32; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                w2c[i][j] = r[j][i] as f32;
            }
            w2c[i][3] = -(0..3).map(|k| r[k][i] * t[k]).sum::<f64>() as f32;
        }
        w2c[3] = [0.0, 0.0, 0.0, 1.0];
        Ok(Camera {
            id: self.camera_name(),
            width: self.w,
            height: self.h,
            fx: self.fl_x as f32,
            fy: self.fl_y as f32,
            cx: self.cx as f32,
            cy: (self.h as f64 - self.cy) as f32,
            world_to_camera: w2c,
        })
    }
}
