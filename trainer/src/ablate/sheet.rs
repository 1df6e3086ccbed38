//! The study's comparison sheet (`DIR/ablation.png`): the same views rendered by every trained
//! variant beside the ground truth, each view followed by a row of 3× zooms.
//!
//! Views: the three `novel_expression` views the method does worst on (its
//! `eval_novel_expression.json`), then its worst `novel_view` view. Columns: ground truth, then
//! the variants in the table's order. The zoom is a window of a third of the image's width and
//! height around the mouth, a white frame marks it on the full-size tiles. No text is drawn: the
//! JSON names rows and columns.
//!
//! The window centres on the mouth ([`super::mouth`]) in the view's frame, projected by its
//! camera. Where that point is behind the camera, the window falls back to where the variants
//! disagree most (the largest sum of the per-pixel spread of their renders).

use std::path::{Path, PathBuf};

use engine::Context;
use serde::Serialize;

use super::mouth::{most_deforming, mouth_pixel};
use super::Ablation;
use crate::dataset::{encode_png, LoadOptions};
use crate::model::resident::ResidentData;
use crate::model::views::rgb8_from_planar;
use crate::progress::Progress;
use crate::train::eval::{report_path, EvalReport};
use crate::train::snapshot::trainer_from_run;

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
fn chosen_views(method_run: &Path) -> crate::Result<Vec<(String, u32, String)>> {
    let mut views = Vec::new();
    for (split, count) in [("novel_expression", 3), ("novel_view", 1)] {
        let path = report_path(method_run, split);
        let text = std::fs::read_to_string(&path).map_err(|e| crate::Error::io(&path, e))?;
        let report: EvalReport =
            serde_json::from_str(&text).map_err(|e| crate::Error::Input(format!("{}: {e}", path.display())))?;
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
    progress: &mut dyn Progress,
) -> crate::Result<SheetInfo> {
    let ds = crate::dataset::load_with(data, &LoadOptions { keep_images: false, threads: 0 })?;
    let views = chosen_views(&runs[0].1)?;
    let indices: Vec<(usize, usize)> =
        views.iter().map(|(_, t, c)| Ok((ds.frame_index(*t)?, ds.camera_index(c)?))).collect::<crate::Result<_>>()?;
    // renders[variant][view], planar [3][h][w].
    let mut renders: Vec<Vec<Vec<f32>>> = Vec::new();
    let mut size = (0, 0);
    let mut downscale = 1;
    for (_, run) in runs {
        let (_, mut t, _) = trainer_from_run(ctx, run, Some(data), progress)?;
        size = (t.data.size.0 as usize, t.data.size.1 as usize);
        downscale = t.cfg.downscale;
        renders.push(indices.iter().map(|&(f, c)| t.render(ctx, f, c)).collect::<crate::Result<_>>()?);
    }
    let (w, h) = size;
    let truths: Vec<Vec<f32>> =
        indices.iter().map(|&(f, c)| ResidentData::target_image(&ds, f, c, downscale)).collect::<crate::Result<_>>()?;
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
    crate::write_atomic(out, &png).map_err(|e| crate::Error::io(out, e))?;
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
