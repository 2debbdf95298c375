//! Integration tests: run the real `psvmark` binary on generated data.

use assert_cmd::Command;
use psvmark::ClassTable;
use psvmark::dataset::MaskFolder;
use psvmark::formats::label_file::LabelFile;
use psvmark::formats::mask_png::{read_mask, write_mask};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn psvmark() -> Command {
    Command::cargo_bin("psvmark").unwrap()
}

fn synth(dir: &Path, count: usize, seed: u64, size: u32) -> PathBuf {
    let out = dir.join(format!("synth_{seed}_{size}"));
    psvmark()
        .args(["synth", "--out", out.to_str().unwrap(), "--count", &count.to_string(), "--seed", &seed.to_string(), "--size", &size.to_string()])
        .assert()
        .success();
    out
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn stdout_of(cmd: &mut Command) -> String {
    String::from_utf8(cmd.output().unwrap().stdout).unwrap()
}

#[test]
fn help_explains_every_subcommand() {
    let help = stdout_of(psvmark().arg("--help"));
    for command in ["app", "report", "synth", "convert", "train", "infer", "eval", "layout", "pseudo-label", "calibrate", "widen", "average", "precision", "ablate", "bench", "bench-model", "bench-stitch", "rig", "stitch"] {
        assert!(help.contains(command), "{help}");
        psvmark().args([command, "--help"]).assert().success();
    }
}

#[test]
fn synth_writes_a_deterministic_dataset_folder() {
    let dir = tempfile::tempdir().unwrap();
    let a = synth(dir.path(), 10, 3, 256);
    let b = dir.path().join("again");
    psvmark().args(["synth", "--out", b.to_str().unwrap(), "--count", "10", "--seed", "3", "--size", "256"]).assert().success();
    for sub in ["images", "labels", "masks"] {
        assert_eq!(std::fs::read_dir(a.join(sub)).unwrap().count(), 10, "{sub}");
    }
    assert_eq!(std::fs::read(a.join("images/synth_000004.jpg")).unwrap(), std::fs::read(b.join("images/synth_000004.jpg")).unwrap());
    assert_eq!(std::fs::read(a.join("labels/synth_000004.json")).unwrap(), std::fs::read(b.join("labels/synth_000004.json")).unwrap());
    let lines = |name: &str| std::fs::read_to_string(a.join("splits").join(name)).unwrap().lines().count();
    assert_eq!((lines("train.txt"), lines("val.txt"), lines("test.txt")), (6, 1, 3));
    // The mask is exactly the rasterised label file.
    let classes = ClassTable::default();
    let label = LabelFile::load(&a.join("labels/synth_000004.json"), &classes).unwrap();
    assert_eq!(label.to_mask(&classes), read_mask(&a.join("masks/synth_000004.png")).unwrap());
    assert!(label.image_path(&a.join("labels/synth_000004.json")).is_file());
}

#[test]
fn synth_through_the_bundled_rig_writes_the_same_folder_layout() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rig");
    // `--rig` without a value: the bundled virtual rig.
    psvmark().args(["synth", "--out", out.to_str().unwrap(), "--count", "2", "--seed", "4", "--size", "200", "--rig"]).assert().success();
    for sub in ["images", "labels", "masks"] {
        assert_eq!(std::fs::read_dir(out.join(sub)).unwrap().count(), 2, "{sub}");
    }
    assert!(out.join("splits/train.txt").is_file());
    let classes = ClassTable::default();
    let label = LabelFile::load(&out.join("labels/synth_000001.json"), &classes).unwrap();
    assert_eq!(label.to_mask(&classes), read_mask(&out.join("masks/synth_000001.png")).unwrap());
    let image = image::open(out.join("images/synth_000001.jpg")).unwrap();
    assert_eq!((image.width(), image.height()), (200, 200));
    // A rig whose view is not square is refused, naming the problem.
    let mut rig: Value = read_json(&psvmark::assets::default_rig_path());
    rig["view"]["height_px"] = 800.into();
    let odd = dir.path().join("odd.rig.json");
    std::fs::write(&odd, rig.to_string()).unwrap();
    let refused = psvmark().args(["synth", "--out", dir.path().join("no").to_str().unwrap(), "--count", "1", "--rig", odd.to_str().unwrap()]).assert().failure();
    assert!(String::from_utf8_lossy(&refused.get_output().stderr).contains("square"));
}

#[test]
fn report_of_labels_against_their_own_masks_is_perfect_and_writes_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 6, 1, 256);
    let out = dir.path().join("r");
    psvmark()
        .args(["report", "--labels", data.to_str().unwrap(), "--pred", data.join("masks").to_str().unwrap()])
        .args(["--out", out.with_extension("json").to_str().unwrap(), "--csv", out.with_extension("csv").to_str().unwrap()])
        .args(["--md", out.with_extension("md").to_str().unwrap(), "--html", out.with_extension("html").to_str().unwrap()])
        .assert()
        .success();
    let report = read_json(&out.with_extension("json"));
    assert_eq!(report["summary"]["images"], 6);
    assert_eq!(report["summary"]["pixels"], 6 * 256 * 256);
    assert_eq!(report["summary"]["pixel_accuracy"], 1.0);
    assert_eq!(report["classes"][0]["name"], "background");
    assert_eq!(report["confusion"].as_array().unwrap().len(), 6);
    assert_eq!(report["images"].as_array().unwrap().len(), 6);
    let csv = std::fs::read_to_string(out.with_extension("csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    assert!(csv.starts_with("stem,pixel_accuracy,miou,iou_background,iou_parking_slot"));
    let md = std::fs::read_to_string(out.with_extension("md")).unwrap();
    assert!(md.contains("| prediction |"), "{md}");
    let html = std::fs::read_to_string(out.with_extension("html")).unwrap();
    assert!(html.contains("<svg") && html.contains("data:image/png;base64,") && !html.contains("src=\"http"));
}

#[test]
fn report_files_are_written_all_or_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 3, 1, 128);
    let json = dir.path().join("r.json");
    std::fs::write(&json, "earlier report").unwrap();
    // The HTML page cannot be written: its folder would be below a regular file.
    let blocked_html = json.join("r.html");
    let output = psvmark()
        .args(["report", "--labels", data.to_str().unwrap(), "--pred", data.join("masks").to_str().unwrap()])
        .args(["--out", json.to_str().unwrap(), "--csv", dir.path().join("r.csv").to_str().unwrap()])
        .args(["--html", blocked_html.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("r.json"), "{output:?}");
    assert_eq!(std::fs::read_to_string(&json).unwrap(), "earlier report");
    assert!(!dir.path().join("r.csv").exists());

    // An HTML path that is a folder is found before any file is replaced.
    let folder_html = dir.path().join("page.html");
    std::fs::create_dir(&folder_html).unwrap();
    let output = psvmark()
        .args(["report", "--labels", data.to_str().unwrap(), "--pred", data.join("masks").to_str().unwrap()])
        .args(["--out", json.to_str().unwrap(), "--html", folder_html.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("page.html: is a folder"), "{output:?}");
    assert_eq!(std::fs::read_to_string(&json).unwrap(), "earlier report");
}

#[test]
fn report_and_convert_never_write_into_the_folders_they_read() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 3, 1, 128);
    let label = data.join("labels/synth_000000.json");
    let original = std::fs::read(&label).unwrap();
    let refused = |args: &[&str]| {
        let output = psvmark().args(args).output().unwrap();
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        assert!(stderr.contains("holds the inputs"), "{args:?}: {stderr}");
    };
    let (data_arg, masks_arg) = (data.to_str().unwrap(), data.join("masks"));
    refused(&["report", "--labels", data_arg, "--pred", masks_arg.to_str().unwrap(), "--out", label.to_str().unwrap()]);
    refused(&["report", "--labels", data_arg, "--pred", masks_arg.to_str().unwrap(), "--out", data.join("masks/r.json").to_str().unwrap()]);
    // Traced masks would replace the hand-made polygons; psvmark to psvmark would rewrite them.
    refused(&["convert", "--from", "masks", "--to", "psvmark", "--in", masks_arg.to_str().unwrap(), "--out", data_arg]);
    refused(&["convert", "--from", "psvmark", "--to", "psvmark", "--in", data_arg, "--out", data_arg]);
    refused(&["convert", "--from", "psvmark", "--to", "masks", "--in", data_arg, "--out", masks_arg.to_str().unwrap()]);
    assert_eq!(std::fs::read(&label).unwrap(), original);
    assert!(!data.join("masks/r.json").exists());

    // Next to the folders, or into a dataset folder that has no labels yet, is fine.
    psvmark().args(["report", "--labels", data_arg, "--pred", masks_arg.to_str().unwrap(), "--out", data.join("r.json").to_str().unwrap()]).assert().success();
    std::fs::remove_dir_all(data.join("labels")).unwrap();
    psvmark().args(["convert", "--from", "masks", "--to", "psvmark", "--in", masks_arg.to_str().unwrap(), "--out", data_arg]).assert().success();
    assert!(label.is_file());
}

#[test]
fn layout_finds_slots_and_lanes_in_label_masks_and_names_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 6, 3, 400);
    let out = dir.path().join("layout");
    let stdout = stdout_of(psvmark().args(["layout", "--masks", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--overlay"]));
    assert!(stdout.contains("6 images"), "{stdout}");
    let (mut slots, mut lanes) = (0, 0);
    for i in 0..6 {
        let file = read_json(&out.join(format!("synth_{i:06}.json")));
        assert_eq!((file["format"].as_str(), file["width"].as_u64(), file["cm_per_px"].as_f64()), (Some("psvmark.layout"), Some(400), Some(2.5)));
        assert!(file["image"].as_str().unwrap().ends_with(&format!("synth_{i:06}.jpg")), "{file}");
        for slot in file["slots"].as_array().unwrap() {
            assert_eq!(slot["corners_px"].as_array().unwrap().len(), 4);
            // A slot of a PSV scene is 1.8-7 m wide.
            assert!((180.0..=700.0).contains(&slot["width_cm"].as_f64().unwrap()), "{slot}");
            // Pixels and car-frame centimetres describe the same corner (origin at the centre, y up).
            let (px, cm) = (&slot["corners_px"][0], &slot["corners_cm"][0]);
            assert!((cm[0].as_f64().unwrap() - (px[0].as_f64().unwrap() - 200.0) * 2.5).abs() < 0.5, "{slot}");
            assert!((cm[1].as_f64().unwrap() - (200.0 - px[1].as_f64().unwrap()) * 2.5).abs() < 0.5, "{slot}");
        }
        for lane in file["lanes"].as_array().unwrap() {
            assert!(["white_solid", "white_dashed", "yellow_solid", "yellow_dashed"].contains(&lane["class"].as_str().unwrap()), "{lane}");
            assert!(lane["points_px"].as_array().unwrap().len() >= 2);
        }
        slots += file["slots"].as_array().unwrap().len();
        lanes += file["lanes"].as_array().unwrap().len();
        assert_eq!(image::image_dimensions(out.join(format!("overlays/synth_{i:06}.png"))).unwrap(), (400, 400));
    }
    assert!(slots > 0 && lanes > 0, "{slots} slots, {lanes} lanes");

    // Scored against the labels' own slots and lanes, on the dataset's test split (its
    // splits apply to its masks/ folder too): a perfect score.
    std::fs::write(data.join("splits/test.txt"), "synth_000001\nsynth_000004\n").unwrap();
    std::fs::write(data.join("splits/train.txt"), "synth_000000\nsynth_000002\nsynth_000003\n").unwrap();
    std::fs::write(data.join("splits/val.txt"), "synth_000005\n").unwrap();
    let score = dir.path().join("score.json");
    let stdout = stdout_of(psvmark().args(["layout", "--masks", data.join("masks").to_str().unwrap(), "--truth", data.to_str().unwrap(), "--split", "test"]).args(["--out", out.to_str().unwrap(), "--score-out", score.to_str().unwrap()]));
    assert!(stdout.contains("| slots |") && stdout.contains("| white_dashed |"), "{stdout}");
    let score = read_json(&score);
    let test_stems = std::fs::read_to_string(data.join("splits/test.txt")).unwrap().lines().count();
    assert_eq!(score["images"].as_u64(), Some(test_stems as u64));
    assert_eq!(score["slots_matched"], score["slots_labelled"]);
    assert_eq!(score["lane_labelled_found_cm"], score["lane_labelled_cm"]);
    assert_eq!((score["slots_matched_by_points"].clone(), score["points_matched"].clone()), (score["slots_labelled"].clone(), score["points_labelled"].clone()));

    // Scored against ps2.0 slot files written from the marking points and slots of the
    // labels: every point found is labelled and every labelled slot found, under both
    // rules (the files also hold the entrance ends of slots between separators as marks,
    // which the point finder does not report).
    let ps2 = dir.path().join("ps2");
    std::fs::create_dir(&ps2).unwrap();
    let classes = psvmark::ClassTable::default();
    let mut points = 0;
    for i in 0..6 {
        let mask = psvmark::formats::mask_png::read_mask(&data.join(format!("masks/synth_{i:06}.png"))).unwrap();
        let layout = psvmark::layout::extract_layout(&mask, &classes, 2.5, &psvmark::layout::LayoutOptions::default());
        points += layout.marking_points.len();
        psvmark::formats::ps2::Ps2Labels::from_layout(&layout).save(&ps2.join(format!("synth_{i:06}.json"))).unwrap();
    }
    assert!(points > 0, "the synthetic scenes have T and L marks");
    let ps2_score = dir.path().join("ps2-score.json");
    let stdout = stdout_of(psvmark().args(["layout", "--masks", data.join("masks").to_str().unwrap(), "--truth", ps2.to_str().unwrap()]).args(["--out", out.to_str().unwrap(), "--score-out", ps2_score.to_str().unwrap()]));
    assert!(stdout.contains("the slots and marking points of the ps2.0 files (no lanes)") && stdout.contains("| ps2.0: both entrance ends"), "{stdout}");
    let score = read_json(&ps2_score);
    assert_eq!(score["points_matched"], score["points_found"]);
    assert_eq!(score["points_found"].as_u64(), Some(points as u64));
    assert!(score["points_labelled"].as_u64().unwrap() >= points as u64);
    assert_eq!(score["slots_matched_by_points"], score["slots_labelled"]);

    let err = String::from_utf8(psvmark().args(["layout", "--masks", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--cm-per-px", "NaN"]).output().unwrap().stderr).unwrap();
    assert!(err.contains("--cm-per-px"), "{err}");
    // Layout files never replace label files.
    let label_before = std::fs::read(data.join("labels/synth_000000.json")).unwrap();
    for (input, out) in [(data.clone(), data.join("labels")), (data.join("labels"), data.join("labels")), (data.join("masks"), data.join("labels"))] {
        let err = String::from_utf8(psvmark().args(["layout", "--masks", input.to_str().unwrap(), "--out", out.to_str().unwrap()]).output().unwrap().stderr).unwrap();
        assert!(err.contains("holds the inputs"), "{err}");
    }
    assert_eq!(std::fs::read(data.join("labels/synth_000000.json")).unwrap(), label_before);
    // A broken mask is named and skipped; the other images' layouts are written.
    std::fs::remove_dir_all(data.join("labels")).unwrap();
    std::fs::write(data.join("masks/synth_000002.png"), b"\x89PNG broken").unwrap();
    let out = dir.path().join("layout_with_a_broken_mask");
    let output = psvmark().args(["layout", "--masks", data.to_str().unwrap(), "--out", out.to_str().unwrap()]).output().unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("skipped") && stderr.contains("synth_000002.png"), "{output:?}");
    assert!(out.join("synth_000001.json").is_file() && out.join("synth_000003.json").is_file());
    assert!(!out.join("synth_000002.json").exists());
    // So is a mask of another size than its image.
    write_mask(&data.join("masks/synth_000003.png"), &image::GrayImage::new(64, 64)).unwrap();
    let output = psvmark().args(["layout", "--masks", data.to_str().unwrap(), "--out", out.to_str().unwrap()]).output().unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("synth_000003.png: is 64x64 but its image"), "{output:?}");
}

#[test]
fn report_compares_two_labelers_and_sorts_worst_first() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 4, 2, 256);
    // Labeler B: shifts every region of one image by 4 px, drops the regions of another.
    let classes = ClassTable::default();
    let b = dir.path().join("labeler_b");
    std::fs::create_dir_all(&b).unwrap();
    for (stem, path) in MaskFolder::open(&data).unwrap().files {
        let mut label = LabelFile::load(&path, &classes).unwrap();
        if stem.ends_with('1') {
            label.regions.iter_mut().flat_map(|r| r.points.iter_mut()).for_each(|p| p[0] += 4.0);
        }
        if stem.ends_with('2') {
            label.regions.clear();
        }
        label.save(&b.join(format!("{stem}.json"))).unwrap();
    }
    let out = dir.path().join("r.json");
    psvmark().args(["report", "--labels", data.to_str().unwrap(), "--pred", b.to_str().unwrap(), "--out", out.to_str().unwrap()]).assert().success();
    let report = read_json(&out);
    let images = report["images"].as_array().unwrap();
    assert_eq!(images[0]["stem"], "synth_000002", "the image with every region dropped is worst");
    assert_eq!(images[1]["stem"], "synth_000001");
    assert_eq!(images[3]["miou"], 1.0);
    assert!(report["summary"]["miou"].as_f64().unwrap() < 1.0);
}

#[test]
fn report_fails_on_missing_mismatched_or_broken_files_unless_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 4, 5, 128);
    let pred = dir.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    for stem in ["synth_000000", "synth_000001"] {
        std::fs::copy(data.join(format!("masks/{stem}.png")), pred.join(format!("{stem}.png"))).unwrap();
    }
    write_mask(&pred.join("synth_000002.png"), &image::GrayImage::new(64, 64)).unwrap(); // wrong size
    std::fs::write(pred.join("extra.png"), b"not a png").unwrap(); // no label, undecodable
    let out = dir.path().join("r.json");
    let run = |allow: bool| {
        let mut cmd = psvmark();
        cmd.args(["report", "--labels", data.join("labels").to_str().unwrap(), "--pred", pred.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        if allow {
            cmd.arg("--allow-missing");
        }
        cmd.output().unwrap()
    };
    let failed = run(false);
    assert_eq!(failed.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(stderr.contains("synth_000003: no prediction"), "{stderr}");
    assert!(stderr.contains("synth_000002: prediction") && stderr.contains("is 64x64 but the label ") && stderr.contains("synth_000002.json is 128x128"), "{stderr}");
    assert!(stderr.contains("extra.png has no label"), "{stderr}");
    assert!(!out.exists(), "no report is written when files are missing");

    let allowed = run(true);
    assert!(allowed.status.success(), "{}", String::from_utf8_lossy(&allowed.stderr));
    let report = read_json(&out);
    assert_eq!(report["summary"]["images"], 2);
    let skipped: Vec<&str> = report["skipped"].as_array().unwrap().iter().map(|p| p["stem"].as_str().unwrap()).collect();
    assert_eq!(skipped, ["extra", "synth_000002", "synth_000003"]);

    // Nothing to score is a failure, not an empty report.
    let nothing = dir.path().join("nothing");
    std::fs::create_dir_all(&nothing).unwrap();
    let empty_out = dir.path().join("empty.json");
    let failed = psvmark()
        .args(["report", "--labels", data.join("labels").to_str().unwrap(), "--pred", nothing.to_str().unwrap(), "--allow-missing", "--out", empty_out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!failed.status.success());
    assert!(String::from_utf8_lossy(&failed.stderr).contains("no image was scored"), "{}", String::from_utf8_lossy(&failed.stderr));
    assert!(!empty_out.exists());
}

#[test]
fn broken_label_json_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 2, 6, 128);
    std::fs::write(data.join("labels/synth_000001.json"), "{\"format\": \"psvmark.labels\", ").unwrap();
    let out = psvmark()
        .args(["report", "--labels", data.to_str().unwrap(), "--pred", data.join("masks").to_str().unwrap(), "--out", dir.path().join("r.json").to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("synth_000001.json: invalid JSON"), "{stderr}");
}

#[test]
fn report_can_restrict_itself_to_accepted_images() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 3, 8, 128);
    let classes = ClassTable::default();
    let path = data.join("labels/synth_000001.json");
    let mut label = LabelFile::load(&path, &classes).unwrap();
    label.review.status = psvmark::formats::label_file::ReviewStatus::Accepted;
    label.save(&path).unwrap();
    let out = dir.path().join("r.json");
    psvmark()
        .args(["report", "--labels", data.to_str().unwrap(), "--pred", data.join("masks").to_str().unwrap(), "--out", out.to_str().unwrap(), "--status", "accepted"])
        .assert()
        .success();
    let report = read_json(&out);
    assert_eq!(report["summary"]["images"], 1);
    assert_eq!(report["images"][0]["stem"], "synth_000001");
    // An image that is not scored needs no prediction.
    let predictions = dir.path().join("some_predictions");
    std::fs::create_dir(&predictions).unwrap();
    std::fs::copy(data.join("masks/synth_000001.png"), predictions.join("synth_000001.png")).unwrap();
    psvmark()
        .args(["report", "--labels", data.to_str().unwrap(), "--pred", predictions.to_str().unwrap(), "--out", out.to_str().unwrap(), "--status", "accepted"])
        .assert()
        .success();
    assert_eq!(read_json(&out)["skipped"].as_array().map_or(0, Vec::len), 0);
}

/// IoU of every connected region of `original` against the same pixels in `back`.
fn worst_region_iou(original: &image::GrayImage, back: &image::GrayImage) -> f64 {
    use imageproc::region_labelling::{Connectivity, connected_components};
    let components = connected_components(original, Connectivity::Four, image::Luma([0u8]));
    let count = components.pixels().map(|p| p[0]).max().unwrap_or(0) as usize;
    let (mut inter, mut union) = (vec![0u64; count + 1], vec![0u64; count + 1]);
    // Pixels of `back` that belong to the region's class and lie in its bounding area
    // are attributed through the original's component map; spurious pixels count
    // against the component they touch via the component of the original pixel.
    for ((o, b), c) in original.pixels().zip(back.pixels()).zip(components.pixels()) {
        let c = c[0] as usize;
        if c > 0 {
            union[c] += 1;
            inter[c] += (b[0] == o[0]) as u64;
        }
    }
    let spurious = original.pixels().zip(back.pixels()).filter(|(o, b)| o[0] != b[0] && o[0] == 0).count();
    assert!(spurious as f64 <= 0.005 * original.pixels().filter(|p| p[0] > 0).count() as f64, "{spurious} spurious pixels");
    (1..=count).map(|c| inter[c] as f64 / union[c] as f64).fold(1.0, f64::min)
}

#[test]
fn masks_to_polygons_and_back_keeps_iou_per_region() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 8, 11, 1000);
    let as_polygons = dir.path().join("from_masks");
    psvmark().args(["convert", "--from", "masks", "--to", "psvmark", "--in", data.to_str().unwrap(), "--out", as_polygons.to_str().unwrap()]).assert().success();
    let nan = psvmark().args(["convert", "--from", "masks", "--to", "psvmark", "--in", data.to_str().unwrap(), "--out", as_polygons.to_str().unwrap(), "--tolerance", "NaN"]).output().unwrap();
    assert!(!nan.status.success() && String::from_utf8_lossy(&nan.stderr).contains("--tolerance"));
    let back = dir.path().join("back");
    psvmark().args(["convert", "--from", "psvmark", "--to", "masks", "--in", as_polygons.to_str().unwrap(), "--out", back.to_str().unwrap()]).assert().success();
    let classes = ClassTable::default();
    let mut worst = 1.0f64;
    for (stem, path) in MaskFolder::open(&data.join("masks")).unwrap().files {
        let original = read_mask(&path).unwrap();
        let again = read_mask(&back.join(format!("{stem}.png"))).unwrap();
        worst = worst.min(worst_region_iou(&original, &again));
        let label = LabelFile::load(&as_polygons.join(format!("labels/{stem}.json")), &classes).unwrap();
        assert!(label.image_path(&as_polygons.join("labels/x.json")).is_file(), "images are copied beside the labels");
    }
    eprintln!("worst region IoU after mask -> polygons -> mask: {worst:.4}");
    assert!(worst >= 0.99, "worst region IoU {worst}");
}

#[test]
fn masks_by_the_labeling_rule_give_one_region_per_stroke_and_per_dashed_lane() {
    let dir = tempfile::tempdir().unwrap();
    let masks = dir.path().join("masks");
    std::fs::create_dir(&masks).unwrap();
    let mut mask = image::GrayImage::new(400, 400);
    let mut paint = |x: std::ops::Range<u32>, y: std::ops::Range<u32>, class: u8| {
        for (xx, yy) in x.flat_map(|xx| y.clone().map(move |yy| (xx, yy))) {
            mask.put_pixel(xx, yy, image::Luma([class]));
        }
    };
    // A row of two T marks' slots: the entrance line and two separators (parking_slot)…
    paint(20..380, 100..110, 1);
    paint(95..105, 110..300, 1);
    paint(295..305, 110..300, 1);
    // …and a white dashed lane of three dashes.
    for k in 0..3 {
        paint(360..370, 150 + 80 * k..200 + 80 * k, 3);
    }
    write_mask(&masks.join("scene.png"), &mask).unwrap();
    let classes = ClassTable::default();
    let regions = |extra: &[&str]| {
        let out = dir.path().join(format!("out{}", extra.len()));
        psvmark().args(["convert", "--from", "masks", "--to", "psvmark", "--in"]).arg(&masks).arg("--out").arg(&out).args(extra).assert().success();
        let labels = LabelFile::load(&out.join("labels/scene.json"), &classes).unwrap();
        let count = |class: &str| labels.regions.iter().filter(|r| r.class == class).count();
        (count("parking_slot"), count("white_dashed"))
    };
    assert_eq!(regions(&[]), (1, 3), "outlines: one per connected area");
    assert_eq!(regions(&["--labeling-rule"]), (3, 1), "the rule: one per stroke, one per lane");
    // Sure pixels (as `infer --sure` writes them) on the left separator and one dash: the
    // other strokes, which no sure pixel backs, are left out.
    let sure_dir = dir.path().join("sure");
    std::fs::create_dir(&sure_dir).unwrap();
    let mut sure = image::GrayImage::new(400, 400);
    for (x, y, class) in [(100, 200, 1), (365, 170, 3)] {
        for (dx, dy) in (0..5).flat_map(|dx| (0..40).map(move |dy| (dx, dy))) {
            sure.put_pixel(x - 2 + dx, y - 20 + dy, image::Luma([class]));
        }
    }
    write_mask(&sure_dir.join("scene.png"), &sure).unwrap();
    let sure_arg = sure_dir.to_str().unwrap();
    assert_eq!(regions(&["--labeling-rule", "--sure", sure_arg]), (1, 1), "only the strokes the sure pixels back");
    std::fs::remove_file(sure_dir.join("scene.png")).unwrap();
    let missing = psvmark().args(["convert", "--from", "masks", "--to", "psvmark", "--labeling-rule", "--sure", sure_arg, "--in"]).arg(&masks).arg("--out").arg(dir.path().join("y")).output().unwrap();
    assert!(!missing.status.success() && String::from_utf8_lossy(&missing.stderr).contains("scene.png: no sure mask"), "{}", String::from_utf8_lossy(&missing.stderr));
    let without_rule = psvmark().args(["convert", "--from", "masks", "--to", "psvmark", "--sure", sure_arg, "--in"]).arg(&masks).arg("--out").arg(dir.path().join("z")).output().unwrap();
    assert!(!without_rule.status.success() && String::from_utf8_lossy(&without_rule.stderr).contains("--labeling-rule"));
    let refused = psvmark().args(["convert", "--from", "labelme", "--to", "psvmark", "--labeling-rule", "--in"]).arg(&masks).arg("--out").arg(dir.path().join("x")).output().unwrap();
    assert!(!refused.status.success() && String::from_utf8_lossy(&refused.stderr).contains("--from masks"));
}

#[test]
fn labelme_and_coco_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 3, 12, 256);
    let labelme = dir.path().join("labelme");
    psvmark().args(["convert", "--from", "psvmark", "--to", "labelme", "--in", data.to_str().unwrap(), "--out", labelme.to_str().unwrap()]).assert().success();
    let lm = read_json(&labelme.join("synth_000000.json"));
    assert_eq!(lm["imagePath"], "synth_000000.jpg");
    assert!(labelme.join("synth_000000.jpg").is_file());
    assert_eq!(lm["shapes"][0]["shape_type"], "polygon");

    let again = dir.path().join("again");
    psvmark().args(["convert", "--from", "labelme", "--to", "psvmark", "--in", labelme.to_str().unwrap(), "--out", again.to_str().unwrap()]).assert().success();
    let classes = ClassTable::default();
    for stem in ["synth_000000", "synth_000002"] {
        let a = LabelFile::load(&data.join(format!("labels/{stem}.json")), &classes).unwrap();
        let b = LabelFile::load(&again.join(format!("labels/{stem}.json")), &classes).unwrap();
        assert_eq!(a.to_mask(&classes), b.to_mask(&classes));
    }

    let overlays = dir.path().join("overlays");
    psvmark().args(["convert", "--from", "psvmark", "--to", "overlay", "--in", data.to_str().unwrap(), "--out", overlays.to_str().unwrap()]).assert().success();
    let overlay = image::open(overlays.join("synth_000000.png")).unwrap().to_rgb8();
    let photo = image::open(data.join("images/synth_000000.jpg")).unwrap().to_rgb8();
    let mask = read_mask(&data.join("masks/synth_000000.png")).unwrap();
    let (marked, plain) = mask.enumerate_pixels().fold((0, 0), |(m, p), (x, y, v)| {
        let same = overlay.get_pixel(x, y) == photo.get_pixel(x, y);
        if v[0] == 0 { (m, p + same as u32) } else { (m + !same as u32, p) }
    });
    assert!(marked > 0 && plain as usize == mask.pixels().filter(|v| v[0] == 0).count(), "background keeps the image, markings are coloured");

    let coco = dir.path().join("coco");
    psvmark().args(["convert", "--from", "psvmark", "--to", "coco", "--in", data.to_str().unwrap(), "--out", coco.to_str().unwrap()]).assert().success();
    let c = read_json(&coco.join("annotations.json"));
    assert_eq!(c["images"].as_array().unwrap().len(), 3);
    assert_eq!(c["categories"].as_array().unwrap().len(), 5);
    assert!(c["annotations"].as_array().unwrap().iter().all(|a| a["iscrowd"] == 0 && a["area"].as_u64().unwrap() > 0));
}

#[test]
fn convert_refuses_labels_of_another_size_and_names_images_that_are_not_there() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 3, 12, 128);
    let label = data.join("labels/synth_000001.json");
    let original = std::fs::read_to_string(&label).unwrap();
    std::fs::write(&label, original.replacen("\"width\": 128", "\"width\": 300", 1)).unwrap();
    for to in ["masks", "overlay", "labelme"] {
        let output = psvmark().args(["convert", "--from", "psvmark", "--to", to, "--in", data.to_str().unwrap(), "--out", dir.path().join(to).to_str().unwrap()]).output().unwrap();
        assert_eq!(output.status.code(), Some(2), "{to}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains("synth_000001.json: label says 300x128 but the image"), "{to}: {stderr}");
    }
    std::fs::write(&label, &original).unwrap();

    // An image that is gone: the outputs keep the name the labels give, and a note says so.
    std::fs::remove_file(data.join("images/synth_000002.jpg")).unwrap();
    let out = dir.path().join("again");
    let output = psvmark().args(["convert", "--from", "psvmark", "--to", "psvmark", "--in", data.to_str().unwrap(), "--out", out.to_str().unwrap()]).output().unwrap();
    assert!(output.status.success(), "{output:?}");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("1 of 3 label files name an image that is not there") && stderr.contains("synth_000002.json"), "{stderr}");
    assert!(String::from_utf8_lossy(&output.stdout).contains("from psvmark to psvmark"), "{output:?}");
    assert_eq!(read_json(&out.join("labels/synth_000002.json"))["image"], "../images/synth_000002.jpg");

    // An image that is there but cannot be read is an error, not an overlay on black.
    std::fs::write(data.join("images/synth_000000.jpg"), b"not a jpeg").unwrap();
    let output = psvmark().args(["convert", "--from", "psvmark", "--to", "overlay", "--in", data.to_str().unwrap(), "--out", dir.path().join("ov").to_str().unwrap()]).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("synth_000000.jpg"), "{output:?}");
}

#[test]
fn outputs_never_replace_files_psvmark_did_not_write() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 2, 9, 64);
    // Someone's folder, holding a file of the name an output would have.
    let theirs = dir.path().join("theirs");
    std::fs::create_dir_all(&theirs).unwrap();
    std::fs::write(theirs.join("synth_000001.png"), "not ours").unwrap();
    let convert = || psvmark().args(["convert", "--from", "psvmark", "--to", "masks", "--in", data.to_str().unwrap(), "--out", theirs.to_str().unwrap()]).output().unwrap();
    let out = convert();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("synth_000001.png") && stderr.contains("psvmark did not write it"), "{stderr}");
    assert_eq!(std::fs::read_to_string(theirs.join("synth_000001.png")).unwrap(), "not ours");
    assert!(!theirs.join("synth_000000.png").exists(), "nothing is written when one output is refused");
    // Moved away, the same command writes, and writes again over its own files.
    std::fs::remove_file(theirs.join("synth_000001.png")).unwrap();
    assert!(convert().status.success());
    assert!(convert().status.success());
    // synth into a dataset it did not make leaves its images alone.
    let other = dir.path().join("other");
    std::fs::create_dir_all(other.join("images")).unwrap();
    std::fs::write(other.join("images/synth_000000.jpg"), "a photo").unwrap();
    let out = psvmark().args(["synth", "--out", other.to_str().unwrap(), "--count", "1", "--size", "64"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("did not write it"));
    assert_eq!(std::fs::read_to_string(other.join("images/synth_000000.jpg")).unwrap(), "a photo");
}

#[test]
fn convert_never_reads_an_image_outside_the_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 1, 3, 64);
    let label_path = data.join("labels/synth_000000.json");
    let mut label = read_json(&label_path);
    label["image"] = Value::String("../../../../../../../../etc/hostname".into());
    std::fs::write(&label_path, serde_json::to_string(&label).unwrap()).unwrap();
    let out = dir.path().join("labelme");
    let output = psvmark().args(["convert", "--from", "psvmark", "--to", "labelme", "--in"]).arg(&data).arg("--out").arg(&out).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("synth_000000.json") && stderr.contains("lies outside the dataset folder"), "{stderr}");
    assert!(!out.exists(), "nothing is written when a label is refused");

    // The user names a folder outside the dataset: its images are read, by any path.
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    std::fs::rename(data.join("images/synth_000000.jpg"), elsewhere.join("synth_000000.jpg")).unwrap();
    label["image"] = Value::String(elsewhere.join("synth_000000.jpg").display().to_string());
    std::fs::write(&label_path, serde_json::to_string(&label).unwrap()).unwrap();
    let convert = |allow: Option<&std::path::Path>| {
        let mut command = psvmark();
        command.args(["convert", "--from", "psvmark", "--to", "labelme", "--in"]).arg(&data).arg("--out").arg(&out);
        if let Some(folder) = allow {
            command.arg("--allow-images-in").arg(folder);
        }
        command.output().unwrap()
    };
    let refused = convert(None);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("is an absolute path"));
    let allowed = convert(Some(&elsewhere));
    assert!(allowed.status.success(), "{}", String::from_utf8_lossy(&allowed.stderr));
    assert_eq!(std::fs::read(out.join("synth_000000.jpg")).unwrap(), std::fs::read(elsewhere.join("synth_000000.jpg")).unwrap());
}

#[test]
fn convert_turns_ps2_files_and_layouts_into_the_detectors_json() {
    use psvmark::formats::ps2::Ps2Labels;
    let dir = tempfile::tempdir().unwrap();
    let data = synth(dir.path(), 4, 11, 400);

    // ps2.0 to ps2.0 (the generator's exact slots): the same marks and slots.
    let copied = dir.path().join("copied");
    let output = psvmark().args(["convert", "--from", "ps2", "--to", "ps2", "--in"]).arg(data.join("slots")).arg("--out").arg(&copied).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).contains("converted 4 images from ps2 to ps2"));
    for i in 0..4 {
        let (a, b) = (Ps2Labels::load(&data.join(format!("slots/synth_{i:06}.json"))).unwrap(), Ps2Labels::load(&copied.join(format!("synth_{i:06}.json"))).unwrap());
        assert_eq!(a.slots, b.slots);
        assert_eq!(a.marks.iter().map(|m| (m.position, m.shape)).collect::<Vec<_>>(), b.marks.iter().map(|m| (m.position, m.shape)).collect::<Vec<_>>());
    }

    // psvmark's layouts to ps2.0: every slot, also those found between separators without
    // marking points, so that the benchmark's rule finds the same layout's slots again.
    let layouts = dir.path().join("layouts");
    assert!(psvmark().args(["layout", "--masks"]).arg(data.join("masks")).arg("--out").arg(&layouts).output().unwrap().status.success());
    let exported = dir.path().join("exported");
    let output = psvmark().args(["convert", "--from", "layout", "--to", "ps2", "--in"]).arg(&layouts).arg("--out").arg(&exported).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let mut slots = 0;
    for i in 0..4 {
        let layout = read_json(&layouts.join(format!("synth_{i:06}.json")));
        let ps2 = Ps2Labels::load(&exported.join(format!("synth_{i:06}.json"))).unwrap();
        assert_eq!(ps2.slots.len(), layout["slots"].as_array().unwrap().len());
        assert!(ps2.marks.len() >= layout["marking_points"].as_array().unwrap().len());
        slots += ps2.slots.len();
    }
    assert!(slots > 0);
    let score = dir.path().join("score.json");
    let rescored = dir.path().join("rescored");
    assert!(psvmark().args(["layout", "--masks"]).arg(data.join("masks")).arg("--truth").arg(&exported).arg("--out").arg(&rescored).arg("--score-out").arg(&score).output().unwrap().status.success());
    let score = read_json(&score);
    assert_eq!(score["slots_labelled"].as_u64(), Some(slots as u64));
    assert_eq!(score["slots_matched_by_points"], score["slots_labelled"], "{score}");

    // Slots and regions do not mix; a folder of other files is named.
    let refused = psvmark().args(["convert", "--from", "ps2", "--to", "labelme", "--in"]).arg(data.join("slots")).arg("--out").arg(dir.path().join("x")).output().unwrap();
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("convert only to ps2"), "{refused:?}");
    let refused = psvmark().args(["convert", "--from", "layout", "--to", "ps2", "--in"]).arg(data.join("labels")).arg("--out").arg(dir.path().join("y")).output().unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("synth_000000.json") && stderr.contains("is not a psvmark layout file"), "{stderr}");
}
