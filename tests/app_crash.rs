//! A crash (kill -9) loses at most the last second of edits: a child process runs
//! the real app (egui_kittest, on the wall clock) and drags a vertex to a new
//! place every few frames, logging each edit; the parent kills it and checks that
//! the label file on disk is valid and holds every edit older than one second.

mod app_support;

use app_support::*;
use egui::{Event, Modifiers, PointerButton};
use std::io::Write;
use std::process::Command;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const CHILD_ENV: &str = "PSVMARK_CRASH_TEST_DIR";

fn wall_clock() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_secs_f64()
}

/// Where edit `k` puts vertex 0.
fn position(k: usize) -> [f64; 2] {
    [50.0 + 10.0 * (k % 30) as f64, 50.0 + 10.0 * (k / 30) as f64]
}

/// The last completed edit that a saved vertex shows: it sits on `position(k)`, or part-way
/// along the drag from there to `position(k + 1)` when autosave ran mid-drag.
fn edit_shown(vertex: [f64; 2]) -> Option<usize> {
    let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 0.05 && (a[1] - b[1]).abs() < 0.05;
    let on_drag = |k: usize| {
        let (a, b) = (position(k), position(k + 1));
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let t = (((vertex[0] - a[0]) * dx + (vertex[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
        near(vertex, [a[0] + t * dx, a[1] + t * dy])
    };
    let edits = 0..30 * 30;
    edits.clone().find(|&k| near(vertex, position(k))).or_else(|| edits.into_iter().find(|&k| on_drag(k)))
}

#[test]
#[ignore = "run by kill_9_loses_at_most_the_last_second as its child process"]
fn crash_child_edits_until_killed() {
    let Some(folder) = std::env::var_os(CHILD_ENV) else { return };
    let folder = std::path::PathBuf::from(folder);
    let mut h = harness(&folder);
    let start = Instant::now();
    // Each frame runs at the wall-clock time, as in the real window.
    let frame = |h: &mut egui_kittest::Harness<'_, psvmark::app::PsvApp>, event: Option<Event>| {
        h.input_mut().time = Some(start.elapsed().as_secs_f64());
        if let Some(event) = event {
            h.event(event);
        }
        h.step();
        std::thread::sleep(Duration::from_millis(15));
    };
    for p in [position(0), [380.0, 290.0], [60.0, 290.0]] {
        for pressed in [true, false] {
            let pos = screen(&h, p);
            frame(&mut h, Some(Event::PointerButton { pos, button: PointerButton::Primary, pressed, modifiers: Modifiers::NONE }));
        }
        // Far enough apart that no two clicks are a double-click.
        for _ in 0..25 {
            frame(&mut h, None);
        }
    }
    h.key_press(egui::Key::Enter);
    frame(&mut h, None);
    h.key_press(egui::Key::V);
    frame(&mut h, None);
    let mut log = std::fs::File::create(folder.join("edits.log")).unwrap();
    for k in 1.. {
        let (from, to) = (screen(&h, position(k - 1)), screen(&h, position(k)));
        frame(&mut h, Some(Event::PointerMoved(from)));
        frame(&mut h, Some(Event::PointerButton { pos: from, button: PointerButton::Primary, pressed: true, modifiers: Modifiers::NONE }));
        for t in [0.3, 0.6, 1.0] {
            frame(&mut h, Some(Event::PointerMoved(from + (to - from) * t)));
        }
        frame(&mut h, Some(Event::PointerButton { pos: to, button: PointerButton::Primary, pressed: false, modifiers: Modifiers::NONE }));
        writeln!(log, "{k} {}", wall_clock()).unwrap();
        log.flush().unwrap();
    }
}

#[test]
fn kill_9_loses_at_most_the_last_second() {
    let dir = image_folder(1);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--ignored", "--exact", "crash_child_edits_until_killed", "--nocapture"])
        .env(CHILD_ENV, dir.path())
        .spawn()
        .unwrap();
    let log_path = dir.path().join("edits.log");
    let read_log = || -> Vec<(usize, f64)> {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        text.lines()
            .filter_map(|l| l.split_once(' '))
            .filter_map(|(k, t)| Some((k.parse().ok()?, t.parse().ok()?)))
            .collect()
    };
    let deadline = Instant::now() + Duration::from_secs(60);
    while read_log().len() < 20 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    child.kill().unwrap(); // SIGKILL: no exit handlers, no final save
    let killed_at = wall_clock();
    child.wait().unwrap();

    let edits = read_log();
    assert!(edits.len() >= 20, "the child made only {} edits", edits.len());
    let labels = saved(dir.path(), "img_0"); // parses: the file is whole
    let vertex = labels.regions[0].points[0];
    let saved_edit = edit_shown(vertex).unwrap_or_else(|| panic!("the saved vertex {vertex:?} is no edit's position"));
    let must_have = edits.iter().filter(|(_, t)| *t <= killed_at - 1.0).map(|(k, _)| *k).max().unwrap();
    eprintln!("killed after edit {}; the file holds edit {saved_edit}; edits up to {must_have} were older than 1 s", edits.last().unwrap().0);
    assert!(
        saved_edit >= must_have,
        "the file holds edit {saved_edit}, but edit {must_have} was made more than a second before the kill (last edit {})",
        edits.last().unwrap().0
    );
}
