//! The study's Table-2-style markdown (`DIR/ablation.md`).

use super::{Study, SPLITS};
use crate::train::eval::MeanStd;

/// The Table-2-style markdown: one row per variant, LPIPS ↓ / SSIM ↑ / PSNR ↑ per split.
pub fn markdown(study: &Study) -> String {
    let mut t = String::from("| variant |");
    let mut rule = String::from("|---|");
    for split in SPLITS {
        t += &format!(" {split} LPIPS ↓ | {split} SSIM ↑ | {split} PSNR ↑ |");
        rule += "---:|---:|---:|";
    }
    t += &format!("\n{rule}\n");
    for v in &study.variants {
        t += &format!("| {} |", v.label);
        if let Some(why) = &v.skipped {
            t += &format!(" not trained: {why} |{}\n", " |".repeat(3 * SPLITS.len() - 1));
            continue;
        }
        for s in &v.splits {
            t += &format!(
                " {} | {} | {} |",
                MeanStd::cell(s.lpips, 4),
                MeanStd::cell(Some(s.ssim), 4),
                MeanStd::cell(Some(s.psnr), 2)
            );
        }
        t += "\n";
    }
    let views: Vec<String> = study
        .variants
        .iter()
        .find(|v| v.skipped.is_none())
        .map(|v| v.splits.iter().map(|s| format!("{} {}", s.views, s.split)).collect())
        .unwrap_or_default();
    t += &format!(
        "\n{} iterations each, the same seed and schedule; mean ± sample std over {} views. Sheet: {}.\n",
        study.iterations,
        views.join(" and "),
        study.sheet.columns.join(" | ")
    );
    t += &scales_markdown(study);
    t
}

/// The second table, when the study was evaluated at other sizes: `novel_view` PSNR ↑ / SSIM ↑ per
/// scale of the training size.
fn scales_markdown(study: &Study) -> String {
    let Some(first) = study.variants.iter().find(|v| !v.scales.is_empty()) else {
        return String::new();
    };
    let mut t = String::from("\nnovel_view at other sizes than the training one (PSNR ↑ / SSIM ↑):\n\n| variant |");
    let mut rule = String::from("|---|");
    for c in &first.scales {
        t += &format!(" {}× ({}×{}) |", c.scale, c.image.0, c.image.1);
        rule += "---:|";
    }
    t += &format!("\n{rule}\n");
    for v in study.variants.iter().filter(|v| v.skipped.is_none()) {
        t += &format!("| {} |", v.label);
        for c in &v.scales {
            t += &format!(" {} / {} |", MeanStd::cell(Some(c.psnr), 2), MeanStd::cell(Some(c.ssim), 4));
        }
        t += "\n";
    }
    t += &format!(
        "\nEach against the dataset's images box-filtered to that size, over {} views.\n",
        first.scales.first().map_or(0, |c| c.views)
    );
    t
}
