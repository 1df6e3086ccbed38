//! Contact sheets: one PNG that shows what a dataset looks like.
//!
//! Takes a loaded [`Dataset`] (images kept) and returns an 8-bit RGB image with two blocks
//! of tiles, 8 per row, on a grey background: first every camera of one frame (by default
//! the training frame with the strongest expression), then one camera (by default the
//! first novel-view camera, else the middle one) across timesteps spread evenly over all
//! frames, training and held-out. Tiles are area-averaged down to `tile_height` pixels.

use crate::dataset::{encode_png, Dataset};
use crate::write_atomic;
use std::path::Path;

#[derive(Clone, Debug)]
pub struct SheetOptions {
    pub tile_height: u32,
    pub frame: Option<u32>,
    pub camera: Option<String>,
    /// Tiles in the "one camera across expressions" block.
    pub expressions: usize,
}

impl Default for SheetOptions {
    fn default() -> Self {
        SheetOptions { tile_height: 128, frame: None, camera: None, expressions: 16 }
    }
}

/// An 8-bit RGB picture.
#[derive(Clone, Debug, PartialEq)]
pub struct Sheet {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

const PER_ROW: usize = 8;
const GAP: usize = 4;

fn downsample(src: &[u8], sw: usize, sh: usize, tw: usize, th: usize) -> Vec<u8> {
    let mut out = vec![0u8; tw * th * 3];
    for ty in 0..th {
        let (y0, y1) = (ty * sh / th, ((ty + 1) * sh / th).max(ty * sh / th + 1));
        for tx in 0..tw {
            let (x0, x1) = (tx * sw / tw, ((tx + 1) * sw / tw).max(tx * sw / tw + 1));
            let mut acc = [0u32; 3];
            for y in y0..y1.min(sh) {
                for x in x0..x1.min(sw) {
                    for k in 0..3 {
                        acc[k] += src[(y * sw + x) * 3 + k] as u32;
                    }
                }
            }
            let n = ((y1.min(sh) - y0) * (x1.min(sw) - x0)).max(1) as u32;
            for k in 0..3 {
                out[(ty * tw + tx) * 3 + k] = ((acc[k] + n / 2) / n) as u8;
            }
        }
    }
    out
}

/// Builds the sheet; fails (naming the missing image) when a chosen image was not kept.
pub fn contact_sheet(ds: &Dataset, opts: &SheetOptions) -> crate::Result<Sheet> {
    let cam_ids: Vec<&str> = ds.cameras.iter().map(|c| c.id.as_str()).collect();
    let frame = match opts.frame {
        Some(t) => ds.frame(t).ok_or_else(|| crate::Error::Input(format!("no frame with timestep {t}")))?,
        None => {
            let train: Vec<_> = ds.frames.iter().filter(|f| ds.splits.train.timesteps.contains(&f.timestep)).collect();
            let pool = if train.is_empty() { ds.frames.iter().collect() } else { train };
            let energy = |f: &&crate::dataset::Frame| f.expression.iter().map(|x| x.abs()).sum::<f32>();
            *pool
                .iter()
                .max_by(|a, b| energy(a).total_cmp(&energy(b)))
                .ok_or_else(|| crate::Error::input("dataset has no frames"))?
        }
    };
    let cam = match &opts.camera {
        Some(c) => c.clone(),
        None => ds.splits.novel_view.cameras.first().cloned().unwrap_or_else(|| cam_ids[cam_ids.len() / 2].to_string()),
    };
    let n = opts.expressions.min(ds.frames.len()).max(1);
    let spread: Vec<u32> = (0..n).map(|i| ds.frames[i * (ds.frames.len() - 1) / (n - 1).max(1)].timestep).collect();
    let block_a: Vec<(u32, String)> = cam_ids.iter().map(|c| (frame.timestep, c.to_string())).collect();
    let block_b: Vec<(u32, String)> = spread.iter().map(|t| (*t, cam.clone())).collect();

    let first = ds.camera(&cam).ok_or_else(|| crate::Error::Input(format!("no camera {cam}")))?;
    let th = opts.tile_height.max(8) as usize;
    let tw = (th * first.width as usize / first.height as usize).max(1);
    let rows_a = block_a.len().div_ceil(PER_ROW);
    let rows_b = block_b.len().div_ceil(PER_ROW);
    let w = PER_ROW * tw + (PER_ROW + 1) * GAP;
    let h = (rows_a + rows_b) * th + (rows_a + rows_b + 2) * GAP;
    let mut rgb = vec![96u8; w * h * 3];
    let mut place = |idx: usize, top: usize, t: u32, c: &str| -> crate::Result<()> {
        let f = ds.frame(t).ok_or_else(|| crate::Error::Input(format!("no frame {t}")))?;
        let img =
            f.images.get(c).ok_or_else(|| crate::Error::Input(format!("frame {t} has no image for camera {c}")))?;
        if img.rgb.is_empty() {
            return Err(crate::Error::Input(format!("{}: image not loaded", img.path)));
        }
        let tile = downsample(&img.rgb, img.width as usize, img.height as usize, tw, th);
        let (col, row) = (idx % PER_ROW, idx / PER_ROW);
        let (x0, y0) = (GAP + col * (tw + GAP), top + row * (th + GAP));
        for y in 0..th {
            let dst = ((y0 + y) * w + x0) * 3;
            rgb[dst..dst + tw * 3].copy_from_slice(&tile[y * tw * 3..(y + 1) * tw * 3]);
        }
        Ok(())
    };
    for (i, (t, c)) in block_a.iter().enumerate() {
        place(i, GAP, *t, c)?;
    }
    let top_b = GAP + rows_a * (th + GAP) + GAP;
    for (i, (t, c)) in block_b.iter().enumerate() {
        place(i, top_b, *t, c)?;
    }
    Ok(Sheet { width: w as u32, height: h as u32, rgb })
}

/// Builds the sheet and writes it as PNG to `path`.
pub fn write_contact_sheet(ds: &Dataset, opts: &SheetOptions, path: &Path) -> crate::Result<()> {
    let sheet = contact_sheet(ds, opts)?;
    let bytes = encode_png(&sheet.rgb, sheet.width, sheet.height)?;
    write_atomic(path, &bytes).map_err(|e| crate::Error::io(path, e))
}
