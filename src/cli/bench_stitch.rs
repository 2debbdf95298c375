//! `psvmark bench-stitch`: times building the stitch table and stitching one frame set of
//! the real four-camera rig (`shared/data/fisheye-rig`) at 1200x1600 and 1000x1000, and
//! runs the same job with OpenCV in Python (`benches/stitch_opencv.py`) in the same run.
//! Figures only; nothing here asserts a speed.

use anyhow::Context;
use clap::Args;
use psvmark::formats::image_file::read_rgb;
use psvmark::rig::import::{CAMERA_NAMES, SURROUND_VIEW_LAYOUT, import_opencv_rig};
use psvmark::rig::stitch::unit_gains;
use psvmark::rig::{CarFill, StitchTable};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub struct BenchStitchArgs {
    /// The rig folder: yaml/{front,back,left,right}.yaml and images/{front,back,left,right}.png
    #[arg(long, default_value = "../shared/data/fisheye-rig")]
    rig_dir: PathBuf,
    /// Stitches timed per size (the median is printed)
    #[arg(long, default_value_t = 10)]
    repeats: usize,
    /// Python interpreter for the OpenCV peer (needs opencv-python and numpy); "none" skips it
    #[arg(long, default_value = "python3")]
    python: String,
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

pub fn run(args: BenchStitchArgs) -> anyhow::Result<ExitCode> {
    let (yaml, images) = (args.rig_dir.join("yaml"), args.rig_dir.join("images"));
    let rig = import_opencv_rig(&yaml, &SURROUND_VIEW_LAYOUT).with_context(|| format!("the rig folder {} (see --rig-dir)", args.rig_dir.display()))?;
    let frames = CAMERA_NAMES.iter().map(|n| read_rgb(&images.join(format!("{n}.png")))).collect::<psvmark::Result<Vec<_>>>()?;
    let refs: Vec<&image::RgbImage> = frames.iter().collect();
    let repeats = args.repeats.max(1);
    println!("psvmark bench-stitch: four {}x{} frames, {} threads, median of {repeats}", frames[0].width(), frames[0].height(), rayon::current_num_threads());
    for (width, height) in [(1200, 1600), (1000, 1000)] {
        let view = rig.view.resized(width, height, rig.view.cm_per_px);
        let start = Instant::now();
        let table = StitchTable::build(&rig, &view);
        let table_ms = start.elapsed().as_secs_f64() * 1e3;
        let time = |balance: bool| {
            median(
                (0..repeats)
                    .map(|_| {
                        let start = Instant::now();
                        let gains = if balance { table.balance_gains(&refs) } else { unit_gains(refs.len()) };
                        std::hint::black_box(table.stitch(&refs, &gains, &CarFill::Black));
                        start.elapsed().as_secs_f64() * 1e3
                    })
                    .collect(),
            )
        };
        let (plain, balanced) = (time(false), time(true));
        println!("{width}x{height}: psvmark table {table_ms:.0} ms, frame {plain:.1} ms ({balanced:.1} ms with gain balancing)");
        if args.python != "none" {
            run_peer(&args.python, &yaml, &images, width, height, repeats, plain, table_ms);
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[allow(clippy::too_many_arguments)]
fn run_peer(python: &str, yaml: &Path, images: &Path, width: u32, height: u32, repeats: usize, frame_ms: f64, table_ms: f64) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/stitch_opencv.py");
    let output = std::process::Command::new(python).arg(&script).arg(yaml).arg(images).arg(width.to_string()).arg(height.to_string()).arg(repeats.to_string()).output();
    match output {
        Ok(out) if out.status.success() => {
            let line = String::from_utf8_lossy(&out.stdout);
            match serde_json::from_str::<serde_json::Value>(line.trim()) {
                Ok(peer) => {
                    let (peer_frame, peer_table) = (peer["frame_ms"].as_f64().unwrap_or(f64::NAN), peer["table_ms"].as_f64().unwrap_or(f64::NAN));
                    println!(
                        "{width}x{height}: OpenCV-Python table {peer_table:.0} ms, frame {peer_frame:.1} ms ({} threads); psvmark is {:.1}x faster per frame, {:.1}x per table",
                        peer["threads"],
                        peer_frame / frame_ms,
                        peer_table / table_ms
                    );
                }
                Err(e) => println!("OpenCV peer printed no result ({e}): {line}"),
            }
        }
        Ok(out) => println!("OpenCV peer failed: {}", String::from_utf8_lossy(&out.stderr).trim()),
        Err(e) => println!("OpenCV peer not run ({python}: {e})"),
    }
}
