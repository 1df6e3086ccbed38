//! The study's comparison sheet (`DIR/ablation.png`): the same views rendered by every trained
//! variant beside the ground truth, each view followed by a row of 3× zooms.
//!
//! Views: the three `novel_expression` views the method does worst on (its
//! `eval_novel_expression.json`), then its worst `novel_view` view. Columns: ground truth, then
//! the variants in the table's order. The zoom is a window of a third of the image's width and
//! height around the mouth, a white frame marks it on the full-size tiles. No text is drawn: the
//! JSON names rows and columns.
//!
//! The mouth, on any dataset of tracked meshes: the 1 % of template vertices whose positions
//! vary most over the dataset's frames once each frame's rigid motion is taken out (a
//! least-squares rotation and translation onto the template) — expressions move the jaw and lips
//! far more than anything else on a face. The window centres on their centroid in the view's
//! frame, projected by its camera. Where that point is behind the camera, the window falls back to
//! where the variants disagree most (the largest sum of the per-pixel spread of their renders).

use std::path::{Path, PathBuf};

use engine::Context;
use glam::{DMat3, DVec3};
use serde::Serialize;
use texavatars::dataset::{encode_png, LoadOptions};
use texavatars::model::resident::ResidentData;
use texavatars::model::views::rgb8_from_planar;
use texavatars::train::eval::{report_path, EvalReport};
use texavatars::train::snapshot::trainer_from_run;

use super::Ablation;

/// What the sheet shows.
#[derive(Debug, Clone, Serialize)]
pub struct SheetInfo {
    /// The PNG.
    pub file: String,
    /// Column labels, left to right.
    pub columns: Vec<String>,
    /// Row labels, top to bottom (each view's full row, then its zoom row).
    pub rows: Vec<String>,
    /// Each view's zoom window `[x, y, width, height]` in pixels.
    pub zooms: Vec<[usize; 4]>,
}

/// `(split, timestep, camera)` of the views to show, from the method's evaluations.
fn chosen_views(method_run: &Path) -> texavatars::Result<Vec<(String, u32, String)>> {
    let mut views = Vec::new();
    for (split, count) in [("novel_expression", 3), ("novel_view", 1)] {
        let path = report_path(method_run, split);
        let text = std::fs::read_to_string(&path).map_err(|e| texavatars::Error::io(&path, e))?;
        let report: EvalReport = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut per_view = report.per_view;
        per_view.sort_by(|a, b| a.psnr.total_cmp(&b.psnr));
        views.extend(per_view.into_iter().take(count).map(|v| (split.to_string(), v.timestep, v.camera)));
    }
    Ok(views)
}

/// The `(x, y)` of the `cw × ch` window with the largest sum of `score` (`w × h`), by a
/// summed-area table.
fn best_window(score: &[f64], w: usize, h: usize, cw: usize, ch: usize) -> (usize, usize) {
    let mut sat = vec![0.0; (w + 1) * (h + 1)];
    for y in 0..h {
        for x in 0..w {
            sat[(y + 1) * (w + 1) + x + 1] =
                score[y * w + x] + sat[y * (w + 1) + x + 1] + sat[(y + 1) * (w + 1) + x] - sat[y * (w + 1) + x];
        }
    }
    let sum = |x: usize, y: usize| {
        sat[(y + ch) * (w + 1) + x + cw] - sat[y * (w + 1) + x + cw] - sat[(y + ch) * (w + 1) + x]
            + sat[y * (w + 1) + x]
    };
    let mut best = (0, 0, f64::NEG_INFINITY);
    for y in 0..=h - ch {
        for x in 0..=w - cw {
            let s = sum(x, y);
            if s > best.2 {
                best = (x, y, s);
            }
        }
    }
    (best.0, best.1)
}

/// The orthogonal factor of `m`'s polar decomposition (Newton's iteration `Q ← (Q + Q⁻ᵀ)/2`),
/// the rotation closest to `m`.
fn closest_rotation(m: DMat3) -> DMat3 {
    let mut q = m;
    for _ in 0..30 {
        if q.determinant().abs() < 1e-300 {
            return DMat3::IDENTITY;
        }
        q = (q + q.inverse().transpose()) * 0.5;
    }
    q
}

/// The mouth's template vertices (module docs): the 1 % of `rest`'s vertices (at least one)
/// whose positions in `frames` vary most once each frame's rigid motion is taken out.
pub fn most_deforming(rest: &[[f32; 3]], frames: &[&[[f32; 3]]]) -> Vec<usize> {
    let to64 = |p: &[f32; 3]| DVec3::new(p[0].into(), p[1].into(), p[2].into());
    let rest: Vec<DVec3> = rest.iter().map(to64).collect();
    let v = rest.len();
    if v == 0 || frames.is_empty() {
        return Vec::new();
    }
    let rest_centre = rest.iter().copied().sum::<DVec3>() / v as f64;
    let (mut sum, mut sum_sq) = (vec![DVec3::ZERO; v], vec![0.0; v]);
    for frame in frames {
        let x: Vec<DVec3> = frame.iter().map(to64).collect();
        let centre = x.iter().copied().sum::<DVec3>() / v as f64;
        // R minimizes Σ |R (x − c) − (y − c_y)|²: the orthogonal polar factor of Σ (y − c_y)(x − c)ᵀ.
        let mut h = DMat3::ZERO;
        for (xi, yi) in x.iter().zip(&rest) {
            let (a, b) = (*xi - centre, *yi - rest_centre);
            h += DMat3::from_cols(b * a.x, b * a.y, b * a.z);
        }
        let r = closest_rotation(h);
        for (k, (xi, yi)) in x.iter().zip(&rest).enumerate() {
            let d = r * (*xi - centre) + rest_centre - *yi;
            sum[k] += d;
            sum_sq[k] += d.length_squared();
        }
    }
    let n = frames.len() as f64;
    let variance: Vec<f64> = (0..v).map(|k| sum_sq[k] / n - (sum[k] / n).length_squared()).collect();
    let mut order: Vec<usize> = (0..v).collect();
    order.sort_by(|&a, &b| variance[b].total_cmp(&variance[a]));
    order.truncate((v / 100).max(1));
    order
}

/// The mouth's pixel in view `(f, c)` at downscale `d`, when it is in front of the camera.
fn mouth_pixel(ds: &texavatars::dataset::Dataset, mouth: &[usize], f: usize, c: usize, d: u32) -> Option<(f64, f64)> {
    if mouth.is_empty() {
        return None;
    }
    let vertices = &ds.frames[f].vertices;
    let centroid = mouth.iter().map(|&k| glam::Vec3::from(vertices[k])).sum::<glam::Vec3>() / mouth.len() as f32;
    let cam = &ds.cameras[c];
    let p = cam.to_camera(centroid);
    (p.z > 0.0).then(|| {
        let s = f64::from(d);
        (f64::from(cam.fx * p.x / p.z + cam.cx) / s, f64::from(cam.fy * p.y / p.z + cam.cy) / s)
    })
}

/// Per pixel of view `v`, the spread (max − min) of the variants' renders, summed over channels.
fn disagreement(renders: &[Vec<Vec<f32>>], v: usize, pixels: usize) -> Vec<f64> {
    let mut score = vec![0.0; pixels];
    for (p, s) in score.iter_mut().enumerate() {
        for c in 0..3 {
            let values = renders.iter().map(|r| f64::from(r[v][c * pixels + p]));
            let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)));
            *s += hi - lo;
        }
    }
    score
}

/// Writes the sheet for the trained `runs` (the method first) on `data` to `out`.
pub fn write_sheet(
    ctx: &Context,
    data: &Path,
    runs: &[(Ablation, PathBuf)],
    out: &Path,
) -> texavatars::Result<SheetInfo> {
    let ds = texavatars::dataset::load_with(data, &LoadOptions { keep_images: false, threads: 0 })?;
    let views = chosen_views(&runs[0].1)?;
    let indices: Vec<(usize, usize)> = views
        .iter()
        .map(|(_, t, c)| Ok((ds.frame_index(*t)?, ds.camera_index(c)?)))
        .collect::<texavatars::Result<_>>()?;
    // renders[variant][view], planar [3][h][w].
    let mut renders: Vec<Vec<Vec<f32>>> = Vec::new();
    let mut size = (0, 0);
    let mut downscale = 1;
    for (_, run) in runs {
        let (_, mut t, _) = trainer_from_run(ctx, run, Some(data))?;
        size = (t.data.size.0 as usize, t.data.size.1 as usize);
        downscale = t.cfg.downscale;
        renders.push(indices.iter().map(|&(f, c)| t.render(ctx, f, c)).collect::<texavatars::Result<_>>()?);
    }
    let (w, h) = size;
    let truths: Vec<Vec<f32>> = indices
        .iter()
        .map(|&(f, c)| ResidentData::target_image(&ds, f, c, downscale))
        .collect::<texavatars::Result<_>>()?;
    let (cw, ch) = ((w / 3).max(1), (h / 3).max(1));
    let meshes: Vec<&[[f32; 3]]> = ds.frames.iter().map(|f| f.vertices.as_slice()).collect();
    let mouth = most_deforming(&ds.template.positions, &meshes);
    let columns = runs.len() + 1;
    let (sheet_w, sheet_h) = (columns * w, 2 * views.len() * h);
    let mut sheet = vec![0u8; 3 * sheet_w * sheet_h];
    let mut zooms = Vec::new();
    for (v, truth) in truths.iter().enumerate() {
        let (f, c) = indices[v];
        let (zx, zy) = match mouth_pixel(&ds, &mouth, f, c, downscale) {
            Some((x, y)) => {
                let clamp = |centre: f64, size: usize, side: usize| {
                    (centre - size as f64 / 2.0).round().clamp(0.0, (side - size) as f64) as usize
                };
                (clamp(x, cw, w), clamp(y, ch, h))
            }
            None => best_window(&disagreement(&renders, v, w * h), w, h, cw, ch),
        };
        zooms.push([zx, zy, cw, ch]);
        let tiles = std::iter::once(truth).chain(renders.iter().map(|r| &r[v]));
        for (col, image) in tiles.enumerate() {
            let rgb = rgb8_from_planar(image, w, h);
            let put = |sheet: &mut [u8], x: usize, y: usize, px: &[u8]| {
                let at = 3 * (y * sheet_w + x);
                sheet[at..at + 3].copy_from_slice(px);
            };
            let (ox, oy) = (col * w, 2 * v * h);
            for y in 0..h {
                for x in 0..w {
                    let on_frame = (x == zx || x == zx + cw - 1) && (zy..zy + ch).contains(&y)
                        || (y == zy || y == zy + ch - 1) && (zx..zx + cw).contains(&x);
                    let px = if on_frame {
                        [255, 255, 255]
                    } else {
                        [rgb[3 * (y * w + x)], rgb[3 * (y * w + x) + 1], rgb[3 * (y * w + x) + 2]]
                    };
                    put(&mut sheet, ox + x, oy + y, &px);
                }
            }
            // The zoom: each window pixel as a 3 × 3 block, in the row below.
            for y in 0..(3 * ch).min(h) {
                for x in 0..(3 * cw).min(w) {
                    let (sx, sy) = (zx + x / 3, zy + y / 3);
                    let i = 3 * (sy * w + sx);
                    put(&mut sheet, ox + x, oy + h + y, &rgb[i..i + 3]);
                }
            }
        }
    }
    let png = encode_png(&sheet, sheet_w as u32, sheet_h as u32)?;
    texavatars::write_atomic(out, &png).map_err(|e| texavatars::Error::io(out, e))?;
    let mut rows = Vec::new();
    for (split, t, c) in &views {
        rows.push(format!("{split} t{t:04} {c}"));
        rows.push(format!("{split} t{t:04} {c}, zoom ×3"));
    }
    Ok(SheetInfo {
        file: out.display().to_string(),
        columns: std::iter::once("ground truth".to_string())
            .chain(runs.iter().map(|(v, _)| v.label().into()))
            .collect(),
        rows,
        zooms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rigid_motion_is_taken_out_and_the_deforming_part_found() {
        // A cloud of 400 points; frames move it rigidly and push points 0..4 (the "mouth") around.
        let mut state = 1u64;
        let mut unit = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f32 / (1u64 << 53) as f32 - 0.5
        };
        let rest: Vec<[f32; 3]> = (0..400).map(|_| [unit(), unit(), unit()]).collect();
        let frames: Vec<Vec<[f32; 3]>> = (0..12)
            .map(|t| {
                let r = glam::Mat3::from_euler(glam::EulerRot::XYZ, 0.3 * t as f32, -0.2 * t as f32, 0.1);
                let shift = glam::Vec3::new(t as f32, 2.0, -0.5 * t as f32);
                rest.iter()
                    .enumerate()
                    .map(|(k, p)| {
                        let mut q = glam::Vec3::from(*p);
                        if k < 4 {
                            q.y += 0.05 * ((t % 3) as f32 - 1.0);
                        }
                        (r * q + shift).to_array()
                    })
                    .collect()
            })
            .collect();
        let views: Vec<&[[f32; 3]]> = frames.iter().map(|f| f.as_slice()).collect();
        let mut found = most_deforming(&rest, &views);
        found.sort_unstable();
        assert_eq!(found, [0, 1, 2, 3], "1 % of 400 vertices: the four that deform");
        let r = closest_rotation(DMat3::from_cols_array(&[2.0, 0.1, 0.0, -0.1, 3.0, 0.0, 0.0, 0.0, 1.5]));
        assert!((r.transpose() * r - DMat3::IDENTITY).abs().to_cols_array().iter().all(|&e| e < 1e-12));
        assert!((r.determinant() - 1.0).abs() < 1e-12);
    }
}
