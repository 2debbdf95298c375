//! Frame time of the app at the load the issue names: a 1000 x 1000 image with
//! 500 regions (concave ones included), fill on, one region selected, the cursor
//! moving over the canvas. A measurement, not a timed assertion:
//!
//! `cargo test --release --test app_frame_time -- --ignored --nocapture`
//!
//! It reports the CPU time of the egui pass (the app's own code and layout) and of
//! tessellation (turning shapes into triangles), which is the CPU cost of a frame
//! before the GPU draws it.

mod app_support;

use app_support::*;
use psvmark::app::reviewer::NumbersTab;
use psvmark::formats::label_file::LabelFile;
use psvmark::report::{ImageRow, Report, Summary};
use std::time::Instant;

const FRAMES: usize = 300;

fn dataset_with_500_regions() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["images", "labels"] {
        std::fs::create_dir(dir.path().join(sub)).unwrap();
    }
    let image = image::RgbImage::from_fn(1000, 1000, |x, y| image::Rgb([(x % 251) as u8, (y % 241) as u8, 90]));
    image.save(dir.path().join("images/busy.png")).unwrap();
    let mut labels = LabelFile::new("../images/busy.png", 1000, 1000);
    let classes = ["parking_slot", "white_solid", "white_dashed", "yellow_solid", "yellow_dashed"];
    for i in 0..500 {
        let (x, y) = ((i % 25) as f64 * 40.0, (i / 25) as f64 * 50.0);
        let points = if i % 2 == 0 {
            // An L-shaped slot corner: concave, 6 vertices.
            vec![[x, y], [x + 8.0, y], [x + 8.0, y + 30.0], [x + 35.0, y + 30.0], [x + 35.0, y + 38.0], [x, y + 38.0]]
        } else {
            // A slanted lane piece: 10 vertices.
            (0..5).map(|k| [x + 2.0 * k as f64, y + 10.0 * k as f64]).chain((0..5).rev().map(|k| [x + 12.0 + 2.0 * k as f64, y + 10.0 * k as f64])).collect()
        };
        labels.push_region(classes[i % 5], points);
    }
    labels.save(&dir.path().join("labels/busy.json")).unwrap();
    dir
}

fn report(name: &str, mut times_ms: Vec<f64>) {
    times_ms.sort_by(f64::total_cmp);
    let mean = times_ms.iter().sum::<f64>() / times_ms.len() as f64;
    let p95 = times_ms[times_ms.len() * 95 / 100];
    println!("{name:>28}: mean {mean:6.2} ms, median {:6.2} ms, p95 {p95:6.2} ms", times_ms[times_ms.len() / 2]);
}

#[test]
#[ignore = "a measurement; run with --ignored --nocapture"]
fn frame_time_with_500_regions() {
    let dir = dataset_with_500_regions();
    let mut h = harness(dir.path());
    assert_eq!(h.state().session.as_ref().unwrap().labels().unwrap().regions.len(), 500);
    h.state_mut().editor.select(Some(250));
    let (mut pass, mut tessellate, mut total) = (Vec::new(), Vec::new(), Vec::new());
    for frame in 0..FRAMES {
        let t = frame as f64 / FRAMES as f64;
        h.hover_at(screen(&h, [100.0 + 800.0 * t, 500.0 + 300.0 * (t * 20.0).sin()]));
        let start = Instant::now();
        h.step();
        let after_pass = Instant::now();
        let output = h.output().clone();
        let primitives = h.ctx.tessellate(output.shapes, output.pixels_per_point);
        let end = Instant::now();
        if frame == 0 {
            let vertices: usize = primitives
                .iter()
                .map(|p| match &p.primitive {
                    egui::epaint::Primitive::Mesh(mesh) => mesh.vertices.len(),
                    egui::epaint::Primitive::Callback(_) => 0,
                })
                .sum();
            println!("{} primitives, {vertices} vertices per frame", primitives.len());
            assert!(vertices > 500 * 6, "every region is drawn");
        }
        pass.push((after_pass - start).as_secs_f64() * 1e3);
        tessellate.push((end - after_pass).as_secs_f64() * 1e3);
        total.push((end - start).as_secs_f64() * 1e3);
    }
    println!("{FRAMES} frames, 1000x1000 image, 500 regions, fill {:.2}, one selected:", h.state().style.fill_opacity);
    report("egui pass (app + layout)", pass);
    report("tessellation", tessellate);
    report("CPU per frame", total);
}

/// A report of `rows` scored images, as the reviewer's per-image table shows it.
fn report_with_rows(rows: usize) -> Report {
    let images = (0..rows)
        .map(|i| ImageRow {
            stem: format!("img_{i:05}"),
            pixel_accuracy: Some(0.9 + (i % 97) as f64 / 1000.0),
            miou: Some((i % 89) as f64 / 89.0),
            iou: [Some(0.9), Some(0.5), None, Some(0.3), Some((i % 7) as f64 / 7.0), None],
        })
        .collect();
    let summary = Summary { pixel_accuracy: None, mean_pixel_accuracy: None, miou: None, miou_classes: 0, images: rows, pixels: 0 };
    Report { summary, classes: Vec::new(), confusion: Default::default(), images, skipped: Vec::new() }
}

#[test]
#[ignore = "a measurement; run with --ignored --nocapture"]
fn frame_time_of_the_per_image_table_with_5000_rows() {
    let dir = image_folder(1);
    let mut h = review_harness(dir.path());
    let model = h.state().reviewer.models.selected().unwrap().name.clone();
    h.state_mut().reviewer.reports.insert(model, report_with_rows(5000));
    h.state_mut().reviewer.numbers_tab = NumbersTab::PerImage;
    h.run();
    let mut pass = Vec::new();
    for _ in 0..100 {
        let start = Instant::now();
        h.step();
        pass.push(start.elapsed().as_secs_f64() * 1e3);
    }
    println!("100 frames, per-image table of 5000 rows:");
    report("egui pass (app + layout)", pass);
}


/// A folder of 10 000 labelled images, as a real dataset has: how long until the list can
/// be used, and the frames while it scrolls.
#[test]
#[ignore = "a measurement; run with --ignored --nocapture"]
fn opening_and_scrolling_a_folder_of_10000_images() {
    const IMAGES: usize = 10_000;
    let dir = tempfile::tempdir().unwrap();
    for sub in ["images", "labels"] {
        std::fs::create_dir(dir.path().join(sub)).unwrap();
    }
    let image = image::RgbImage::from_pixel(64, 64, image::Rgb([90, 90, 90]));
    for i in 0..IMAGES {
        let stem = format!("img_{i:05}");
        image.save(dir.path().join(format!("images/{stem}.png"))).unwrap();
        let mut labels = LabelFile::new(format!("../images/{stem}.png"), 64, 64);
        for k in 0..10 {
            let x = (k * 6) as f64;
            labels.push_region("white_solid", vec![[x, 0.0], [x + 3.0, 0.0], [x + 3.0, 64.0], [x, 64.0]]);
        }
        labels.done = i % 3 == 0;
        labels.save(&dir.path().join(format!("labels/{stem}.json"))).unwrap();
    }
    let start = Instant::now();
    let mut h = harness(dir.path());
    let opened = start.elapsed();
    assert_eq!(h.state().session.as_ref().unwrap().dataset.images.len(), IMAGES);
    println!("{IMAGES} images with labels: the app's first frame, list drawn, after {:.2} s", opened.as_secs_f64());
    // Scroll the image list (left panel) down with the mouse wheel.
    use egui_kittest::kittest::Queryable;
    assert!(h.query_by_label_contains("img_00000").is_some(), "the list starts at the first image");
    h.hover_at(egui::pos2(90.0, 400.0));
    let mut pass = Vec::new();
    for _ in 0..FRAMES {
        h.event(egui::Event::MouseWheel { unit: egui::MouseWheelUnit::Line, delta: egui::vec2(0.0, -5.0), modifiers: egui::Modifiers::NONE, phase: egui::TouchPhase::Move, source: egui::MouseWheelSource::Wheel });
        let start = Instant::now();
        h.step();
        pass.push(start.elapsed().as_secs_f64() * 1e3);
    }
    assert!(h.query_by_label_contains("img_00000").is_none(), "the list scrolled");
    println!("{FRAMES} frames scrolling the list:");
    report("egui pass (app + layout)", pass);
}
