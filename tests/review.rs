//! The reviewer's features driven through the real app (egui_kittest): running
//! the default model, overlay and error view, the per-image table, accepting
//! labels, pre-labeling, slots and lanes, compare view and report export, checked on disk.

mod app_support;

use app_support::*;
use egui::{Key, Modifiers};
use egui_kittest::kittest::Queryable;
use psvmark::ClassTable;
use psvmark::formats::label_file::ReviewStatus;
use psvmark::formats::mask_png::read_mask;
use psvmark::layout::{LayoutFile, LayoutOptions, extract_layout};
use psvmark::model::cache::PredictionCache;
use psvmark::model::pixel_mask::pixel_mask;
use psvmark::model::infer::{FlipAveraging, RunSettings, ScaleAveraging};
use psvmark::assets::default_model_path;
use psvmark::review::is_machine_made;

fn click_label(h: &mut egui_kittest::Harness<'_, psvmark::app::PsvApp>, label: &str) {
    h.get_by_label(label).click();
    // A few frames, not `run`: while a model job runs the app keeps repainting.
    h.run_steps(3);
}

/// Puts the ground-truth mask of `stem` into the default model's cache, as if the
/// model had predicted it perfectly (the tests must not depend on its accuracy).
fn fake_prediction(root: &std::path::Path, stem: &str) {
    fake_prediction_sure_of(root, stem, None);
}

/// [`fake_prediction`] with sure pixels: the mask's pixels of the classes `sure_of`.
fn fake_prediction_sure_of(root: &std::path::Path, stem: &str, sure_of: Option<&[u8]>) {
    let model = default_model_path();
    let mut cache = PredictionCache::open(root, "default", &model, RunSettings::psv(FlipAveraging::Mirror)).unwrap();
    let mask = read_mask(&root.join(format!("masks/{stem}.png"))).unwrap();
    let sure = sure_of.map(|classes| image::GrayImage::from_fn(mask.width(), mask.height(), |x, y| {
        let class = mask.get_pixel(x, y)[0];
        image::Luma([if classes.contains(&class) { class } else { 0 }])
    }));
    cache.store(stem, &mask, sure.as_ref(), None).unwrap();
}

fn default_cache(root: &std::path::Path, flips: FlipAveraging) -> PredictionCache {
    PredictionCache::open(root, "default", &default_model_path(), RunSettings::psv(flips)).unwrap()
}

#[test]
fn run_the_default_model_overlay_error_view_table_review_and_export() {
    let dir = sample_dataset();
    let root = dir.path();
    let mut h = review_harness(root);
    click_label(&mut h, "Models");
    assert_eq!(h.state().reviewer.models.selected().unwrap().name, "default");

    // Run the default model on the first image, in the background.
    click_label(&mut h, "Run on this image");
    assert!(h.state().reviewer.job.is_some());
    wait_for_job(&mut h);
    let cached = root.join("predictions/default/synth_000000.png");
    let mask = read_mask(&cached).unwrap();
    assert_eq!(mask.dimensions(), (1000, 1000));
    assert!(default_cache(root, FlipAveraging::Mirror).is_fresh("synth_000000"));
    let modified = std::fs::metadata(&cached).unwrap().modified().unwrap();
    // Running again reuses the cached prediction.
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    assert_eq!(std::fs::metadata(&cached).unwrap().modified().unwrap(), modified);
    assert!(h.state().message.as_deref().unwrap().contains("0 predicted, 1 reused"), "{:?}", h.state().message);

    // Overlay, then the error view against the labels.
    click_label(&mut h, "Overlay");
    assert!(h.state().reviewer.style.show_overlay);
    assert!(h.state().reviewer.has_layer("prediction-overlay"));
    click_label(&mut h, "Error view");
    assert!(h.state().reviewer.has_layer("error-view"));

    // Two more images "predicted" perfectly, then the per-image table, worst first.
    for stem in ["synth_000003", "synth_000005"] {
        fake_prediction(root, stem);
    }
    click_label(&mut h, "Per-image table");
    click_label(&mut h, "Refresh numbers");
    wait_for_job(&mut h);
    let report = &h.state().reviewer.reports["default"];
    assert_eq!(report.images.len(), 3);
    let order = |h: &egui_kittest::Harness<'_, psvmark::app::PsvApp>| {
        let state = h.state();
        state.reviewer.sort.apply(&state.reviewer.reports["default"].images, &Default::default()).iter().map(|r| r.stem.clone()).collect::<Vec<_>>()
    };
    assert_eq!(order(&h)[0], "synth_000000", "the real prediction is the worst");
    click_label(&mut h, "mIoU ^");
    assert!(!h.state().reviewer.sort.ascending);
    assert_eq!(order(&h)[2], "synth_000000");
    // Clicking a row opens its image.
    click_label(&mut h, "synth_000005");
    assert_eq!(h.state().session.as_ref().unwrap().entry().stem, "synth_000005");

    // Accept the image's labels with a comment.
    click_label(&mut h, "Review");
    h.state_mut().set_reviewer_name("ana");
    h.state_mut().reviewer.comment = "lanes look right".into();
    click_label(&mut h, "Accept labels");
    settle(&mut h);
    let labels = saved(root, "synth_000005");
    assert_eq!(labels.review.status, ReviewStatus::Accepted);
    assert_eq!(labels.review.reviewer.as_deref(), Some("ana"));
    assert_eq!(labels.review.comment.as_deref(), Some("lanes look right"));
    assert!(labels.review.time.as_deref().unwrap().ends_with('Z'));
    let entry = &h.state().session.as_ref().unwrap().entries[5];
    assert_eq!(entry.status, psvmark::app::session::Status::Accepted);
    assert!(entry.status_text().contains("by ana"));

    // Export the report restricted to accepted images, and compare with `psvmark report`.
    let out = tempfile::tempdir().unwrap();
    h.state_mut().reviewer.export_dir = Some(out.path().join("app"));
    h.state_mut().set_score_filter(None, Some(ReviewStatus::Accepted));
    wait_for_job(&mut h);
    assert_eq!(h.state().reviewer.reports["default"].images.len(), 1, "only the accepted image is scored");
    click_label(&mut h, "Dataset");
    click_label(&mut h, "Export report");
    let cli = out.path().join("cli");
    std::fs::create_dir(&cli).unwrap();
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_psvmark"))
        .args(["report", "--labels"])
        .arg(root)
        .arg("--pred")
        .arg(root.join("predictions/default"))
        .args(["--allow-missing", "--status", "accepted", "--out"])
        .arg(cli.join("report.json"))
        .arg("--csv")
        .arg(cli.join("report.csv"))
        .arg("--md")
        .arg(cli.join("report.md"))
        .arg("--html")
        .arg(cli.join("report.html"))
        .status()
        .unwrap();
    assert!(status.success());
    for name in psvmark::app::review_actions::REPORT_FILES {
        let app = std::fs::read(out.path().join("app").join(name)).unwrap();
        assert!(!app.is_empty());
        assert!(app == std::fs::read(cli.join(name)).unwrap(), "{name} differs from psvmark report's");
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.path().join("app/report.json")).unwrap()).unwrap();
    assert_eq!(json["summary"]["images"], 1);
}

/// The labels of synth_000001 (it has dashed lanes), removed from disk so it can be pre-labeled.
fn unlabel_synth_000001(root: &std::path::Path) -> psvmark::formats::label_file::LabelFile {
    let reference = saved(root, "synth_000001");
    std::fs::remove_file(label_path(root, "synth_000001")).unwrap();
    reference
}

/// Opens synth_000001 (image 1) and pre-labels it from the Review tab; the labels it saved.
fn prelabel_synth_000001(h: &mut egui_kittest::Harness<'_, psvmark::app::PsvApp>, root: &std::path::Path) -> psvmark::formats::label_file::LabelFile {
    h.state_mut().go_to_image(1);
    h.run();
    click_label(h, "Review");
    click_label(h, "Pre-label with default");
    settle(h);
    saved(root, "synth_000001")
}

fn dashed_regions(labels: &psvmark::formats::label_file::LabelFile) -> usize {
    labels.regions.iter().filter(|r| r.class.contains("dashed")).count()
}

#[test]
fn prelabel_an_image_then_accept_one_region_and_all_with_undo() {
    let dir = sample_dataset();
    let root = dir.path();
    let reference = unlabel_synth_000001(root);
    fake_prediction(root, "synth_000001");
    let mut h = review_harness(root);
    let labels = prelabel_synth_000001(&mut h, root);
    assert!(!labels.regions.is_empty());
    assert!(labels.regions.iter().all(|r| r.source.as_deref() == Some("model:default")));
    assert_eq!(dashed_regions(&labels), dashed_regions(&reference), "each dashed lane is one region, not one per dash");
    let mask = labels.to_mask(&ClassTable::default());
    let truth = read_mask(&root.join("masks/synth_000001.png")).unwrap();
    let marked = truth.pixels().filter(|p| p[0] != 0).count();
    let agree = truth.pixels().zip(mask.pixels()).filter(|(t, m)| t[0] != 0 && t[0] == m[0]).count();
    assert!(agree as f64 > 0.95 * marked as f64, "the regions cover the prediction: {agree} of {marked}");

    // Accept one region from the region list, undo it, then accept all at once.
    click_label(&mut h, "Regions");
    h.get_all_by_label("accept").next().unwrap().click();
    h.run();
    settle(&mut h);
    let machine = |h: &egui_kittest::Harness<'_, psvmark::app::PsvApp>| {
        h.state().session.as_ref().unwrap().labels().unwrap().regions.iter().filter(|r| is_machine_made(r)).count()
    };
    assert_eq!(machine(&h), labels.regions.len() - 1);
    assert_eq!(saved(root, "synth_000001").regions.iter().filter(|r| is_machine_made(r)).count(), labels.regions.len() - 1);
    key_with(&mut h, Modifiers::COMMAND, Key::Z);
    assert_eq!(machine(&h), labels.regions.len());
    click_label(&mut h, "Review");
    click_label(&mut h, "Accept all machine regions");
    settle(&mut h);
    assert_eq!(machine(&h), 0);
    assert!(saved(root, "synth_000001").regions.iter().all(|r| !is_machine_made(r)));
    key_with(&mut h, Modifiers::COMMAND, Key::Z);
    assert_eq!(machine(&h), labels.regions.len(), "accepting all is one undo step");
}

#[test]
fn prelabels_leave_out_the_regions_the_model_is_not_sure_of() {
    let dir = sample_dataset();
    let root = dir.path();
    let reference = unlabel_synth_000001(root);
    // Sure only of the dashed lanes (white 3, yellow 5).
    fake_prediction_sure_of(root, "synth_000001", Some(&[3, 5]));
    let settings = root.join("settings.json");
    let mut h = review_harness_with_settings(root, Some(settings.clone()));
    let labels = prelabel_synth_000001(&mut h, root);
    assert!(dashed_regions(&reference) > 0 && reference.regions.len() > dashed_regions(&reference), "the sample has dashed lanes and more");
    assert_eq!(labels.regions.len(), dashed_regions(&reference), "only the lanes it is sure of: {:?}", labels.regions.iter().map(|r| &r.class).collect::<Vec<_>>());
    let message = h.state().message.clone().unwrap_or_default();
    assert!(message.contains("left out: the model was not sure of them"), "the labeler is told: {message}");

    // Asked for, the unsure regions are offered too: every region of the prediction.
    key_with(&mut h, Modifiers::COMMAND, Key::Z);
    assert!(h.state().session.as_ref().unwrap().labels().unwrap().regions.is_empty(), "the pre-label is one undo step");
    click_label(&mut h, "Offer regions the model is not sure of");
    assert!(psvmark::app::settings::Settings::load(&settings).prelabel_unsure_regions, "remembered");
    click_label(&mut h, "Pre-label with default");
    settle(&mut h);
    let all = saved(root, "synth_000001");
    assert!(all.regions.len() > labels.regions.len(), "{} regions with the unsure ones, {} without", all.regions.len(), labels.regions.len());
    assert_eq!(dashed_regions(&all), dashed_regions(&reference));
}

#[test]
fn slots_and_lanes_of_a_prediction_are_found_and_drawn_on_request() {
    let dir = sample_dataset();
    let root = dir.path();
    fake_prediction(root, "synth_000000");
    let mut h = review_harness(root);
    click_label(&mut h, "Models");
    assert!(!h.state().reviewer.has_layout("default", "synth_000000"));
    click_label(&mut h, "Slots & lanes");
    assert!(h.state().reviewer.style.show_layout);
    assert!(h.state().reviewer.has_layout("default", "synth_000000"), "found when first drawn");
    // What the app shows is the library's layout of that prediction.
    let truth = read_mask(&root.join("masks/synth_000000.png")).unwrap();
    let expected = extract_layout(&truth, &ClassTable::default(), 1.0, &LayoutOptions::default());
    assert!(!expected.slots.is_empty() && !expected.lanes.is_empty(), "{expected:?}");
    assert_eq!(*h.state_mut().prediction_layout("default").unwrap(), expected);

    click_label(&mut h, "Save slots & lanes");
    let saved: LayoutFile = serde_json::from_str(&std::fs::read_to_string(root.join("layouts/default/synth_000000.json")).unwrap()).unwrap();
    assert_eq!(saved.slots.len(), expected.slots.len());
    assert_eq!(saved.lanes.len(), expected.lanes.len());
    assert!(saved.image.ends_with("synth_000000.jpg"), "{}", saved.image);
}

#[test]
fn compare_labels_with_a_model_side_by_side_and_with_a_swipe() {
    let dir = sample_dataset();
    let root = dir.path();
    fake_prediction(root, "synth_000000");
    let mut h = review_harness(root);
    click_label(&mut h, "Models");
    h.state_mut().reviewer.compare.right = psvmark::app::reviewer::Source::Model("default".into());
    click_label(&mut h, "Side by side");
    assert!(h.state().reviewer.has_layer("compare-left"));
    assert!(h.state().reviewer.has_layer("compare-right"));
    let zoom = h.state().view.zoom;
    // Zooming over the right pane zooms both panes (one view).
    let right_pane = h.state().view.canvas.center() + egui::vec2(h.state().view.canvas.width(), 0.0);
    h.hover_at(right_pane);
    h.event(egui::Event::Zoom(1.5));
    h.run();
    assert!(h.state().view.zoom > zoom);
    click_label(&mut h, "Swipe");
    assert_eq!(h.state().reviewer.compare.mode, psvmark::app::reviewer::CompareMode::Swipe);
    assert!(h.state().reviewer.has_layer("compare-right"));
}

/// "Run on all images" with an image that cannot be read: the others are predicted, the
/// broken one is named in the summary and left without a prediction.
#[test]
fn run_on_all_images_skips_an_unreadable_image_and_names_it() {
    let dir = sample_dataset();
    let root = dir.path();
    std::fs::write(root.join("images/synth_000009.jpg"), b"\xFF\xD8 not a JPEG").unwrap();
    let mut h = review_harness(root);
    click_label(&mut h, "Models");
    click_label(&mut h, "Run on all images");
    wait_for_job(&mut h);
    let message = h.state().message.clone().unwrap_or_default();
    assert!(message.contains("9 predicted, 0 reused, 1 unreadable and skipped") && message.contains("synth_000009.jpg"), "{message}");
    let cache = default_cache(root, FlipAveraging::Mirror);
    assert!(cache.is_fresh("synth_000008") && !cache.is_fresh("synth_000009"));
}

#[test]
fn switching_the_test_time_flips_hides_predictions_made_the_other_way_and_is_remembered() {
    let dir = sample_dataset();
    let root = dir.path();
    let settings = root.join("settings.json");
    let mut h = review_harness_with_settings(root, Some(settings.clone()));
    click_label(&mut h, "Models");
    assert_eq!(h.state().reviewer.flips, FlipAveraging::Mirror, "the default, as `psvmark infer`");
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    assert!(h.state_mut().prediction("default").is_some());

    // Choose a single pass: the mirrored prediction is no longer shown, nor fresh.
    click_label(&mut h, "test-time flips");
    click_label(&mut h, "single pass");
    wait_for_job(&mut h);
    assert_eq!(h.state().reviewer.flips, FlipAveraging::Off);
    assert!(h.state_mut().prediction("default").is_none());
    assert_eq!(psvmark::app::settings::Settings::load(&settings).flip_averaging, FlipAveraging::Off);

    // Running again predicts the image anew, single pass, and stamps it so.
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    assert!(h.state().message.as_deref().unwrap().contains("1 predicted, 0 reused"), "{:?}", h.state().message);
    assert!(default_cache(root, FlipAveraging::Off).is_fresh("synth_000000"));
    assert!(!default_cache(root, FlipAveraging::Mirror).is_fresh("synth_000000"));
    assert!(h.state_mut().prediction("default").is_some());

    // A new app on the same settings starts with a single pass.
    let folder = root.to_path_buf();
    let reopened = psvmark::app::PsvApp::new(Some(&folder), Some(settings));
    assert_eq!(reopened.reviewer.flips, FlipAveraging::Off);
}

/// A test-time view of the Models tab (row alignment): a checkbox, off by
/// default as in `psvmark infer`; switched on it hides the predictions made without it,
/// caches those made with it under their own stamp (`turned_on`) and is remembered.
fn a_test_time_view_is_a_checkbox_whose_predictions_are_kept_apart_and_remembered(label: &str, is_on: fn(&psvmark::app::reviewer::Reviewer) -> bool, saved: fn(&psvmark::app::settings::Settings) -> bool, turned_on: fn(RunSettings) -> RunSettings) {
    let dir = sample_dataset();
    let root = dir.path();
    let settings = root.join("settings.json");
    let mut h = review_harness_with_settings(root, Some(settings.clone()));
    click_label(&mut h, "Models");
    assert!(!is_on(&h.state().reviewer), "{label}: off by default, as `psvmark infer`");
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    assert!(h.state_mut().prediction("default").is_some());

    click_label(&mut h, label);
    wait_for_job(&mut h);
    assert!(is_on(&h.state().reviewer));
    assert!(h.state_mut().prediction("default").is_none(), "{label}: made the other way, not shown");
    assert!(saved(&psvmark::app::settings::Settings::load(&settings)));
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    let run = turned_on(RunSettings::psv(FlipAveraging::Mirror));
    assert!(PredictionCache::open(root, "default", &default_model_path(), run).unwrap().is_fresh("synth_000000"));
    assert!(h.state_mut().prediction("default").is_some());
    let folder = root.to_path_buf();
    assert!(is_on(&psvmark::app::PsvApp::new(Some(&folder), Some(settings)).reviewer));
}

#[test]
fn the_test_time_scales_are_a_menu_whose_predictions_are_kept_apart_and_remembered() {
    let dir = sample_dataset();
    let root = dir.path();
    let settings = root.join("settings.json");
    let mut h = review_harness_with_settings(root, Some(settings.clone()));
    click_label(&mut h, "Models");
    assert_eq!(h.state().reviewer.scales, ScaleAveraging::Coarser, "the default, as `psvmark infer`");
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    assert!(h.state_mut().prediction("default").is_some());
    // Slots and lanes are found on the input scale's classes, which the cache keeps beside
    // the coarser view's mask.
    assert!(root.join("predictions/default/layout/synth_000000.png").is_file());
    let layout_mask = default_cache(root, FlipAveraging::Mirror).load_layout_mask("synth_000000").unwrap().unwrap();
    let found = h.state_mut().prediction_layout("default").unwrap();
    assert_eq!(*found, extract_layout(&layout_mask, &ClassTable::default(), 1.0, &LayoutOptions::default()));

    click_label(&mut h, "test-time scales");
    click_label(&mut h, "input scale only");
    wait_for_job(&mut h);
    assert_eq!(h.state().reviewer.scales, ScaleAveraging::Input);
    assert!(h.state_mut().prediction("default").is_none(), "made the other way, not shown");
    assert_eq!(psvmark::app::settings::Settings::load(&settings).scales, ScaleAveraging::Input);
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    let input_scale = RunSettings { scales: ScaleAveraging::Input, ..RunSettings::psv(FlipAveraging::Mirror) };
    let cache = PredictionCache::open(root, "default", &default_model_path(), input_scale).unwrap();
    assert!(cache.is_fresh("synth_000000"));
    // The input scale alone: the layout mask is the argmax, kept beside the mask only where
    // the pixel mask's rules (one class per marking, no short lane pieces, wide slot lines) changed it.
    let mask = h.state_mut().prediction("default").unwrap();
    let layout_mask = cache.load_layout_mask("synth_000000").transpose().unwrap();
    let layout_mask = layout_mask.unwrap_or_else(|| (*mask).clone());
    assert_eq!(pixel_mask(&layout_mask, 1.0), *mask);
    let found = h.state_mut().prediction_layout("default").unwrap();
    assert_eq!(*found, extract_layout(&layout_mask, &ClassTable::default(), 1.0, &LayoutOptions::default()));
    let folder = root.to_path_buf();
    assert_eq!(psvmark::app::PsvApp::new(Some(&folder), Some(settings)).reviewer.scales, ScaleAveraging::Input);
}

#[test]
fn row_alignment_is_a_checkbox_whose_predictions_are_kept_apart_and_remembered() {
    a_test_time_view_is_a_checkbox_whose_predictions_are_kept_apart_and_remembered("align rows", |r| r.align_rows, |s| s.align_rows, |run| RunSettings { row_alignment: true, ..run });
}

#[test]
fn the_ground_scale_is_shown_set_in_dataset_json_and_runs_the_model_at_it() {
    let dir = sample_dataset();
    let root = dir.path();
    let mut h = review_harness(root);
    click_label(&mut h, "Models");
    // 1000 x 1000 PSV images without dataset.json: estimated at 1 cm per pixel.
    h.get_by_label("1.000 cm/px, estimated: 10 m across the image");
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    assert!(h.state_mut().prediction("default").is_some());

    // State 2 cm per pixel: saved in dataset.json; the prediction made at 1 cm is stale.
    h.state_mut().reviewer.scale_draft = Some(2.0);
    h.run_steps(2);
    click_label(&mut h, "Set");
    wait_for_job(&mut h);
    let saved = psvmark::dataset_file::DatasetFile::load(root).unwrap();
    assert_eq!(saved.cm_per_px, Some(2.0));
    h.get_by_label("2.000 cm/px, from dataset.json");
    assert!(h.state_mut().prediction("default").is_none());
    click_label(&mut h, "Run on this image");
    wait_for_job(&mut h);
    assert!(h.state().message.as_deref().unwrap().contains("1 predicted, 0 reused"), "{:?}", h.state().message);
    let at = |cm_per_px| PredictionCache::open(root, "default", &default_model_path(), RunSettings { cm_per_px, ..RunSettings::psv(FlipAveraging::Mirror) }).unwrap();
    assert!(at(2.0).is_fresh("synth_000000") && !at(1.0).is_fresh("synth_000000"));
    assert!(h.state_mut().prediction("default").is_some());

    // Back to the estimate: dataset.json keeps no scale, the prediction at 2 cm is stale.
    click_label(&mut h, "Estimate");
    wait_for_job(&mut h);
    assert_eq!(psvmark::dataset_file::DatasetFile::load(root).unwrap().cm_per_px, None);
    h.get_by_label("1.000 cm/px, estimated: 10 m across the image");
    assert_eq!(h.state().run_settings().cm_per_px, 1.0);
}

/// Marks the labels of `stems` accepted on disk, as a reviewer would have.
fn accept_on_disk(root: &std::path::Path, stems: &[&str]) {
    for stem in stems {
        let path = root.join(format!("labels/{stem}.json"));
        let mut labels = psvmark::formats::label_file::LabelFile::load(&path, &ClassTable::default()).unwrap();
        labels.review.status = ReviewStatus::Accepted;
        labels.save(&path).unwrap();
    }
}

#[test]
fn fine_tune_on_the_finished_labels_see_progress_and_pre_label_with_the_new_model() {
    let dir = sample_dataset();
    let root = dir.path();
    accept_on_disk(root, &["synth_000000", "synth_000001", "synth_000002"]);
    // The next image to label has none yet.
    std::fs::remove_file(root.join("labels/synth_000003.json")).unwrap();
    // Small settings, as the user would set them in the panel; they are read from the settings file.
    let settings = tempfile::tempdir().unwrap();
    let settings_path = settings.path().join("settings.json");
    std::fs::write(&settings_path, r#"{"finetune": {"epochs": 1, "batch_size": 2, "crop": 128, "calibrate": true}}"#).unwrap();
    let mut h = review_harness_with_settings(root, Some(settings_path.clone()));
    click_label(&mut h, "Models");
    click_label(&mut h, "Fine-tune on this dataset");
    h.get_by_label_contains("3 images done or accepted");
    // The settings the fine-tune runs with are shown, the blend with the start model among them.
    h.get_by_label("start model's share");
    // Adapting the batch norms to the folder's images first is one tick, remembered.
    click_label(&mut h, "adapt the batch norms to this folder's images first");
    assert!(psvmark::app::settings::Settings::load(&settings_path).finetune.adapt);
    click_label(&mut h, "Fine-tune default on this dataset");
    assert!(h.state().reviewer.finetune.as_ref().unwrap().is_running());
    // Its progress shows while it trains; Cancel is there.
    let start = std::time::Instant::now();
    let mut saw_progress = false;
    while h.state().reviewer.finetune.as_ref().unwrap().is_running() {
        assert!(start.elapsed().as_secs() < 600, "the fine-tune did not finish");
        saw_progress |= ["epoch 1 / 1", "calibrating", "adapting the batch norms"].iter().any(|text| h.query_by_label_contains(text).is_some());
        std::thread::sleep(std::time::Duration::from_millis(50));
        h.step();
    }
    h.run_steps(3);
    assert!(saw_progress, "the progress bar showed the epoch or the calibration");
    let message = h.state().message.clone().unwrap_or_default();
    let dataset = root.canonicalize().unwrap().file_name().unwrap().to_string_lossy().to_string();
    let name = format!("{dataset}-1");
    assert!(message.starts_with(&format!("fine-tuned {name} on 2 images")), "{message}");
    assert!(message.contains("; batch norms adapted to the images: val mIoU"), "{message}");
    // The new model is in the list, selected, with what it saw; the settings remember it.
    let entry = h.state().reviewer.models.selected().unwrap().clone();
    assert_eq!(entry.name, name);
    assert!(entry.details().iter().any(|(key, value)| key == "finetune" && value.contains("labels_seen 2")), "{:?}", entry.details());
    assert!(root.join(format!("models/{name}.safetensors")).is_file());
    assert!(psvmark::app::settings::Settings::load(&settings_path).models.iter().any(|m| m.ends_with(format!("{name}.safetensors"))));
    // Pre-label the next image with it.
    h.state_mut().go_to_image(3);
    h.run_steps(2);
    click_label(&mut h, "Review");
    click_label(&mut h, &format!("Pre-label with {name}"));
    wait_for_job(&mut h);
    assert!(h.state_mut().prediction(&name).is_some());
    let labels = h.state().session.as_ref().unwrap().labels().unwrap().clone();
    assert!(!labels.regions.is_empty() && labels.regions.iter().all(|r| r.source.as_deref() == Some(format!("model:{name}").as_str())), "{:?}", labels.regions.first());
}

#[test]
fn sort_by_uncertainty_and_ctrl_enter_follows_it_after_running_the_model() {
    let dir = sample_dataset();
    let root = dir.path();
    let mut h = review_harness(root);
    click_label(&mut h, "Models");
    click_label(&mut h, "Run on all images");
    wait_for_job(&mut h);
    // Every fresh prediction has its score, shown in the list.
    let scores = default_cache(root, FlipAveraging::Mirror).uncertainties();
    assert_eq!(scores.len(), 10);
    let (most, score) = scores.iter().max_by(|a, b| a.1.total_cmp(b.1)).map(|(s, v)| (s.clone(), *v)).unwrap();
    h.get_by_label_contains(&format!("{most}  ("));
    // Another image may share the score to two decimals.
    assert!(h.query_all_by_label_contains(&format!("u {score:.2}")).next().is_some());
    h.get_by_label("order").click();
    h.run_steps(2);
    h.get_by_label("most uncertain first").click();
    h.run_steps(2);
    let order: Vec<String> = {
        let state = h.state_mut();
        let order = state.image_order();
        let session = state.session.as_ref().unwrap();
        order.iter().map(|&i| session.entries[i].stem.clone()).collect()
    };
    assert_eq!(order[0], most);
    assert!(order.windows(2).all(|pair| scores[&pair[0]] >= scores[&pair[1]]), "{order:?}");
    // Ctrl+Enter marks the image done and goes to the next most uncertain one.
    h.state_mut().open_stem(&order[0]);
    h.run_steps(2);
    key_with(&mut h, Modifiers::COMMAND, Key::Enter);
    assert_eq!(h.state().session.as_ref().unwrap().entry().stem, order[1]);
    assert!(saved(root, &order[0]).done);
    // The per-image table has the column and sorts by it, most uncertain first.
    click_label(&mut h, "Per-image table");
    click_label(&mut h, "uncertainty");
    assert_eq!(h.state().reviewer.sort, psvmark::app::reviewer::Sort { column: psvmark::app::reviewer::Column::Uncertainty, ascending: false });
}

#[test]
fn a_second_labelers_folder_gives_per_image_agreement_and_their_disagreement_in_the_error_view() {
    let dir = sample_dataset();
    let root = dir.path();
    // The second labeler left out one region of synth_000004 and never labelled synth_000009.
    let second = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(root.join("labels")).unwrap() {
        let path = entry.unwrap().path();
        let stem = path.file_stem().unwrap().to_string_lossy().to_string();
        if stem == "synth_000009" {
            continue;
        }
        let mut labels = psvmark::formats::label_file::LabelFile::load(&path, &ClassTable::default()).unwrap();
        if stem == "synth_000004" {
            labels.regions.remove(0);
        }
        labels.save(&second.path().join(path.file_name().unwrap())).unwrap();
    }
    let mut h = review_harness(root);
    h.state_mut().open_second_labels(second.path());
    h.run_steps(2);
    click_label(&mut h, "Models");
    h.get_by_label_contains("agreement with the second labeler");
    click_label(&mut h, "Error view: where they disagree");
    assert!(h.state().reviewer.style.error_view);
    click_label(&mut h, "Agreement table");
    let summary = h.state().reviewer.compare.agreement.clone().unwrap().map(|r| (r.summary.images, r.skipped.len()));
    assert_eq!(summary, Ok((9, 1)));
    h.get_by_label_contains("9 images labelled by both");
    h.get_by_label_contains("1 labelled by only one");
    let report = h.state().reviewer.compare.agreement.clone().unwrap().unwrap();
    assert_eq!(report.images[0].stem, "synth_000004", "most disagreement first");
    assert!(report.images[0].miou.unwrap() < 1.0 && report.images[1..].iter().all(|row| row.miou == Some(1.0)));
    // Opening it from the table shows where they disagree.
    click_label(&mut h, "synth_000004");
    assert_eq!(h.state().session.as_ref().unwrap().entry().stem, "synth_000004");
    h.run_steps(2);
    assert!(h.state().reviewer.has_layer("error-view"));
}
