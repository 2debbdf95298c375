//! Scoring a folder of predictions against a folder of labels (SPEC §4) and the
//! report files: JSON (full detail), CSV (one row per image), Markdown, HTML.
//!
//! Images are scored in parallel and streamed: only one confusion matrix and one
//! small row per image are kept, never the masks.

pub mod agreement;
mod csv;
mod html;
mod markdown;

use crate::classes::{ClassTable, NUM_CLASSES};
use crate::dataset::MaskFolder;
use crate::formats::label_file::{LabelFile, ReviewStatus};
use crate::metrics::ConfusionMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::Path;

pub use html::{Thumbnail, render_thumbnail};
pub use markdown::table_iii;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub summary: Summary,
    pub classes: Vec<ClassRow>,
    /// Rows = label class, columns = predicted class, pixel counts.
    pub confusion: [[u64; NUM_CLASSES]; NUM_CLASSES],
    /// Sorted worst mIoU first.
    pub images: Vec<ImageRow>,
    /// Files that could not be scored (only with `allow_missing`; otherwise they are an error).
    pub skipped: Vec<Problem>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub pixel_accuracy: Option<f64>,
    pub mean_pixel_accuracy: Option<f64>,
    pub miou: Option<f64>,
    /// How many classes had an IoU and entered the mean (6 unless a class is in
    /// neither labels nor predictions; such a class has `iou: null`).
    pub miou_classes: usize,
    pub images: usize,
    pub pixels: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassRow {
    pub index: u8,
    pub name: String,
    pub iou: Option<f64>,
    pub pixel_accuracy: Option<f64>,
    pub gt_pixels: u64,
    pub pred_pixels: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRow {
    pub stem: String,
    pub pixel_accuracy: Option<f64>,
    /// Mean over the classes present in this image's label or prediction.
    pub miou: Option<f64>,
    pub iou: [Option<f64>; NUM_CLASSES],
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Problem {
    pub stem: String,
    pub problem: String,
}

#[derive(Debug, Clone, Default)]
pub struct ReportOptions {
    /// Skip (and list) unmatched, unreadable or mis-sized files instead of failing.
    pub allow_missing: bool,
    /// Score only images whose label file has this review status.
    pub status: Option<ReviewStatus>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{}", format_problems(.0))]
    Problems(Vec<Problem>),
    #[error("{0}")]
    Input(#[from] crate::error::Error),
}

fn format_problems(problems: &[Problem]) -> String {
    let mut text = format!("{} file(s) could not be scored (use --allow-missing to skip them):", problems.len());
    for p in problems {
        text.push_str(&format!("\n  {}: {}", p.stem, p.problem));
    }
    text
}

/// Scores every stem of `predictions` against `labels`. `on_image` is called once per
/// scored or failed image (for progress bars).
pub fn evaluate(
    labels: &MaskFolder,
    predictions: &MaskFolder,
    classes: &ClassTable,
    options: &ReportOptions,
    on_image: &(dyn Fn() + Sync),
) -> Result<Report, ReportError> {
    let (scored, skipped) = score_images(labels, predictions, classes, options, on_image)?;
    Ok(report_of(scored, skipped, classes))
}

/// [`evaluate`], and a report of each group of stems apart, from the same pass over the
/// images (each mask read once).
pub fn evaluate_groups(
    labels: &MaskFolder,
    predictions: &MaskFolder,
    classes: &ClassTable,
    options: &ReportOptions,
    on_image: &(dyn Fn() + Sync),
    groups: &[&BTreeSet<String>],
) -> Result<(Report, Vec<Report>), ReportError> {
    let (scored, skipped) = score_images(labels, predictions, classes, options, on_image)?;
    let reports = groups
        .iter()
        .map(|group| {
            let scored = scored.iter().filter(|(row, _)| group.contains(&row.stem)).cloned().collect();
            let skipped = skipped.iter().filter(|problem| group.contains(&problem.stem)).cloned().collect();
            report_of(scored, skipped, classes)
        })
        .collect();
    Ok((report_of(scored, skipped, classes), reports))
}

/// One image's row of the report and its confusion matrix.
type ScoredImage = (ImageRow, ConfusionMatrix);

/// Each matched image's row and confusion matrix, and the files that could not be scored
/// (an error unless `options.allow_missing`).
fn score_images(
    labels: &MaskFolder,
    predictions: &MaskFolder,
    classes: &ClassTable,
    options: &ReportOptions,
    on_image: &(dyn Fn() + Sync),
) -> Result<(Vec<ScoredImage>, Vec<Problem>), ReportError> {
    if options.status.is_some() && labels.kind != crate::dataset::MaskKind::Polygons {
        return Err(crate::error::Error::invalid(&labels.dir, "--status needs polygon label files (index masks carry no review status)").into());
    }
    // Labels of another review status are left out before predictions are matched: an
    // image that is not scored needs no prediction. A label that cannot be read stays in,
    // so that its error is reported.
    let selected: Vec<&String> = labels
        .files
        .par_iter()
        .filter(|(_, path)| options.status.is_none_or(|wanted| LabelFile::load(path, classes).map_or(true, |file| file.review.status == wanted)))
        .map(|(stem, _)| stem)
        .collect();
    let mut problems = Vec::new();
    for stem in selected.iter().filter(|s| !predictions.files.contains_key(**s)) {
        problems.push(Problem { stem: stem.to_string(), problem: format!("no prediction in {}", predictions.dir.display()) });
    }
    for (stem, path) in predictions.files.iter().filter(|(s, _)| !labels.files.contains_key(*s)) {
        problems.push(Problem { stem: stem.clone(), problem: format!("{} has no label in {}", path.display(), labels.dir.display()) });
    }
    let matched: Vec<&String> = selected.into_iter().filter(|s| predictions.files.contains_key(*s)).collect();

    let scored: Vec<Result<(ImageRow, ConfusionMatrix), Problem>> = matched
        .par_iter()
        .map(|stem| {
            let result = score_image(stem, labels, predictions, classes);
            on_image();
            result.map_err(|problem| Problem { stem: stem.to_string(), problem })
        })
        .collect();

    let mut images = Vec::new();
    for result in scored {
        match result {
            Ok(image) => images.push(image),
            Err(problem) => problems.push(problem),
        }
    }
    problems.sort_by(|a, b| a.stem.cmp(&b.stem));
    if !problems.is_empty() && !options.allow_missing {
        return Err(ReportError::Problems(problems));
    }
    Ok((images, problems))
}

/// The report of scored images: their summed confusion matrix, their rows worst first.
fn report_of(scored: Vec<ScoredImage>, skipped: Vec<Problem>, classes: &ClassTable) -> Report {
    let mut total = ConfusionMatrix::new();
    let mut images = Vec::with_capacity(scored.len());
    for (row, matrix) in scored {
        total.merge(&matrix);
        images.push(row);
    }
    // Worst first; images without any IoU last; ties by stem for stable output.
    images.sort_by(|a, b| {
        let key = |r: &ImageRow| r.miou.unwrap_or(f64::INFINITY);
        key(a).total_cmp(&key(b)).then_with(|| a.stem.cmp(&b.stem))
    });
    build_report(&total, images, skipped, classes)
}

fn score_image(
    stem: &str,
    labels: &MaskFolder,
    predictions: &MaskFolder,
    classes: &ClassTable,
) -> Result<(ImageRow, ConfusionMatrix), String> {
    let label = labels.load(stem, classes).map_err(|e| e.to_string())?;
    let pred = predictions.load(stem, classes).map_err(|e| e.to_string())?;
    if label.dimensions() != pred.dimensions() {
        return Err(format!(
            "prediction {} is {}x{} but the label {} is {}x{} (predictions are never resized)",
            predictions.files[stem].display(),
            pred.width(),
            pred.height(),
            labels.files[stem].display(),
            label.width(),
            label.height()
        ));
    }
    let mut matrix = ConfusionMatrix::new();
    matrix.add_masks(label.as_raw(), pred.as_raw()).map_err(|e| e.to_string())?;
    let row = ImageRow { stem: stem.to_string(), pixel_accuracy: matrix.pixel_accuracy(), miou: matrix.miou(), iou: matrix.iou() };
    Ok((row, matrix))
}

pub fn build_report(total: &ConfusionMatrix, images: Vec<ImageRow>, skipped: Vec<Problem>, classes: &ClassTable) -> Report {
    let iou = total.iou();
    let accuracy = total.class_pixel_accuracy();
    let (gt, pred) = (total.label_pixels(), total.predicted_pixels());
    Report {
        summary: Summary {
            pixel_accuracy: total.pixel_accuracy(),
            mean_pixel_accuracy: total.mean_pixel_accuracy(),
            miou: total.miou(),
            miou_classes: iou.iter().flatten().count(),
            images: images.len(),
            pixels: total.total(),
        },
        classes: (0..NUM_CLASSES)
            .map(|c| ClassRow {
                index: c as u8,
                name: classes.name(c as u8).to_string(),
                iou: iou[c],
                pixel_accuracy: accuracy[c],
                gt_pixels: gt[c],
                pred_pixels: pred[c],
            })
            .collect(),
        confusion: total.counts,
        images,
        skipped,
    }
}

impl Report {
    pub fn to_json(&self) -> String {
        let mut text = serde_json::to_string_pretty(self).expect("reports always serialize");
        text.push('\n');
        text
    }

    pub fn to_csv(&self) -> String {
        csv::render(self)
    }

    pub fn to_markdown(&self) -> String {
        markdown::render(self)
    }

    pub fn to_html(&self, thumbnails: &[Thumbnail]) -> String {
        html::render(self, thumbnails)
    }
}

/// Which report files to write; they are written together, all or nothing.
#[derive(Debug, Clone, Default)]
pub struct ReportFiles<'a> {
    pub json: Option<&'a Path>,
    pub csv: Option<&'a Path>,
    pub markdown: Option<&'a Path>,
    pub html: Option<&'a Path>,
}

/// Writes the requested files. Thumbnails for the HTML page are rendered from the
/// worst images' label and prediction (over the image when it can be found).
pub fn write_files(
    report: &Report,
    files: &ReportFiles,
    labels: &MaskFolder,
    predictions: &MaskFolder,
    classes: &ClassTable,
) -> crate::Result<()> {
    let inputs = crate::output_guard::input_folders([labels.dir.as_path(), predictions.dir.as_path()]);
    for path in [files.json, files.csv, files.markdown, files.html].into_iter().flatten() {
        crate::output_guard::refuse_file_in_input_folder(path, &inputs)?;
    }
    let html = files.html.map(|path| {
        let thumbnails: Vec<Thumbnail> = report
            .images
            .iter()
            .take(html::WORST_IMAGES)
            .filter_map(|row| render_thumbnail(&row.stem, labels, predictions, classes).ok())
            .collect();
        (path, report.to_html(&thumbnails))
    });
    let contents: Vec<(&Path, String)> = [
        files.json.map(|path| (path, report.to_json())),
        files.csv.map(|path| (path, report.to_csv())),
        files.markdown.map(|path| (path, report.to_markdown())),
        html,
    ]
    .into_iter()
    .flatten()
    .collect();
    let bytes: Vec<(&Path, &[u8])> = contents.iter().map(|(path, text)| (*path, text.as_bytes())).collect();
    crate::atomic::write_all_atomic(&bytes)
}

/// Formats a fraction as a percentage with two decimals, `–` for none.
pub fn percent(value: Option<f64>) -> String {
    value.map_or_else(|| "–".to_string(), |v| format!("{:.2}", v * 100.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slots(root: &Path, widths: &[(&str, f64)]) -> MaskFolder {
        std::fs::create_dir_all(root).unwrap();
        for (stem, right) in widths {
            let mut label = LabelFile::new(format!("../images/{stem}.png"), 10, 10);
            label.push_region("parking_slot", vec![[0.0, 0.0], [*right, 0.0], [*right, 10.0], [0.0, 10.0]]);
            label.save(&root.join(format!("{stem}.json"))).unwrap();
        }
        MaskFolder::open(root).unwrap()
    }

    #[test]
    fn each_group_scores_as_its_images_alone() {
        let dir = tempfile::tempdir().unwrap();
        let labels = slots(&dir.path().join("labels"), &[("a1", 5.0), ("a2", 5.0), ("b1", 5.0)]);
        let predictions = slots(&dir.path().join("pred"), &[("a1", 5.0), ("a2", 4.0), ("b1", 8.0)]);
        let (classes, options) = (ClassTable::default(), ReportOptions::default());
        let group = |stems: &[&str]| stems.iter().map(|s| s.to_string()).collect::<BTreeSet<String>>();
        let (a, b) = (group(&["a1", "a2"]), group(&["b1"]));
        let (whole, groups) = evaluate_groups(&labels, &predictions, &classes, &options, &|| {}, &[&a, &b]).unwrap();
        assert_eq!(whole, evaluate(&labels, &predictions, &classes, &options, &|| {}).unwrap());
        let alone = |stems: &BTreeSet<String>| {
            let only = |folder: &MaskFolder| MaskFolder { files: folder.files.iter().filter(|(s, _)| stems.contains(*s)).map(|(s, p)| (s.clone(), p.clone())).collect(), ..folder.clone() };
            evaluate(&only(&labels), &only(&predictions), &classes, &options, &|| {}).unwrap()
        };
        assert_eq!(groups, [alone(&a), alone(&b)]);
        assert_eq!(groups[1].classes[1].iou, Some(5.0 / 8.0));
        assert_ne!(groups[0].summary.miou, whole.summary.miou);
    }
}
