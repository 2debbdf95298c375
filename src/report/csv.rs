//! CSV: one row per image, worst first, fractions in 0..1, empty cells for no value.

use super::Report;

pub fn render(report: &Report) -> String {
    let mut out = String::from("stem,pixel_accuracy,miou");
    for class in &report.classes {
        out.push_str(&format!(",iou_{}", class.name));
    }
    out.push('\n');
    let cell = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.6}"));
    for row in &report.images {
        out.push_str(&quote(&row.stem));
        out.push_str(&format!(",{},{}", cell(row.pixel_accuracy), cell(row.miou)));
        for iou in row.iou {
            out.push(',');
            out.push_str(&cell(iou));
        }
        out.push('\n');
    }
    out
}

/// RFC 4180 quoting for stems that contain separators or quotes.
fn quote(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) { format!("\"{}\"", field.replace('"', "\"\"")) } else { field.to_string() }
}

#[cfg(test)]
mod tests {
    #[test]
    fn quotes_awkward_stems() {
        assert_eq!(super::quote("a,b"), "\"a,b\"");
        assert_eq!(super::quote("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(super::quote("plain"), "plain");
    }
}
