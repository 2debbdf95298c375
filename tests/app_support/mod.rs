//! Driving the real app in egui_kittest with mouse and key events, in image
//! pixel coordinates, and reading what it saved to disk.

#![allow(dead_code)] // each test file uses its own part of these helpers

use egui::{Event, Key, Modifiers, PointerButton, Pos2, Vec2};
use egui_kittest::Harness;
use psvmark::ClassTable;
use psvmark::app::PsvApp;
use psvmark::formats::label_file::LabelFile;
use std::path::{Path, PathBuf};

/// A folder of `count` plain grey images of 400 x 300 px, named img_0.png …
pub fn image_folder(count: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("images")).unwrap();
    for i in 0..count {
        let image = image::RgbImage::from_pixel(400, 300, image::Rgb([90 + 10 * i as u8, 90, 90]));
        image.save(dir.path().join(format!("images/img_{i}.png"))).unwrap();
    }
    dir
}

pub fn harness(folder: &Path) -> Harness<'static, PsvApp> {
    let folder = folder.to_path_buf();
    let mut h = Harness::builder().with_size(Vec2::new(1280.0, 800.0)).build_eframe(move |_| PsvApp::new(Some(&folder), None));
    h.run();
    h
}

pub fn label_path(folder: &Path, stem: &str) -> PathBuf {
    folder.join("labels").join(format!("{stem}.json"))
}

/// The label file as it is on disk now.
pub fn saved(folder: &Path, stem: &str) -> LabelFile {
    LabelFile::load(&label_path(folder, stem), &ClassTable::default()).unwrap()
}

pub fn screen(h: &Harness<'_, PsvApp>, p: [f64; 2]) -> Pos2 {
    h.state().view.to_screen(p)
}

fn button(h: &Harness<'_, PsvApp>, pos: Pos2, pressed: bool, modifiers: Modifiers) {
    h.event(Event::PointerButton { pos, button: PointerButton::Primary, pressed, modifiers });
}

pub fn click_with(h: &mut Harness<'_, PsvApp>, p: [f64; 2], modifiers: Modifiers) {
    let pos = screen(h, p);
    h.hover_at(pos);
    h.event(Event::ModifiersChanged(modifiers));
    button(h, pos, true, modifiers);
    button(h, pos, false, modifiers);
    h.event(Event::ModifiersChanged(Modifiers::NONE));
    h.run();
}

pub fn click(h: &mut Harness<'_, PsvApp>, p: [f64; 2]) {
    click_with(h, p, Modifiers::NONE);
}

/// Presses at `from`, moves in a few steps to `to` and releases there.
pub fn drag(h: &mut Harness<'_, PsvApp>, from: [f64; 2], to: [f64; 2]) {
    let (a, b) = (screen(h, from), screen(h, to));
    h.hover_at(a);
    button(h, a, true, Modifiers::NONE);
    for t in [0.25, 0.5, 0.75, 1.0] {
        h.hover_at(a + (b - a) * t);
    }
    button(h, b, false, Modifiers::NONE);
    h.run();
}

/// Draws a polygon with the polygon tool: a click on each vertex, then Enter.
pub fn draw_polygon(h: &mut Harness<'_, PsvApp>, points: &[[f64; 2]]) {
    for &p in points {
        click(h, p);
    }
    key(h, Key::Enter);
}

pub fn key(h: &mut Harness<'_, PsvApp>, key: Key) {
    h.key_press(key);
    h.run();
}

pub fn key_with(h: &mut Harness<'_, PsvApp>, modifiers: Modifiers, key: Key) {
    h.key_press_modifiers(modifiers, key);
    h.run();
}

/// Lets a second of app time pass, so autosave (due after half a second) has run.
pub fn settle(h: &mut Harness<'_, PsvApp>) {
    h.run_steps(4);
}

pub fn assert_near(actual: [f64; 2], expected: [f64; 2]) {
    assert!(
        (actual[0] - expected[0]).abs() < 0.05 && (actual[1] - expected[1]).abs() < 0.05,
        "{actual:?} != {expected:?}"
    );
}

pub fn assert_points(actual: &[[f64; 2]], expected: &[[f64; 2]]) {
    assert_eq!(actual.len(), expected.len(), "{actual:?} vs {expected:?}");
    for (a, e) in actual.iter().zip(expected) {
        assert_near(*a, *e);
    }
}

/// A copy of the bundled sample dataset (10 synthetic 1000 x 1000 images with
/// labels and masks), so tests may change it.
pub fn sample_dataset() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let samples = psvmark::assets::samples_dir();
    for sub in ["images", "labels", "masks", "splits"] {
        std::fs::create_dir(dir.path().join(sub)).unwrap();
        for entry in std::fs::read_dir(samples.join(sub)).unwrap() {
            let path = entry.unwrap().path();
            std::fs::copy(&path, dir.path().join(sub).join(path.file_name().unwrap())).unwrap();
        }
    }
    dir
}

/// The app on `folder` in a window large enough for the review panels.
pub fn review_harness(folder: &Path) -> Harness<'static, PsvApp> {
    review_harness_with_settings(folder, None)
}

/// [`review_harness`] reading and writing its settings at `settings`.
pub fn review_harness_with_settings(folder: &Path, settings: Option<PathBuf>) -> Harness<'static, PsvApp> {
    let folder = folder.to_path_buf();
    let mut h = Harness::builder().with_size(Vec2::new(1600.0, 1000.0)).build_eframe(move |_| PsvApp::new(Some(&folder), settings.clone()));
    h.run();
    h
}

/// Runs frames until the background job is done (inference runs on a worker thread).
pub fn wait_for_job(h: &mut Harness<'_, PsvApp>) {
    let start = std::time::Instant::now();
    while h.state().reviewer.is_busy() || h.state().reviewer.job.as_ref().is_some_and(|j| !j.finished) {
        assert!(start.elapsed().as_secs() < 300, "the model job did not finish");
        std::thread::sleep(std::time::Duration::from_millis(20));
        h.step();
    }
    h.run();
}
