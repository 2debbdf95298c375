//! `psvmark bench`: times `report` over synthetic 1000x1000 images (labels as polygon
//! JSON, predictions as PNG masks) and the rasterizer alone, runs the Python
//! baseline (`benches/report_baseline.py`) on the same files, and prints images/s
//! and peak memory. Figures only; nothing here asserts a speed.

use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::{MaskFolder, MaskKind};
use psvmark::formats::label_file::LabelFile;
use psvmark::formats::mask_png::write_mask;
use psvmark::ground_scale::GroundScale;
use psvmark::layout::{LayoutOptions, extract_layout};
use psvmark::model::short_lanes::{drop_short_lane_pieces, lane_minimums_px, principal_extent};
use psvmark::report::{self, ReportOptions};
use psvmark::synth::dataset::{render_labelled, scene_seed};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub struct BenchArgs {
    /// Number of distinct synthetic images
    #[arg(long, default_value_t = 200)]
    images: usize,
    /// Image size
    #[arg(long, default_value_t = 1000)]
    size: u32,
    /// Also score the set this many times over (hard links), to show memory does not grow
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Where to write the benchmark data (default: a temp folder, removed afterwards)
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// Python interpreter for the baseline (needs numpy and pillow); "none" skips it
    #[arg(long, default_value = "python3")]
    python: String,
}

pub fn run(args: BenchArgs) -> anyhow::Result<ExitCode> {
    let temp = tempfile::tempdir()?;
    let root = args.work_dir.clone().unwrap_or_else(|| temp.path().to_path_buf());
    let classes = ClassTable::default();
    let (labels_dir, pred_dir) = (root.join("labels"), root.join("pred"));
    let labels = write_bench_data(&labels_dir, &pred_dir, args.images, args.size, &classes)?;

    let threads = rayon::current_num_threads();
    println!("psvmark bench: {} images of {}x{}, {threads} threads", args.images, args.size, args.size);

    let start = Instant::now();
    let masks: Vec<_> = labels.par_iter().map(|l| l.to_mask(&classes)).collect();
    let raster_rate = labels.len() as f64 / start.elapsed().as_secs_f64();
    let regions: usize = labels.iter().map(|l| l.regions.len()).sum();
    println!("rasterizer: {raster_rate:.0} images/s ({regions} polygons, {:.1} per image)", regions as f64 / labels.len() as f64);
    time_layout(&masks, &classes);
    time_short_lane_pieces(&masks, &classes);
    drop(masks);
    drop(labels);

    let (rate, peak) = time_report(&labels_dir, &pred_dir, &classes)?;
    println!("report ({} images): {rate:.0} images/s, peak memory {}", args.images, peak.map_or("n/a".into(), |kb| format!("{:.0} MB", kb as f64 / 1024.0)));

    if args.repeat > 1 {
        let (big_labels, big_pred) = (root.join("labels_x"), root.join("pred_x"));
        replicate(&labels_dir, &big_labels, "json", args.repeat)?;
        replicate(&pred_dir, &big_pred, "png", args.repeat)?;
        let (rate, peak) = time_report(&big_labels, &big_pred, &classes)?;
        println!(
            "report ({} images): {rate:.0} images/s, peak memory {}",
            args.images * args.repeat,
            peak.map_or("n/a".into(), |kb| format!("{:.0} MB", kb as f64 / 1024.0))
        );
    }

    if args.python != "none" {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/report_baseline.py");
        let output = std::process::Command::new(&args.python).arg(&script).arg(&labels_dir).arg(&pred_dir).output();
        match output {
            Ok(out) if out.status.success() => {
                let line: serde_json::Value = serde_json::from_slice(&out.stdout).context("baseline output")?;
                let baseline = line["images_per_second"].as_f64().unwrap_or(f64::NAN);
                println!("python baseline (PIL + numpy bincount, 1 process): {baseline:.1} images/s");
                println!("speed-up over the baseline: {:.1}x", rate / baseline);
            }
            Ok(out) => println!("python baseline failed: {}", String::from_utf8_lossy(&out.stderr).trim()),
            Err(e) => println!("python baseline not run ({}: {e})", args.python),
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Synthetic labels and imperfect predictions: polygons jittered by a few pixels,
/// some regions dropped, as a real model's output would be.
fn write_bench_data(labels_dir: &Path, pred_dir: &Path, count: usize, size: u32, classes: &ClassTable) -> anyhow::Result<Vec<LabelFile>> {
    std::fs::create_dir_all(labels_dir)?;
    std::fs::create_dir_all(pred_dir)?;
    let bar = progress::bar(count, "preparing");
    let labels = (0..count)
        .into_par_iter()
        .map(|i| {
            let (_, labels) = render_labelled(7, i, size, classes);
            let stem = format!("bench_{i:05}");
            labels.save(&labels_dir.join(format!("{stem}.json")))?;
            write_mask(&pred_dir.join(format!("{stem}.png")), &jittered(&labels, i as u64).to_mask(classes))?;
            bar.inc(1);
            Ok(labels)
        })
        .collect::<psvmark::Result<Vec<_>>>()?;
    bar.finish_and_clear();
    Ok(labels)
}

fn jittered(labels: &LabelFile, seed: u64) -> LabelFile {
    let mut pred = labels.clone();
    let mut k = 0;
    let mut noise = |scale: f64| {
        k += 1;
        (scene_seed(seed, k) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 * scale - scale
    };
    pred.regions.retain(|_| noise(1.0) > -0.8);
    for region in &mut pred.regions {
        for p in &mut region.points {
            p[0] += noise(3.0);
            p[1] += noise(3.0);
        }
    }
    pred
}

/// Times the pixel mask's short-lane rule on the label masks, one image at a time, against
/// the same rule over imageproc's `connected_components`.
fn time_short_lane_pieces(masks: &[image::GrayImage], classes: &ClassTable) {
    let per_image_ms = |run: &dyn Fn(&image::GrayImage) -> image::GrayImage| {
        let start = Instant::now();
        let dropped: usize = masks.iter().map(|mask| run(mask).pixels().zip(mask.pixels()).filter(|(after, before)| after != before).count()).sum();
        (start.elapsed().as_secs_f64() * 1000.0 / masks.len().max(1) as f64, dropped)
    };
    let minimums = |mask: &image::GrayImage| lane_minimums_px(classes, GroundScale::estimate(mask.width(), mask.height()).cm_per_px);
    let (ours, dropped) = per_image_ms(&|mask| drop_short_lane_pieces(mask, &minimums(mask)));
    let (peer, peer_dropped) = per_image_ms(&|mask| short_lane_pieces_by_imageproc(mask, &minimums(mask)));
    assert_eq!(dropped, peer_dropped, "both ways drop the same pixels");
    println!("short lane pieces (pixel mask rule, 1 thread): {ours:.1} ms per image, imageproc connected_components {peer:.1} ms ({:.1}x; {dropped} pixels dropped)", peer / ours.max(1e-9));
}

/// [`drop_short_lane_pieces`] over imageproc's labelling (pixels of one value joined, so one
/// pass labels every class's pieces), the peer it is timed against.
fn short_lane_pieces_by_imageproc(mask: &image::GrayImage, minimums: &[(u8, f64)]) -> image::GrayImage {
    use imageproc::region_labelling::{Connectivity, connected_components};
    let labels = connected_components(mask, Connectivity::Eight, image::Luma([0u8]));
    let mut pieces: std::collections::HashMap<u32, (f64, Vec<usize>)> = std::collections::HashMap::new();
    for (index, (label, pixel)) in labels.pixels().zip(mask.pixels()).enumerate() {
        if let Some(&(_, min_length_px)) = minimums.iter().find(|(class, _)| *class == pixel[0]) {
            pieces.entry(label[0]).or_insert_with(|| (min_length_px, Vec::new())).1.push(index);
        }
    }
    let mut out = mask.clone();
    for (_, piece) in pieces.values().filter(|(min_length_px, piece)| principal_extent(piece, mask.width() as usize) < *min_length_px) {
        for &index in piece {
            out.as_mut()[index] = 0;
        }
    }
    out
}

/// Times `layout`'s slot and lane extraction on the label masks, one image at a time.
fn time_layout(masks: &[image::GrayImage], classes: &ClassTable) {
    let start = Instant::now();
    let (mut slots, mut lanes) = (0, 0);
    for mask in masks {
        let layout = extract_layout(mask, classes, GroundScale::estimate(mask.width(), mask.height()).cm_per_px, &LayoutOptions::default());
        slots += layout.slots.len();
        lanes += layout.lanes.len();
    }
    let ms = start.elapsed().as_secs_f64() * 1000.0 / masks.len().max(1) as f64;
    println!("layout (slots and lanes from a mask, 1 thread): {ms:.0} ms per image ({slots} slots, {lanes} lanes)");
}

fn replicate(from: &Path, to: &Path, ext: &str, times: usize) -> anyhow::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let path = entry?.path();
        let stem = path.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        for copy in 0..times {
            let target = to.join(format!("{stem}_{copy}.{ext}"));
            if std::fs::hard_link(&path, &target).is_err() {
                std::fs::copy(&path, &target)?;
            }
        }
    }
    Ok(())
}

/// Runs the same scoring as `psvmark report`; returns images/s and the peak RSS (kB)
/// reached during it (the peak is reset first, on Linux).
fn time_report(labels_dir: &Path, pred_dir: &Path, classes: &ClassTable) -> anyhow::Result<(f64, Option<u64>)> {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    let labels = MaskFolder::open_as(labels_dir, MaskKind::Polygons)?;
    let predictions = MaskFolder::open_as(pred_dir, MaskKind::IndexMasks)?;
    let start = Instant::now();
    let report = report::evaluate(&labels, &predictions, classes, &ReportOptions::default(), &|| {})?;
    let rate = report.summary.images as f64 / start.elapsed().as_secs_f64();
    let json = report.to_json();
    std::hint::black_box(json);
    Ok((rate, peak_rss_kb()))
}

fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}
