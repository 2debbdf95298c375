//! Agreement between two labelers of the same images: one label folder scored against the
//! other with the paper's metrics (IoU is symmetric, so it does not matter which is which),
//! the images they disagree on most first. Images only one of them labelled are listed,
//! not scored.

use super::{Problem, Report, ReportError, ReportOptions, evaluate};
use crate::classes::ClassTable;
use crate::dataset::MaskFolder;

/// Scores `b` against `a` on the images both labelled; the report's `skipped` lists the
/// images only one of them has.
pub fn agreement(a: &MaskFolder, b: &MaskFolder, classes: &ClassTable, on_image: &(dyn Fn() + Sync)) -> Result<Report, ReportError> {
    let only = |this: &MaskFolder, other: &MaskFolder, name: &str| -> Vec<Problem> {
        this.files
            .keys()
            .filter(|stem| !other.files.contains_key(*stem))
            .map(|stem| Problem { stem: stem.clone(), problem: format!("labelled only by {name} ({})", this.dir.display()) })
            .collect()
    };
    let mut skipped = only(a, b, "A");
    skipped.extend(only(b, a, "B"));
    let shared = |folder: &MaskFolder, other: &MaskFolder| MaskFolder {
        files: folder.files.iter().filter(|(stem, _)| other.files.contains_key(*stem)).map(|(s, p)| (s.clone(), p.clone())).collect(),
        ..folder.clone()
    };
    let mut report = evaluate(&shared(a, b), &shared(b, a), classes, &ReportOptions::default(), on_image)?;
    skipped.sort_by(|x, y| x.stem.cmp(&y.stem));
    report.skipped = skipped;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::label_file::LabelFile;

    fn labeler(root: &std::path::Path, slots: &[(&str, f64)]) {
        std::fs::create_dir_all(root).unwrap();
        for (stem, right) in slots {
            let mut label = LabelFile::new(format!("../images/{stem}.png"), 10, 10);
            label.push_region("parking_slot", vec![[0.0, 0.0], [*right, 0.0], [*right, 10.0], [0.0, 10.0]]);
            label.save(&root.join(format!("{stem}.json"))).unwrap();
        }
    }

    #[test]
    fn scores_the_shared_images_worst_first_and_lists_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        labeler(&a, &[("same", 5.0), ("differs", 4.0), ("only_a", 5.0)]);
        labeler(&b, &[("same", 5.0), ("differs", 8.0), ("only_b", 5.0)]);
        let (a, b) = (MaskFolder::open(&a).unwrap(), MaskFolder::open(&b).unwrap());
        let report = agreement(&a, &b, &ClassTable::default(), &|| {}).unwrap();
        assert_eq!(report.summary.images, 2);
        let stems: Vec<&str> = report.images.iter().map(|row| row.stem.as_str()).collect();
        assert_eq!(stems, ["differs", "same"], "most disagreement first");
        assert_eq!(report.images[0].iou[1], Some(0.5), "slot 4 wide inside slot 8 wide");
        assert_eq!(report.images[1].miou, Some(1.0));
        let skipped: Vec<(&str, bool)> = report.skipped.iter().map(|p| (p.stem.as_str(), p.problem.contains("only by A"))).collect();
        assert_eq!(skipped, [("only_a", true), ("only_b", false)]);
        // IoU does not depend on which labeler is A.
        let swapped = agreement(&b, &a, &ClassTable::default(), &|| {}).unwrap();
        assert_eq!(swapped.summary.miou, report.summary.miou);
    }
}
