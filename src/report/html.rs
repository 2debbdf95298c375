//! A self-contained HTML report: summary, per-class IoU bar chart (inline SVG),
//! confusion-matrix heat map (row-normalised) and the worst images with
//! error-view thumbnails embedded as base64 PNG. No external files or scripts.

use super::{Report, percent};
use crate::classes::ClassTable;
use crate::dataset::MaskFolder;
use crate::formats::overlay::{CORRECT, MISSED, SPURIOUS, error_view};
use base64::Engine;

pub const WORST_IMAGES: usize = 12;
const THUMBNAIL_SIZE: u32 = 200;

pub struct Thumbnail {
    pub stem: String,
    /// PNG bytes, base64-encoded.
    pub png_base64: String,
}

/// Error view (correct / missed / spurious) of one image, downscaled.
pub fn render_thumbnail(stem: &str, labels: &MaskFolder, predictions: &MaskFolder, classes: &ClassTable) -> crate::Result<Thumbnail> {
    let label = labels.load(stem, classes)?;
    let pred = predictions.load(stem, classes)?;
    let image = labels
        .image_path(stem, classes)
        .and_then(|p| crate::formats::image_file::read_rgb(&p).ok())
        .filter(|i| i.dimensions() == label.dimensions());
    let view = error_view(image.as_ref(), &label, &pred, None);
    let scale = THUMBNAIL_SIZE as f64 / view.width().max(view.height()) as f64;
    let (w, h) = (((view.width() as f64 * scale).round() as u32).max(1), ((view.height() as f64 * scale).round() as u32).max(1));
    let small = image::imageops::resize(&view, w, h, image::imageops::FilterType::Triangle);
    let mut png = Vec::new();
    small
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .expect("encoding a PNG in memory cannot fail");
    Ok(Thumbnail { stem: stem.to_string(), png_base64: base64::engine::general_purpose::STANDARD.encode(png) })
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn rgb(color: [u8; 3]) -> String {
    format!("rgb({},{},{})", color[0], color[1], color[2])
}

pub fn render(report: &Report, thumbnails: &[Thumbnail]) -> String {
    let s = &report.summary;
    let mut out = String::from(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>psvmark segmentation report</title>\n<style>\n\
body{font-family:system-ui,sans-serif;margin:2em;color:#222;max-width:1100px}\
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}\
th:first-child,td:first-child{text-align:left}.cards{display:flex;gap:1em}.card{background:#f3f5f8;padding:1em 1.5em;border-radius:6px}\
.card b{font-size:1.6em;display:block}.thumbs{display:flex;flex-wrap:wrap;gap:1em}.thumbs figure{margin:0}\
.legend span{display:inline-block;width:12px;height:12px;margin:0 4px 0 12px;vertical-align:middle}\n</style></head><body>\n\
<h1>Segmentation report</h1>\n",
    );
    out.push_str(&format!(
        "<div class=\"cards\"><div class=\"card\">mIoU<b>{} %</b></div><div class=\"card\">pixel accuracy<b>{} %</b></div>\
<div class=\"card\">mean pixel accuracy<b>{} %</b></div><div class=\"card\">images<b>{}</b></div></div>\n\
<p>{} pixels. mIoU is the mean of IoU over {} classes, background included (as in the paper's Table III).</p>\n",
        percent(s.miou),
        percent(s.pixel_accuracy),
        percent(s.mean_pixel_accuracy),
        s.images,
        s.pixels,
        s.miou_classes
    ));
    out.push_str("<h2>Per-class IoU</h2>\n");
    out.push_str(&iou_bars(report));
    out.push_str("<h2>Confusion matrix</h2>\n<p>Rows = label, columns = prediction; colour = share of the row, number = pixels.</p>\n");
    out.push_str(&heat_map(report));
    out.push_str(&worst_images(report, thumbnails));
    if !report.skipped.is_empty() {
        out.push_str("<h2>Skipped</h2>\n<ul>\n");
        for p in &report.skipped {
            out.push_str(&format!("<li>{}: {}</li>\n", escape(&p.stem), escape(&p.problem)));
        }
        out.push_str("</ul>\n");
    }
    out.push_str("</body></html>\n");
    out
}

fn iou_bars(report: &Report) -> String {
    let classes = ClassTable::default();
    let (bar_height, label_width, chart_width) = (26, 130, 520);
    let height = report.classes.len() * bar_height + 10;
    let mut svg = format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{height}\" role=\"img\" aria-label=\"per-class IoU\">\n", label_width + chart_width + 70);
    for (i, c) in report.classes.iter().enumerate() {
        let y = i * bar_height + 5;
        let width = (c.iou.unwrap_or(0.0) * chart_width as f64).round();
        let color = classes.color(c.index).map_or("rgb(120,120,120)".to_string(), rgb);
        svg.push_str(&format!(
            "<text x=\"0\" y=\"{}\" font-size=\"13\">{}</text><rect x=\"{label_width}\" y=\"{y}\" width=\"{width}\" height=\"{}\" fill=\"{color}\"/>\
<text x=\"{}\" y=\"{}\" font-size=\"13\">{} %</text>\n",
            y + 17,
            escape(&c.name),
            bar_height - 6,
            label_width as f64 + width + 6.0,
            y + 17,
            percent(c.iou)
        ));
    }
    svg.push_str("</svg>\n");
    svg
}

fn heat_map(report: &Report) -> String {
    let mut out = String::from("<table><tr><th>label \\ prediction</th>");
    for c in &report.classes {
        out.push_str(&format!("<th>{}</th>", escape(&c.name)));
    }
    out.push_str("</tr>\n");
    for (c, row) in report.classes.iter().zip(&report.confusion) {
        let row_total: u64 = row.iter().sum();
        out.push_str(&format!("<tr><th>{}</th>", escape(&c.name)));
        for &n in row {
            let share = if row_total > 0 { n as f64 / row_total as f64 } else { 0.0 };
            let shade = (255.0 - share * 200.0).round() as u8;
            let ink = if share > 0.6 { "#fff" } else { "#222" };
            out.push_str(&format!("<td style=\"background:rgb({shade},{shade},255);color:{ink}\" title=\"{:.2} % of the row\">{n}</td>", share * 100.0));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
    out
}

fn worst_images(report: &Report, thumbnails: &[Thumbnail]) -> String {
    let mut out = format!("<h2>Worst images</h2>\n<p class=\"legend\">Thumbnails:<span style=\"background:{}\"></span>correct<span style=\"background:{}\"></span>missed (false negative)<span style=\"background:{}\"></span>spurious (false positive)</p>\n<div class=\"thumbs\">\n", rgb(CORRECT), rgb(MISSED), rgb(SPURIOUS));
    for t in thumbnails {
        let miou = report.images.iter().find(|r| r.stem == t.stem).and_then(|r| r.miou);
        out.push_str(&format!(
            "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}: mIoU {2} %</figcaption></figure>\n",
            escape(&t.stem),
            t.png_base64,
            percent(miou)
        ));
    }
    out.push_str("</div>\n<table><tr><th>image</th><th>mIoU (%)</th><th>pixel accuracy (%)</th>");
    for c in &report.classes {
        out.push_str(&format!("<th>{}</th>", escape(&c.name)));
    }
    out.push_str("</tr>\n");
    for row in report.images.iter().take(WORST_IMAGES * 4) {
        out.push_str(&format!("<tr><td>{}</td><td>{}</td><td>{}</td>", escape(&row.stem), percent(row.miou), percent(row.pixel_accuracy)));
        for iou in row.iou {
            out.push_str(&format!("<td>{}</td>", percent(iou)));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</table>\n");
    out
}
