//! The Rig view driven by simulated mouse and keys (egui_kittest) on the real fisheye rig
//! in `../shared/data/fisheye-rig` (skipped with a message when it is absent): open it,
//! see the undistorted frames, click ground points, give them their car-frame positions,
//! read the reprojection errors and the errors naming a camera, and save the rig.

use egui::{Event, Key, Modifiers, PointerButton, Pos2, Role, Vec2};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use psvmark::app::rig_state::{Fit, Frame, GroundSource, Preview, points_path};
use psvmark::app::{Mode, PsvApp};
use psvmark::rig::Rig;
use psvmark::rig::calibrate::PointsFile;
use std::path::{Path, PathBuf};

const FRONT: usize = 0;
const BACK: usize = 1;
const LEFT: usize = 2;

fn real_rig() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/fisheye-rig");
    if dir.join("yaml/front.yaml").is_file() {
        Some(dir)
    } else {
        eprintln!("skipped: the real rig {} is absent", dir.display());
        None
    }
}

/// The app in the Rig view (reached through its toolbar), with nothing open.
fn rig_harness() -> Harness<'static, PsvApp> {
    let mut h = Harness::builder().with_size(Vec2::new(1600.0, 1000.0)).build_eframe(|_| PsvApp::new(None, None));
    h.run();
    h.get_by_label("Rig").click();
    h.run();
    assert_eq!(h.state().mode, Mode::Rig);
    h
}

/// Runs frames until the frames are undistorted and the preview is stitched.
fn wait_for_rig(h: &mut Harness<'_, PsvApp>) {
    let start = std::time::Instant::now();
    while h.state().rig.is_busy() {
        assert!(start.elapsed().as_secs() < 120, "the rig's workers did not finish");
        std::thread::sleep(std::time::Duration::from_millis(20));
        h.step();
    }
    h.run();
}

fn click_screen(h: &mut Harness<'_, PsvApp>, pos: Pos2) {
    h.hover_at(pos);
    for pressed in [true, false] {
        h.event(Event::PointerButton { pos, button: PointerButton::Primary, pressed, modifiers: Modifiers::NONE });
    }
    h.run();
}

/// Clicks the selected camera's undistorted frame at pixel `px` (OpenCV coordinates).
fn click_undistorted(h: &mut Harness<'_, PsvApp>, px: [f64; 2]) {
    let pos = h.state().rig.undistorted_to_screen(px);
    click_screen(h, pos);
}

fn drag_undistorted(h: &mut Harness<'_, PsvApp>, from: [f64; 2], to: [f64; 2]) {
    let (a, b) = (h.state().rig.undistorted_to_screen(from), h.state().rig.undistorted_to_screen(to));
    h.hover_at(a);
    h.event(Event::PointerButton { pos: a, button: PointerButton::Primary, pressed: true, modifiers: Modifiers::NONE });
    for t in [0.25, 0.5, 0.75, 1.0] {
        h.hover_at(a + (b - a) * t);
    }
    h.event(Event::PointerButton { pos: b, button: PointerButton::Primary, pressed: false, modifiers: Modifiers::NONE });
    h.run();
}

/// Where the camera's calibration as loaded shows a cloth point on its undistorted frame.
fn cloth_px(h: &Harness<'_, PsvApp>, camera: usize, name: &str) -> [f64; 2] {
    let rig = &h.state().rig;
    let ground = rig.pattern.iter().find(|p| p.name == name).unwrap().ground_cm;
    let frame = rig.camera(camera).unwrap().ground_to_pixel(ground).unwrap_or_else(|| panic!("{name} is not in view"));
    rig.undistorted_px(camera, [frame.x, frame.y]).unwrap()
}

fn pattern_index(h: &Harness<'_, PsvApp>, name: &str) -> usize {
    h.state().rig.pattern.iter().position(|p| p.name == name).unwrap()
}

fn fit_error(h: &Harness<'_, PsvApp>, camera: usize) -> String {
    match &h.state().rig.cameras[camera].fit {
        Fit::Failed(error) => error.clone(),
        Fit::Fitted(c) => panic!("expected a failed fit, got errors {:?}", c.errors_px),
        Fit::Unchanged => panic!("expected a failed fit, the camera has no points"),
    }
}

fn fitted_errors(h: &Harness<'_, PsvApp>, camera: usize) -> Vec<f64> {
    match &h.state().rig.cameras[camera].fit {
        Fit::Fitted(c) => c.errors_px.clone(),
        Fit::Failed(error) => panic!("the fit failed: {error}"),
        Fit::Unchanged => panic!("no fit"),
    }
}

/// Types `text` into the n-th number field of the points table (X and Y per row).
fn type_number(h: &mut Harness<'_, PsvApp>, field: usize, text: &str) {
    h.get_all_by_role(Role::SpinButton).nth(field).expect("a number field").focus();
    h.run();
    h.get_all_by_role(Role::SpinButton).nth(field).unwrap().type_text(text);
    h.run();
    h.key_press(Key::Enter);
    h.run();
}

#[test]
fn calibrate_the_real_rig_click_points_see_errors_and_save() {
    let Some(dir) = real_rig() else { return };
    let mut h = rig_harness();
    assert!(h.query_by_label("Save rig").is_some());
    h.state_mut().rig.open_folder(&dir);
    wait_for_rig(&mut h);

    // Every camera's frame is undistorted (not black) and the stitched preview is there.
    let names: Vec<String> = h.state().rig.rig.as_ref().unwrap().cameras.iter().map(|c| c.name.clone()).collect();
    assert_eq!(names, ["front", "back", "left", "right"]);
    for (camera, name) in h.state().rig.cameras.iter().zip(&names) {
        let Frame::Ready { undistorted, .. } = &camera.frame else { panic!("{name}: no undistorted frame") };
        assert_eq!(undistorted.size, [960, 640]);
        let lit = undistorted.pixels.iter().filter(|p| p.r() as u32 + p.g() as u32 + p.b() as u32 > 60).count();
        assert!(lit > undistorted.pixels.len() / 3, "{name}: the undistorted frame is mostly black ({lit} lit pixels)");
    }
    let Preview::Ready(preview) = &h.state().rig.preview else { panic!("no stitched preview") };
    assert_eq!(preview.size, [300, 400]);
    assert!(h.state().rig.message.is_none(), "{:?}", h.state().rig.message);

    // Switch cameras by their names in the list.
    h.get_by_label("back").click();
    h.run();
    assert_eq!(h.state().rig.selected, BACK);
    h.get_by_label("front").click();
    h.run();
    assert_eq!(h.state().rig.selected, FRONT);
    assert!(h.query_by_label("Points of front").is_some());

    // Four clicks near the front camera's cloth points: each takes that point's ground position.
    for k in 1..=4 {
        let [u, v] = cloth_px(&h, FRONT, &format!("front {k}"));
        click_undistorted(&mut h, [u + 1.5, v - 1.0]);
    }
    let points = h.state().rig.cameras[FRONT].points.clone();
    assert_eq!(points.len(), 4);
    for (k, point) in points.iter().enumerate() {
        assert_eq!(point.source, GroundSource::Pattern(pattern_index(&h, &format!("front {}", k + 1))));
    }
    assert_eq!(fitted_errors(&h, FRONT).len(), 4);

    // Picking the wrong cloth point for point 2 makes three ground points collinear: the error names the camera.
    h.get_by_label("2").click();
    h.run();
    assert_eq!(h.state().rig.selected_point, Some(1));
    h.get_by_label("front 3").click();
    h.run();
    let error = fit_error(&h, FRONT);
    assert!(error.starts_with("camera \"front\": ") && error.contains("collinear"), "{error}");
    assert!(h.query_all_by_label(&error).count() >= 1, "the error is shown");
    h.get_by_label("front 2").click();
    h.run();
    assert_eq!(fitted_errors(&h, FRONT).len(), 4);

    // A fifth point between the cloth points, its ground position typed in: least squares over five.
    let [a, b] = [cloth_px(&h, FRONT, "front 1"), cloth_px(&h, FRONT, "front 4")];
    let middle = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
    click_undistorted(&mut h, middle);
    assert_eq!(h.state().rig.cameras[FRONT].points.len(), 5);
    assert_eq!(h.state().rig.cameras[FRONT].points[4].source, GroundSource::Estimated);
    let estimate = h.state().rig.cameras[FRONT].points[4].ground_cm;
    let typed = [estimate[0].round() + 4.0, estimate[1].round() - 3.0];
    type_number(&mut h, 8, &format!("{}", typed[0]));
    type_number(&mut h, 9, &format!("{}", typed[1]));
    let fifth = &h.state().rig.cameras[FRONT].points[4];
    assert_eq!((fifth.ground_cm, fifth.source), (typed, GroundSource::Typed));
    let errors = fitted_errors(&h, FRONT);
    assert_eq!(errors.len(), 5);
    assert!(errors.iter().all(|e| e.is_finite()) && errors.iter().any(|&e| e > 0.05), "{errors:?}");
    for error in &errors {
        assert!(h.query_all_by_label(&format!("{error:.2} px")).count() >= 1, "the error {error:.2} px is shown");
    }

    // Dragging a point refits the camera and restitches the preview.
    let before = fitted_errors(&h, FRONT);
    let p = h.state().rig.undistorted_px(FRONT, h.state().rig.cameras[FRONT].points[4].image_px).unwrap();
    drag_undistorted(&mut h, p, [p[0] + 12.0, p[1] + 6.0]);
    assert_ne!(fitted_errors(&h, FRONT), before);
    wait_for_rig(&mut h);
    assert!(matches!(h.state().rig.preview, Preview::Ready(_)));

    // Three points on the left camera are too few.
    h.get_by_label("left").click();
    h.run();
    for k in 1..=3 {
        let [u, v] = cloth_px(&h, LEFT, &format!("left {k}"));
        click_undistorted(&mut h, [u, v]);
    }
    let error = fit_error(&h, LEFT);
    assert_eq!(error, "camera \"left\": a ground homography needs at least 4 points, found 3");
    assert!(h.query_all_by_label(&error).count() >= 1, "the error is shown");

    // Four points on one line of the back camera's undistorted frame are collinear.
    h.get_by_label("back").click();
    h.run();
    let [a, b] = [cloth_px(&h, BACK, "back 1"), cloth_px(&h, BACK, "back 2")];
    for t in [0.0, 0.3, 0.6, 1.0] {
        click_undistorted(&mut h, [a[0] + (b[0] - a[0]) * t, (a[1] + b[1]) / 2.0]);
    }
    assert_eq!(h.state().rig.cameras[BACK].points.len(), 4);
    let error = fit_error(&h, BACK);
    assert!(error.starts_with("camera \"back\": ") && error.contains("collinear"), "{error}");
    // Delete removes the selected (last) point.
    h.key_press(Key::Delete);
    h.run();
    assert_eq!(h.state().rig.cameras[BACK].points.len(), 3);

    // Save, then again with the Save rig button; the rig loads and keeps the front fit.
    let out = tempfile::tempdir().unwrap();
    let path = out.path().join("car.rig.json");
    h.state_mut().rig.save(&path).unwrap();
    h.get_by_label("Save rig").click();
    h.run();
    assert!(h.state().rig.message.as_deref().is_some_and(|m| m.starts_with("saved ")), "{:?}", h.state().rig.message);
    let saved = Rig::load(&path).unwrap();
    let fitted = h.state().rig.working_camera(FRONT).unwrap().clone();
    assert_eq!(saved.cameras[FRONT], fitted);
    assert_eq!(saved.cameras[LEFT], h.state().rig.camera(LEFT).unwrap().clone(), "a camera whose fit failed keeps its placement");
    let points = PointsFile::load(&points_path(&path)).unwrap();
    assert_eq!(points.cameras["front"].points.len(), 5);
    assert_eq!(points.cameras["front"].image_size, Some([960, 640]));
    assert_eq!(points.cameras["left"].points.len(), 3);

    // Opening the saved rig brings its points back, and the same fit.
    let front_errors = fitted_errors(&h, FRONT);
    h.state_mut().rig.open_rig_file(&path);
    wait_for_rig(&mut h);
    assert_eq!(h.state().rig.cameras[FRONT].points.len(), 5);
    let reopened = fitted_errors(&h, FRONT);
    assert!(reopened.iter().zip(&front_errors).all(|(a, b)| (a - b).abs() < 1e-6), "{reopened:?} vs {front_errors:?}");
    assert!(h.state().rig.message.as_deref().is_some_and(|m| m.contains("no frame found")), "{:?}", h.state().rig.message);
}

#[test]
fn a_frame_of_another_size_is_named_with_its_camera() {
    let Some(dir) = real_rig() else { return };
    let work = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(work.path().join("yaml")).unwrap();
    std::fs::create_dir_all(work.path().join("images")).unwrap();
    for name in ["front", "back", "left", "right"] {
        std::fs::copy(dir.join(format!("yaml/{name}.yaml")), work.path().join(format!("yaml/{name}.yaml"))).unwrap();
        let (w, h) = if name == "left" { (480, 320) } else { (960, 640) };
        image::RgbImage::from_pixel(w, h, image::Rgb([120, 120, 120])).save(work.path().join(format!("images/{name}.png"))).unwrap();
    }
    let mut h = rig_harness();
    h.state_mut().rig.open_folder(work.path());
    wait_for_rig(&mut h);
    let problem = h.state().rig.frame_problem(LEFT).expect("the left frame's size is a problem");
    assert_eq!(problem, "camera \"left\": its frame is 480x320, the camera's frames are 960x640");
    assert!(h.query_all_by_label(&problem).count() >= 1, "the problem is shown");
    let Preview::Failed(stitch_error) = &h.state().rig.preview else { panic!("the preview should fail") };
    assert!(stitch_error.contains("left"), "{stitch_error}");

    h.get_by_label("left").click();
    h.run();
    for px in [[300.0, 400.0], [600.0, 400.0], [600.0, 500.0], [300.0, 520.0]] {
        click_undistorted(&mut h, px);
    }
    assert_eq!(h.state().rig.cameras[LEFT].points.len(), 4, "{:?}", h.state().rig.message);
    let error = fit_error(&h, LEFT);
    assert_eq!(error, "camera \"left\": the points were clicked in a 480x320 frame, the camera's frames are 960x640");
}

#[test]
fn a_folder_without_a_rig_says_what_it_looks_for() {
    let empty = tempfile::tempdir().unwrap();
    let mut h = rig_harness();
    h.state_mut().rig.open_folder(empty.path());
    h.run();
    let message = h.state().rig.message.clone().unwrap();
    assert!(message.contains("no rig file") && message.contains("front.yaml"), "{message}");
    assert!(h.query_by_label(&message).is_some(), "the message is shown");
}
