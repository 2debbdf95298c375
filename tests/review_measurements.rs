//! Measurements of the reviewer's features on the bundled sample set, not timed
//! assertions:
//!
//! `cargo test --release --test review_measurements -- --ignored --nocapture --test-threads 1`
//!
//! * UI frame times while the default model runs over the 10 images on its worker thread;
//! * clicks saved by pre-labeling with the default model (and with a perfect model,
//!   the ground-truth masks) compared with drawing every region from scratch.

mod app_support;

use app_support::*;
use egui_kittest::kittest::Queryable;
use psvmark::ClassTable;
use psvmark::formats::label_file::LabelFile;
use psvmark::formats::mask_png::read_mask;
use psvmark::model::cache::PredictionCache;
use psvmark::model::infer::{FlipAveraging, RunSettings};
use psvmark::assets::default_model_path;
use psvmark::prelabel::{ClickCount, prelabel_clicks};
use std::time::Instant;

#[test]
#[ignore = "a measurement; run with --ignored --nocapture"]
fn frame_times_while_the_model_runs_on_the_sample_set() {
    let dir = sample_dataset();
    let mut h = review_harness(dir.path());
    h.state_mut().run_model(true);
    let mut times = Vec::new();
    let start = Instant::now();
    while h.state().reviewer.is_busy() {
        let frame = Instant::now();
        h.step();
        times.push(frame.elapsed().as_secs_f64() * 1000.0);
        std::thread::sleep(std::time::Duration::from_millis(16));
    }
    let total = start.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    println!(
        "{} frames during {total:.1} s of inference: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        times.len(),
        times[times.len() / 2],
        times[times.len() * 99 / 100],
        times[times.len() - 1]
    );
}

#[test]
#[ignore = "a measurement; run with --ignored --nocapture"]
fn frame_times_while_a_fine_tune_trains_on_the_sample_set() {
    let dir = sample_dataset();
    let root = dir.path();
    for stem in (0..6).map(|i| format!("synth_{i:06}")) {
        let path = root.join(format!("labels/{stem}.json"));
        let mut labels = LabelFile::load(&path, &ClassTable::default()).unwrap();
        labels.done = true;
        labels.save(&path).unwrap();
    }
    let mut h = review_harness(root);
    h.get_by_label("Models").click();
    h.run_steps(2);
    h.state_mut().start_finetune(psvmark::model::finetune::next_model_path(root), false);
    let mut times = Vec::new();
    let start = Instant::now();
    while h.state().reviewer.finetune.as_ref().unwrap().is_running() {
        let frame = Instant::now();
        h.step();
        times.push(frame.elapsed().as_secs_f64() * 1000.0);
        std::thread::sleep(std::time::Duration::from_millis(16));
    }
    let total = start.elapsed().as_secs_f64();
    let mut slowest: Vec<(usize, f64)> = times.iter().copied().enumerate().collect();
    slowest.sort_by(|a, b| b.1.total_cmp(&a.1));
    let over_50 = times.iter().filter(|&&ms| ms > 50.0).count();
    times.sort_by(f64::total_cmp);
    println!(
        "{} frames during {total:.1} s of fine-tuning (default settings, 6 done images): median {:.2} ms, p99 {:.2} ms, max {:.2} ms; {over_50} over 50 ms; slowest (frame, ms): {:?}",
        times.len(),
        times[times.len() / 2],
        times[times.len() * 99 / 100],
        times[times.len() - 1],
        &slowest[..3.min(slowest.len())]
    );
}

#[test]
#[ignore = "a measurement; run with --ignored --nocapture"]
fn clicks_saved_by_pre_labeling_on_the_sample_set() {
    let dir = sample_dataset();
    let root = dir.path();
    let mut h = review_harness(root);
    h.state_mut().run_model(true);
    wait_for_job(&mut h);
    let classes = ClassTable::default();
    let cache = PredictionCache::open(root, "default", &default_model_path(), RunSettings::psv(FlipAveraging::Mirror)).unwrap();
    let mut totals = [ClickCount::default(); 2];
    println!("{:<14} {:>8} | {:>14} {:>5} {:>7} {:>5} | {:>14} {:>5} {:>7} {:>5}", "image", "scratch", "default model", "kept", "deleted", "drawn", "perfect model", "kept", "deleted", "drawn");
    for i in 0..10 {
        let stem = format!("synth_{i:06}");
        let labels = saved(root, &stem);
        let image = image::open(root.join(format!("images/{stem}.jpg"))).unwrap().to_rgb8();
        let predicted = cache.load(&stem).unwrap().unwrap();
        let truth = read_mask(&root.join(format!("masks/{stem}.png"))).unwrap();
        let sure = cache.load_sure(&stem).unwrap().unwrap();
        let counts = [prelabel_clicks(&labels, &predicted, Some(&sure), &image, &classes), prelabel_clicks(&labels, &truth, None, &image, &classes)];
        println!(
            "{stem:<14} {:>8} | {:>14} {:>5} {:>7} {:>5} | {:>14} {:>5} {:>7} {:>5}",
            counts[0].from_scratch, counts[0].with_prelabel, counts[0].kept, counts[0].deleted, counts[0].drawn,
            counts[1].with_prelabel, counts[1].kept, counts[1].deleted, counts[1].drawn
        );
        for (total, count) in totals.iter_mut().zip(counts) {
            total.from_scratch += count.from_scratch;
            total.with_prelabel += count.with_prelabel;
            total.kept += count.kept;
            total.deleted += count.deleted;
            total.drawn += count.drawn;
        }
    }
    for (name, total) in ["default model", "perfect model"].iter().zip(totals) {
        let saved = total.from_scratch as f64 - total.with_prelabel as f64;
        println!(
            "{name}: {} clicks from scratch, {} with pre-labeling: {saved:+} ({:.0} % saved); {} regions kept, {} deleted, {} drawn",
            total.from_scratch,
            total.with_prelabel,
            100.0 * saved / total.from_scratch as f64,
            total.kept,
            total.deleted,
            total.drawn
        );
    }
}
