//! The labeling app driven by simulated mouse and keys (egui_kittest), checking
//! the label file the app saved on disk after every step.

mod app_support;

use app_support::*;
use egui::{Key, Modifiers};
use egui_kittest::kittest::Queryable;
use psvmark::app::editor::Tool;
use psvmark::ClassTable;
use psvmark::formats::label_file::LabelFile;

const CTRL: Modifiers = Modifiers::COMMAND;
const CTRL_SHIFT: Modifiers = Modifiers { shift: true, ..Modifiers::COMMAND };

#[test]
fn draw_edit_undo_lane_band_and_switch_images_saving_every_step() {
    let dir = image_folder(2);
    let folder = dir.path();
    let mut h = harness(folder);
    assert_eq!(h.state().editor.tool, Tool::Polygon);
    assert!(!label_path(folder, "img_0").exists(), "nothing is written before the first edit");

    // Draw a polygon by clicks and close it by clicking its first vertex.
    let square = [[100.0, 100.0], [200.0, 100.0], [200.0, 150.0], [100.0, 150.0]];
    for p in square {
        click(&mut h, p);
    }
    assert_eq!(h.state().editor.draft.len(), 4);
    click(&mut h, square[0]);
    settle(&mut h);
    let labels = saved(folder, "img_0");
    assert_eq!(labels.regions.len(), 1);
    assert_eq!(labels.regions[0].class, "parking_slot");
    assert_points(&labels.regions[0].points, &square);
    assert_eq!(labels.image, "../images/img_0.png");
    assert_eq!((labels.width, labels.height), (400, 300));

    // Drag a vertex of the selected region.
    key(&mut h, Key::V);
    click(&mut h, [150.0, 125.0]);
    assert_eq!(h.state().editor.selected_region(), Some(0));
    drag(&mut h, [200.0, 100.0], [220.0, 90.0]);
    settle(&mut h);
    let moved = [[100.0, 100.0], [220.0, 90.0], [200.0, 150.0], [100.0, 150.0]];
    assert_points(&saved(folder, "img_0").regions[0].points, &moved);

    // Insert a vertex by dragging the midpoint handle of the first edge.
    drag(&mut h, [160.0, 95.0], [160.0, 70.0]);
    settle(&mut h);
    let inserted = [[100.0, 100.0], [160.0, 70.0], [220.0, 90.0], [200.0, 150.0], [100.0, 150.0]];
    assert_points(&saved(folder, "img_0").regions[0].points, &inserted);

    // Delete it again with Shift+click.
    click_with(&mut h, [160.0, 70.0], Modifiers::SHIFT);
    settle(&mut h);
    assert_points(&saved(folder, "img_0").regions[0].points, &moved);

    // Change its class with a number key.
    key(&mut h, Key::Num3);
    settle(&mut h);
    assert_eq!(saved(folder, "img_0").regions[0].class, "white_dashed");

    // Undo (class, then the vertex deletion), redo both.
    key_with(&mut h, CTRL, Key::Z);
    settle(&mut h);
    assert_eq!(saved(folder, "img_0").regions[0].class, "parking_slot");
    key_with(&mut h, CTRL, Key::Z);
    settle(&mut h);
    assert_points(&saved(folder, "img_0").regions[0].points, &inserted);
    key_with(&mut h, CTRL_SHIFT, Key::Z);
    key_with(&mut h, CTRL, Key::Y);
    settle(&mut h);
    let labels = saved(folder, "img_0");
    assert_points(&labels.regions[0].points, &moved);
    assert_eq!(labels.regions[0].class, "white_dashed");

    // A lane band along a centre line: two clicks and Enter, 15 cm wide by default.
    key(&mut h, Key::L);
    key(&mut h, Key::Num2);
    click(&mut h, [300.0, 20.0]);
    click(&mut h, [300.0, 280.0]);
    key(&mut h, Key::Enter);
    settle(&mut h);
    let labels = saved(folder, "img_0");
    assert_eq!(labels.regions.len(), 2);
    assert_eq!(labels.regions[1].class, "white_solid");
    assert_points(&labels.regions[1].points, &[[307.5, 20.0], [307.5, 280.0], [292.5, 280.0], [292.5, 20.0]]);
    assert_eq!(labels.regions[0].class, "white_dashed", "the class key while drawing changes only the next region");

    // Switch images with D and back with A; the first image's labels and history stay.
    key(&mut h, Key::D);
    assert_eq!(h.state().session.as_ref().unwrap().current, 1);
    click(&mut h, [10.0, 10.0]);
    click(&mut h, [50.0, 10.0]);
    click(&mut h, [50.0, 50.0]);
    key(&mut h, Key::Enter);
    key(&mut h, Key::PageUp);
    let labels_1 = saved(folder, "img_1");
    assert_eq!(labels_1.regions.len(), 1, "switching images saves at once");
    assert_eq!(labels_1.regions[0].class, "white_solid");
    assert_eq!(h.state().session.as_ref().unwrap().current, 0);
    assert_eq!(h.state().session.as_ref().unwrap().labels().unwrap().regions.len(), 2);
    key_with(&mut h, CTRL, Key::Z);
    settle(&mut h);
    assert_eq!(saved(folder, "img_0").regions.len(), 1, "undo history survives an image switch");

    // Ctrl+Enter marks the image done and goes on.
    key_with(&mut h, CTRL, Key::Enter);
    assert!(saved(folder, "img_0").done);
    assert_eq!(h.state().session.as_ref().unwrap().current, 1);
}

#[test]
fn polygon_closes_with_enter_and_backspace_and_escape_edit_the_draft() {
    let dir = image_folder(1);
    let mut h = harness(dir.path());
    for p in [[10.0, 10.0], [60.0, 10.0], [60.0, 60.0], [30.0, 80.0]] {
        click(&mut h, p);
    }
    key(&mut h, Key::Backspace);
    assert_eq!(h.state().editor.draft.len(), 3);
    key(&mut h, Key::Enter);
    settle(&mut h);
    assert_points(&saved(dir.path(), "img_0").regions[0].points, &[[10.0, 10.0], [60.0, 10.0], [60.0, 60.0]]);
    click(&mut h, [200.0, 200.0]);
    key(&mut h, Key::Escape);
    assert!(h.state().editor.draft.is_empty());
    key(&mut h, Key::Enter);
    settle(&mut h);
    assert_eq!(saved(dir.path(), "img_0").regions.len(), 1);
}

#[test]
fn new_vertices_snap_to_neighbouring_regions_unless_alt_is_held() {
    let dir = image_folder(1);
    let mut h = harness(dir.path());
    draw_polygon(&mut h, &[[100.0, 100.0], [200.0, 100.0], [200.0, 200.0]]);
    // Near a vertex: snapped onto it. Near an edge: onto the edge.
    click(&mut h, [201.5, 98.5]);
    click(&mut h, [150.0, 98.0]);
    click_with(&mut h, [120.0, 98.5], Modifiers::ALT);
    let draft = h.state().editor.draft.clone();
    assert_points(&draft, &[[200.0, 100.0], [150.0, 100.0], [120.0, 98.5]]);
}

#[test]
fn clicks_cycle_through_overlapping_regions_topmost_first() {
    let dir = image_folder(1);
    let mut h = harness(dir.path());
    for square in [[[50.0, 50.0], [150.0, 50.0], [150.0, 150.0], [50.0, 150.0]], [[100.0, 100.0], [200.0, 100.0], [200.0, 200.0], [100.0, 200.0]]] {
        draw_polygon(&mut h, &square);
    }
    key(&mut h, Key::V);
    key(&mut h, Key::Escape);
    click(&mut h, [125.0, 125.0]);
    assert_eq!(h.state().editor.selected_region(), Some(1), "the region drawn last is on top");
    click(&mut h, [125.0, 125.0]);
    assert_eq!(h.state().editor.selected_region(), Some(0));
    click(&mut h, [125.0, 125.0]);
    assert_eq!(h.state().editor.selected_region(), Some(1));
    // Lower it below the other one, then delete it.
    key(&mut h, Key::OpenBracket);
    assert_eq!(h.state().editor.selected_region(), Some(0));
    key(&mut h, Key::Delete);
    settle(&mut h);
    let labels = saved(dir.path(), "img_0");
    assert_eq!(labels.regions.len(), 1);
    assert_eq!(labels.regions[0].points[0], [50.0, 50.0]);
}

#[test]
fn copy_paste_between_images_and_duplicate() {
    let dir = image_folder(2);
    let mut h = harness(dir.path());
    draw_polygon(&mut h, &[[10.0, 10.0], [60.0, 10.0], [60.0, 60.0]]);
    key_with(&mut h, CTRL, Key::C);
    key_with(&mut h, CTRL, Key::D);
    key(&mut h, Key::D);
    key_with(&mut h, CTRL, Key::V);
    key(&mut h, Key::A);
    let first = saved(dir.path(), "img_0");
    assert_eq!(first.regions.len(), 2);
    assert_points(&first.regions[1].points, &[[20.0, 20.0], [70.0, 20.0], [70.0, 70.0]]);
    assert_ne!(first.regions[0].id, first.regions[1].id);
    let second = saved(dir.path(), "img_1");
    assert_points(&second.regions[0].points, &[[10.0, 10.0], [60.0, 10.0], [60.0, 60.0]]);
}

#[test]
fn broken_label_file_is_shown_and_never_overwritten() {
    let dir = image_folder(1);
    let path = label_path(dir.path(), "img_0");
    std::fs::create_dir(dir.path().join("labels")).unwrap();
    std::fs::write(&path, "{ \"format\": \"psvmark.labels\", oops").unwrap();
    let mut h = harness(dir.path());
    assert!(!h.state().session.as_ref().unwrap().doc.as_ref().unwrap().is_editable());
    draw_polygon(&mut h, &[[10.0, 10.0], [60.0, 10.0], [60.0, 60.0]]);
    settle(&mut h);
    key(&mut h, Key::D);
    h.state_mut().save_all();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "{ \"format\": \"psvmark.labels\", oops");
    use egui_kittest::kittest::Queryable;
    assert!(h.query_by_label_contains("cannot be read").is_some(), "the error is shown");
}

#[test]
fn label_file_changed_by_another_program_is_reloaded_not_overwritten() {
    let dir = image_folder(1);
    let mut h = harness(dir.path());
    draw_polygon(&mut h, &[[10.0, 10.0], [60.0, 10.0], [60.0, 60.0]]);
    settle(&mut h);
    // Another program rewrites the file while the app is idle.
    let mut theirs = saved(dir.path(), "img_0");
    theirs.push_region("yellow_solid", vec![[100.0, 100.0], [150.0, 100.0], [150.0, 150.0]]);
    std::thread::sleep(std::time::Duration::from_millis(20));
    theirs.save(&label_path(dir.path(), "img_0")).unwrap();
    settle(&mut h);
    assert_eq!(h.state().session.as_ref().unwrap().labels().unwrap().regions.len(), 2);
    assert_eq!(saved(dir.path(), "img_0").regions.len(), 2);

    // Changed again while we have an unsaved edit: the app stops saving and asks.
    key(&mut h, Key::V);
    click(&mut h, [130.0, 120.0]);
    // One frame for the key press: the edit is younger than the autosave delay.
    h.key_press(Key::Num5);
    h.step();
    assert!(h.state().session.as_ref().unwrap().doc.as_ref().unwrap().has_unsaved_changes());
    let mut again = theirs.clone();
    again.regions.remove(0);
    again.save(&label_path(dir.path(), "img_0")).unwrap();
    settle(&mut h);
    assert_eq!(saved(dir.path(), "img_0"), again, "their file is not overwritten");
    use egui_kittest::kittest::Queryable;
    h.get_by_label("Keep mine").click();
    h.run();
    let labels = saved(dir.path(), "img_0");
    assert_eq!(labels.regions.len(), 2);
    assert_eq!(labels.regions[1].class, "yellow_dashed");
}

#[test]
fn two_windows_on_one_dataset_never_overwrite_each_other_and_mine_can_be_kept_as_a_copy() {
    let dir = image_folder(1);
    let mut first = harness(dir.path());
    let mut second = harness(dir.path());
    // The second window finishes a polygon (one frame: younger than the autosave delay),
    // then the first draws one and saves it.
    for point in [[200.0, 100.0], [260.0, 100.0], [260.0, 160.0]] {
        click(&mut second, point);
    }
    second.key_press(Key::Enter);
    second.step();
    draw_polygon(&mut first, &[[10.0, 10.0], [60.0, 10.0], [60.0, 60.0]]);
    settle(&mut first);
    let firsts = saved(dir.path(), "img_0");
    assert_eq!(firsts.regions.len(), 1);
    // The second window's save finds a file it never read: it asks instead of writing.
    settle(&mut second);
    assert_eq!(saved(dir.path(), "img_0"), firsts, "the first window's labels are not overwritten");
    second.get_by_label("Save mine as a copy").click();
    second.run();
    let copy = dir.path().join("labels/conflicts/img_0-1.json");
    let mine = LabelFile::load(&copy, &ClassTable::default()).unwrap();
    assert_eq!(mine.regions.len(), 1);
    assert_eq!(mine.regions[0].points[0], [200.0, 100.0]);
    assert!(mine.image_path(&copy).is_file(), "the copy still names its image: {}", mine.image);
    assert_eq!(second.state().session.as_ref().unwrap().labels().unwrap(), &firsts, "the other window's labels are loaded");
    assert!(second.state().message.as_deref().unwrap_or_default().contains("conflicts"), "{:?}", second.state().message);
    settle(&mut second);
    assert_eq!(saved(dir.path(), "img_0"), firsts);
    // The copy is no image's labels: the dataset still has one image.
    let reopened = harness(dir.path());
    assert_eq!(reopened.state().session.as_ref().unwrap().dataset.images.len(), 1);
}

#[test]
fn index_mask_is_offered_as_editable_polygons() {
    let dir = image_folder(1);
    std::fs::create_dir(dir.path().join("masks")).unwrap();
    let mut mask = image::GrayImage::new(400, 300);
    for y in 50..250 {
        for x in 100..112 {
            mask.put_pixel(x, y, image::Luma([3]));
        }
    }
    mask.save(dir.path().join("masks/img_0.png")).unwrap();
    let mut h = harness(dir.path());
    use egui_kittest::kittest::Queryable;
    h.get_by_label("Import mask as polygons").click();
    h.run();
    settle(&mut h);
    let labels = saved(dir.path(), "img_0");
    assert_eq!(labels.regions.len(), 1);
    assert_eq!(labels.regions[0].class, "white_dashed");
    assert_eq!(labels.to_mask(&ClassTable::default()), mask, "the polygons cover exactly the mask's pixels");
    assert!(h.query_by_label("Import mask as polygons").is_none(), "offered only while there is no label");
}

#[test]
fn help_lists_every_shortcut() {
    let dir = image_folder(1);
    let mut h = harness(dir.path());
    key(&mut h, Key::F1);
    use egui_kittest::kittest::Queryable;
    for shortcut in psvmark::app::actions::SHORTCUTS {
        assert!(h.query_all_by_label(shortcut.description).next().is_some(), "{}", shortcut.description);
    }
    key(&mut h, Key::F1);
    assert!(h.query_by_label("Remove the last vertex placed").is_none());
}

#[test]
fn selected_region_note_is_typed_saved_on_leaving_the_field_and_undone_in_one_step() {
    let dir = image_folder(1);
    let mut h = harness(dir.path());
    draw_polygon(&mut h, &[[10.0, 10.0], [60.0, 10.0], [60.0, 60.0]]);
    let field = || egui::accesskit::Role::TextInput;
    h.get_by_role_and_label(field(), "Note").focus();
    h.run();
    h.get_by_role_and_label(field(), "Note").type_text("worn 2x, check on site");
    h.run();
    settle(&mut h);
    assert_eq!(saved(dir.path(), "img_0").regions[0].note, None, "not saved while typing");
    key(&mut h, Key::Enter);
    settle(&mut h);
    assert_eq!(saved(dir.path(), "img_0").regions[0].note.as_deref(), Some("worn 2x, check on site"));
    // hotkeys did not fire while typing: still one region, class unchanged
    let typed = saved(dir.path(), "img_0");
    assert_eq!((typed.regions.len(), typed.regions[0].class.as_str()), (1, "parking_slot"));
    key_with(&mut h, CTRL, Key::Z);
    settle(&mut h);
    let after_undo = saved(dir.path(), "img_0");
    assert_eq!((after_undo.regions.len(), after_undo.regions[0].note.as_deref()), (1, None), "one undo removes the whole note");
}

#[test]
fn copy_all_regions_into_the_next_frame() {
    let dir = image_folder(2);
    let mut h = harness(dir.path());
    for corner in [[10.0, 10.0], [100.0, 100.0]] {
        draw_polygon(&mut h, &[corner, [corner[0] + 40.0, corner[1]], [corner[0] + 40.0, corner[1] + 30.0]]);
    }
    key(&mut h, Key::Escape);
    key_with(&mut h, CTRL_SHIFT, Key::C);
    key(&mut h, Key::D);
    key_with(&mut h, CTRL, Key::V);
    settle(&mut h);
    let (first, second) = (saved(dir.path(), "img_0"), saved(dir.path(), "img_1"));
    assert_eq!(second.regions.len(), 2, "both regions pasted, not only a selected one");
    for (a, b) in first.regions.iter().zip(&second.regions) {
        assert_points(&b.points, &a.points);
        assert_eq!(a.class, b.class);
    }
}


#[test]
fn levels_show_a_dark_image_brightened_on_screen_and_are_remembered() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("images")).unwrap();
    // A night image: a dark floor with a faint line down its middle.
    let night = image::RgbImage::from_fn(400, 300, |x, _| image::Rgb(if (190..210).contains(&x) { [48, 40, 30] } else { [24, 20, 14] }));
    night.save(dir.path().join("images/night.png")).unwrap();
    let settings = dir.path().join("settings.json");
    let (folder, settings_path) = (dir.path().to_path_buf(), settings.clone());
    let mut h = egui_kittest::Harness::builder().with_size(egui::Vec2::new(1280.0, 800.0)).build_eframe(move |_| psvmark::app::PsvApp::new(Some(&folder), Some(settings_path.clone())));
    h.run();
    // The floor's brightness on screen, in a patch left of the line; `None` where the
    // harness cannot render (no wgpu adapter, not even a CPU one: `.ci/run` installs lavapipe).
    let floor_on_screen = |h: &mut egui_kittest::Harness<'_, psvmark::app::PsvApp>| {
        let at = screen(h, [100.0, 150.0]);
        let shot = h.render().map_err(|error| eprintln!("not rendered, the screen is not checked: {error}")).ok()?;
        let patch: Vec<f64> = (-5..5).flat_map(|dy| (-5..5).map(move |dx| (dx, dy))).map(|(dx, dy)| shot.get_pixel((at.x as i32 + dx) as u32, (at.y as i32 + dy) as u32).0[..3].iter().map(|&c| c as f64).sum::<f64>() / 3.0).collect();
        Some(patch.iter().sum::<f64>() / patch.len() as f64)
    };
    let dark = floor_on_screen(&mut h);
    key(&mut h, Key::B);
    assert!(h.state().show_levelled);
    if let (Some(dark), Some(levelled)) = (dark, floor_on_screen(&mut h)) {
        assert!(levelled > 2.0 * dark, "levelled {levelled} against {dark}");
    }
    h.get_by_label("Levels").click();
    h.run();
    assert!(!h.state().show_levelled, "the toolbar's Levels button turns it off");
    if let (Some(dark), Some(again)) = (dark, floor_on_screen(&mut h)) {
        assert!((again - dark).abs() < 2.0, "{again} against {dark}");
    }
    key(&mut h, Key::B);
    h.state_mut().save_all();
    assert!(psvmark::app::PsvApp::new(None, Some(settings)).show_levelled, "remembered in the settings");
}
