//! Markdown: the paper's Table III layout (per-class IoU, pacc, mIoU, in percent),
//! the confusion matrix and the worst images.

use super::{Report, percent};

pub fn render(report: &Report) -> String {
    let s = &report.summary;
    let mut out = String::from("# Segmentation report\n\n");
    out.push_str(&format!(
        "{} images, {} pixels. mIoU is the mean over {} classes (background included){}.\n\n",
        s.images,
        s.pixels,
        s.miou_classes,
        if s.miou_classes < report.classes.len() { "; classes with no pixel in labels or predictions have no IoU and are left out" } else { "" }
    ));
    out.push_str(&table_iii(&[("prediction", report)]));
    out.push_str(&format!("\nMean pixel accuracy: {} %\n", percent(s.mean_pixel_accuracy)));

    out.push_str("\n## Per class\n\n| class | IoU (%) | pixel accuracy (%) | label pixels | predicted pixels |\n|---|---:|---:|---:|---:|\n");
    for c in &report.classes {
        out.push_str(&format!("| {} | {} | {} | {} | {} |\n", c.name, percent(c.iou), percent(c.pixel_accuracy), c.gt_pixels, c.pred_pixels));
    }

    out.push_str("\n## Confusion matrix (rows = label, columns = prediction, pixels)\n\n| label \\ prediction |");
    for c in &report.classes {
        out.push_str(&format!(" {} |", c.name));
    }
    out.push_str("\n|---|");
    out.push_str(&"---:|".repeat(report.classes.len()));
    out.push('\n');
    for (c, row) in report.classes.iter().zip(&report.confusion) {
        out.push_str(&format!("| {} |", c.name));
        for n in row {
            out.push_str(&format!(" {n} |"));
        }
        out.push('\n');
    }

    out.push_str("\n## Images, worst first\n\n| image | mIoU (%) | pixel accuracy (%) |\n|---|---:|---:|\n");
    for row in &report.images {
        out.push_str(&format!("| {} | {} | {} |\n", row.stem, percent(row.miou), percent(row.pixel_accuracy)));
    }
    if !report.skipped.is_empty() {
        out.push_str("\n## Skipped\n\n");
        for p in &report.skipped {
            out.push_str(&format!("- {}: {}\n", p.stem, p.problem));
        }
    }
    out
}

/// The layout of the paper's Table III: one row per (name, report), per-class IoU,
/// pixel accuracy and mIoU in percent.
pub fn table_iii(rows: &[(&str, &Report)]) -> String {
    let Some((_, first)) = rows.first() else { return String::new() };
    let mut out = String::from("| model |");
    for c in &first.classes {
        out.push_str(&format!(" {} |", c.name));
    }
    out.push_str(" pacc | mIoU |\n|---|");
    out.push_str(&"---:|".repeat(first.classes.len() + 2));
    out.push('\n');
    for (name, report) in rows {
        out.push_str(&format!("| {name} |"));
        for c in &report.classes {
            out.push_str(&format!(" {} |", percent(c.iou)));
        }
        out.push_str(&format!(" {} | {} |\n", percent(report.summary.pixel_accuracy), percent(report.summary.miou)));
    }
    out
}
