//! The real validation set (`validation/`): label files made with psvmark for real top
//! views that live in `../shared/data` (not ours to ship). Skipped when that folder is absent.

use assert_cmd::Command;
use psvmark::ClassTable;
use psvmark::dataset::Dataset;
use psvmark::formats::label_file::{LabelFile, ReviewStatus};
use std::path::{Path, PathBuf};

const SETS: [&str; 2] = ["validation/real-ps2", "validation/real-garage"];

fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipped: {} is absent", dir.display());
        None
    }
}

fn set(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

#[test]
fn every_label_is_accepted_fits_its_real_image_and_never_trains() {
    let Some(_) = shared_data() else { return };
    let classes = ClassTable::default();
    let mut labelled = 0;
    for name in SETS {
        let dataset = Dataset::open(&set(name)).unwrap();
        assert!(dataset.settings.cm_per_px.is_some(), "{name} states its ground scale");
        let val = dataset.split_or_default("val").unwrap();
        assert!(dataset.split_or_default("test").unwrap().is_empty());
        let train = dataset.split_or_default("train").unwrap();
        assert!(val.iter().all(|stem| !train.contains(stem)), "{name}: a validation image in the train split");
        for stem in &val {
            let label_path = dataset.label_path(stem);
            let label = LabelFile::load(&label_path, &classes).unwrap();
            assert_eq!(label.review.status, ReviewStatus::Accepted, "{}", label_path.display());
            assert!(!label.regions.is_empty());
            let image = label.confined_image_path(&label_path).unwrap().unwrap_or_else(|| panic!("{}: its image is not found", label_path.display()));
            assert_eq!(image::image_dimensions(&image).unwrap(), (label.width, label.height));
            labelled += 1;
        }
    }
    assert!(labelled >= 12, "the issue asks for at least 12 real validation images, there are {labelled}");
}

#[test]
fn eval_scores_both_sets_as_one_each_at_its_ground_scale() {
    let Some(_) = shared_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("real.json");
    let mut eval = Command::cargo_bin("psvmark").unwrap();
    eval.args(["eval", "--split", "val", "--no-mirror", "--out"]).arg(&report);
    for name in SETS {
        eval.arg("--data").arg(set(name));
    }
    let out = eval.output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("1.667 cm per pixel (from dataset.json)") && stderr.contains("2.000 cm per pixel (from dataset.json)"), "{stderr}");
    println!("{}", String::from_utf8_lossy(&out.stdout));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(report["summary"]["images"], 15);
    // Every marking class but white_dashed is labelled somewhere in the set.
    let labelled: Vec<u64> = report["confusion"].as_array().unwrap().iter().map(|row| row.as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).sum()).collect();
    assert!(labelled.iter().enumerate().all(|(class, &pixels)| class == 3 || pixels > 0), "{labelled:?}");
}

/// The real training set (`training/real-ps2`): each label fits its real image, and no
/// training frame is a validation frame or within 20 frames of one in the same drive (the
/// ps2.0 stems are `<date>-<drive>-<frame>`): near-duplicates would score the model on
/// what it trained on.
#[test]
fn the_real_training_set_keeps_away_from_the_validation_frames() {
    let Some(_) = shared_data() else { return };
    let classes = ClassTable::default();
    let frame = |stem: &str| {
        let (drive, number) = stem.rsplit_once('-').unwrap();
        (drive.to_string(), number.parse::<i64>().unwrap())
    };
    let validation: Vec<(String, i64)> = Dataset::open(&set("validation/real-ps2")).unwrap().split_or_default("val").unwrap().iter().map(|s| frame(s)).collect();
    let training = Dataset::open(&set("training/real-ps2")).unwrap();
    let train = training.split_or_default("train").unwrap();
    assert!(train.len() >= 20, "{}", train.len());
    assert!(training.split_or_default("val").unwrap().is_empty());
    for stem in &train {
        let (drive, number) = frame(stem);
        assert!(validation.iter().all(|(d, n)| *d != drive || (n - number).abs() > 20), "{stem} is within 20 frames of a validation frame");
        let label_path = training.label_path(stem);
        let label = LabelFile::load(&label_path, &classes).unwrap();
        let image = label.confined_image_path(&label_path).unwrap().unwrap_or_else(|| panic!("{}: its image is not found", label_path.display()));
        assert_eq!(image::image_dimensions(&image).unwrap(), (label.width, label.height));
    }
}

/// The real slot truth (`validation/*/slots/`, ps2.0 JSON): the slots of the labels' own
/// layout, each checked by eye on its overlay. The labels' layout finds every one of them
/// again, so a relabel that moves or loses a slot shows here; the default model's slots are
/// scored against them and printed (`docs/formats.md` gives the figures).
#[test]
fn the_real_slot_truth_is_the_labels_layout_and_scores_the_model() {
    let Some(_) = shared_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let layout = |source: &str, score: &Path| {
        let mut command = Command::cargo_bin("psvmark").unwrap();
        command.args(["layout", source]).arg(set("validation/real-ps2"));
        command.args(["--split", "val", "--no-mirror", "--truth"]).arg(set("validation/real-ps2"));
        command.arg("--out").arg(dir.path().join(source.trim_start_matches('-'))).arg("--score-out").arg(score);
        let out = command.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        println!("{}", String::from_utf8_lossy(&out.stdout));
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(score).unwrap()).unwrap()
    };
    let labels = layout("--masks", &dir.path().join("labels.json"));
    assert_eq!(labels["images"], 10);
    assert_eq!(labels["slots_labelled"], 11);
    for count in ["slots_found", "slots_matched", "slots_matched_by_points"] {
        assert_eq!(labels[count], 11, "{count}");
    }
    let model = layout("--images", &dir.path().join("model.json"));
    assert_eq!(model["slots_labelled"], 11);
    assert!(model["slots_found"].as_u64().unwrap() >= model["slots_matched"].as_u64().unwrap());
}
