//! A loss-curve PNG without a plotting dependency: `log10(loss)` against the iteration,
//! raw points in light grey and a moving average (window ≈ 2 % of the run) in blue, on a white
//! canvas with a frame, horizontal grid lines at each power of ten (dark, labelled `1e-N`) and
//! at 5× each (light), and the first and last iteration under the x axis — labels drawn with a
//! built-in 3×5 pixel font, scaled 2×.

use image::{Rgb, RgbImage};

const W: u32 = 800;
const H: u32 = 400;
const MARGIN: u32 = 24;
/// Left margin: room for the `1e-N` labels.
const LEFT: u32 = 64;

/// 3×5 glyphs, one row per `u8` (bits 2..0 = columns left to right).
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'e' => [0, 7, 7, 4, 7],
        '-' => [0, 0, 7, 0, 0],
        _ => return None,
    })
}

/// Draws `text` with its top-left corner at `(x, y)`, 2× scaled, 8 pixels per character.
fn text(img: &mut RgbImage, x: i64, y: i64, text: &str) {
    for (k, c) in text.chars().enumerate() {
        let Some(rows) = glyph(c) else { continue };
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits >> (2 - col) & 1 == 1 {
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (px, py) = (x + 8 * k as i64 + 2 * col + dx, y + 2 * r as i64 + dy);
                        if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                            img.put_pixel(px as u32, py as u32, Rgb([0, 0, 0]));
                        }
                    }
                }
            }
        }
    }
}

fn line(img: &mut RgbImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb<u8>) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, c);
        }
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// Draws `(iteration, loss)` points (losses ≤ 0 or non-finite are skipped).
pub fn loss_curve(points: &[(u32, f64)]) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let pts: Vec<(f64, f64)> =
        points.iter().filter(|(_, l)| l.is_finite() && *l > 0.0).map(|&(i, l)| (f64::from(i), l.log10())).collect();
    let (x0, x1, y0, y1) = (LEFT as f64, (W - MARGIN) as f64, (H - MARGIN) as f64, MARGIN as f64);
    for x in [x0 as i64, x1 as i64] {
        line(&mut img, (x, y1 as i64), (x, y0 as i64), Rgb([0, 0, 0]));
    }
    for y in [y0 as i64, y1 as i64] {
        line(&mut img, (x0 as i64, y), (x1 as i64, y), Rgb([0, 0, 0]));
    }
    if pts.len() < 2 {
        return img;
    }
    let (imin, imax) = (pts[0].0, pts[pts.len() - 1].0.max(pts[0].0 + 1.0));
    let lmin = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min).floor();
    let lmax = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max).ceil().max(lmin + 1.0);
    let map = |(i, l): (f64, f64)| {
        ((x0 + (i - imin) / (imax - imin) * (x1 - x0)) as i64, (y0 + (l - lmin) / (lmax - lmin) * (y1 - y0)) as i64)
    };
    let mut decade = lmin;
    while decade <= lmax {
        for (l, shade) in [(decade, 160u8), (decade + 5f64.log10(), 225u8)] {
            if l <= lmax {
                let y = map((imin, l)).1;
                line(&mut img, (x0 as i64 + 1, y), (x1 as i64 - 1, y), Rgb([shade; 3]));
            }
        }
        text(&mut img, 8, map((imin, decade)).1 - 5, &format!("1e{}", decade as i64));
        decade += 1.0;
    }
    text(&mut img, x0 as i64, y0 as i64 + 6, &format!("{}", imin as u64));
    let last = format!("{}", pts[pts.len() - 1].0 as u64);
    text(&mut img, x1 as i64 - 8 * last.len() as i64, y0 as i64 + 6, &last);
    for w in pts.windows(2) {
        line(&mut img, map(w[0]), map(w[1]), Rgb([200, 200, 200]));
    }
    let k = (pts.len() / 50).max(1);
    let smooth: Vec<(f64, f64)> = (0..pts.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(k), (i + k + 1).min(pts.len()));
            (pts[i].0, pts[a..b].iter().map(|p| p.1).sum::<f64>() / (b - a) as f64)
        })
        .collect();
    for w in smooth.windows(2) {
        line(&mut img, map(w[0]), map(w[1]), Rgb([20, 60, 200]));
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curve_is_drawn_inside_the_frame_with_labels() {
        let points: Vec<(u32, f64)> = (1..=100).map(|i| (i, 0.1 * (-(i as f64) / 30.0).exp())).collect();
        let img = loss_curve(&points);
        let blue = img.pixels().filter(|p| p.0 == [20, 60, 200]).count();
        assert!(blue > 300, "the smoothed curve should be drawn ({blue} pixels)");
        // Labels: black pixels left of the frame.
        let labels = (0..H)
            .flat_map(|y| (0..LEFT - 4).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == [0, 0, 0])
            .count();
        assert!(labels > 20, "the y labels should be drawn ({labels} pixels)");
        assert!(img.pixels().any(|p| p.0 == [0, 0, 0]));
        assert_eq!(loss_curve(&[]).dimensions(), (W, H));
    }
}
