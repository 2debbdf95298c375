use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::formats::image_file::{read_rgb, write_rgb};
use psvmark::output_guard::{input_folders, refuse_input_folder};
use psvmark::rig::frames::{find_sequence, stitch_sequence};
use psvmark::rig::{CarFill, Rig, StitchTable, View};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct StitchArgs {
    /// The rig file (psvmark.rig JSON; `psvmark rig import` makes one from OpenCV YAML)
    #[arg(long)]
    rig: PathBuf,
    /// Front camera frame (one PSV image mode)
    #[arg(long, requires_all = ["back", "left", "right"], conflicts_with = "frames")]
    front: Option<PathBuf>,
    #[arg(long)]
    back: Option<PathBuf>,
    #[arg(long)]
    left: Option<PathBuf>,
    #[arg(long)]
    right: Option<PathBuf>,
    /// A sequence: subfolders named as the cameras (front/ back/ left/ right/) with frames
    /// matched by stem, or one folder of <stem>_<camera>.jpg|png; writes <out>/images/
    #[arg(long, required_unless_present = "front")]
    frames: Option<PathBuf>,
    /// Output image (.jpg or .png) for one frame set, or a dataset folder for --frames
    #[arg(long)]
    out: PathBuf,
    /// Output size WIDTHxHEIGHT in pixels, centred on the car; default: the rig's view
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Output scale; default: the rig's view
    #[arg(long)]
    cm_per_px: Option<f64>,
    /// Keep each camera's own brightness and white (no gain balancing in the overlaps)
    #[arg(long)]
    no_balance: bool,
    /// A top-view picture of the car pasted over its footprint (default: black)
    #[arg(long)]
    car: Option<PathBuf>,
}

fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text.split_once('x').ok_or("expected WIDTHxHEIGHT, e.g. 1000x1000")?;
    let parse = |v: &str| v.trim().parse::<u32>().ok().filter(|v| (16..=8192).contains(v)).ok_or(format!("{v} is not a size in 16..8192"));
    Ok((parse(w)?, parse(h)?))
}

pub fn run(args: StitchArgs) -> anyhow::Result<ExitCode> {
    let rig = Rig::load(&args.rig)?;
    let view = output_view(&rig.view, args.size, args.cm_per_px)?;
    let car_picture = args.car.as_deref().map(read_rgb).transpose()?;
    let car = car_picture.as_ref().map_or(CarFill::Black, CarFill::Image);
    let balance = rig.blend.balance && !args.no_balance;
    let started = std::time::Instant::now();
    let table = StitchTable::build(&rig, &view);
    let build_ms = started.elapsed().as_secs_f64() * 1000.0;
    if let Some(dir) = &args.frames {
        let names: Vec<String> = rig.cameras.iter().map(|c| c.name.clone()).collect();
        let sequence = find_sequence(dir, &names)?;
        let mut inputs = input_folders([dir.as_path()]);
        inputs.extend(names.iter().map(|n| dir.join(n)));
        refuse_input_folder(&args.out.join("images"), &inputs)?;
        let bar = progress::bar(sequence.sets.len(), "stitching");
        let outcome = stitch_sequence(&table, &sequence.sets, &args.out, balance, &car, &|| bar.inc(1))?;
        bar.finish_and_clear();
        println!("wrote {} PSV images to {} (table built in {build_ms:.0} ms)", outcome.written, args.out.join("images").display());
        for stem in &sequence.incomplete {
            eprintln!("skipped {stem}");
        }
        let mut code = progress::finish_batch(&outcome.skipped);
        if !sequence.incomplete.is_empty() {
            eprintln!("{} frame set(s) lack a camera and were skipped", sequence.incomplete.len());
            code = ExitCode::FAILURE;
        }
        return Ok(code);
    }
    let mut frames = Vec::new();
    for camera in &rig.cameras {
        let path = match camera.name.as_str() {
            "front" => &args.front,
            "back" => &args.back,
            "left" => &args.left,
            "right" => &args.right,
            other => anyhow::bail!("{}: camera {other:?} has no frame option (--front/--back/--left/--right); use --frames with a {other}/ folder", args.rig.display()),
        };
        let path = path.as_ref().with_context(|| format!("no --{} frame given", camera.name))?;
        frames.push(read_rgb(path)?);
    }
    let refs: Vec<&image::RgbImage> = frames.iter().collect();
    let stitched = table.stitch_frames(&refs, balance, &car).map_err(|problem| anyhow::anyhow!("{problem}"))?;
    write_rgb(&args.out, &stitched.image)?;
    println!("wrote {} ({}x{}, table built in {build_ms:.0} ms)", args.out.display(), view.width_px, view.height_px);
    let before = table.overlap_difference(&refs, &psvmark::rig::stitch::unit_gains(refs.len()));
    if let (Some(before), Some(after)) = (before, table.overlap_difference(&refs, &stitched.gains)) {
        let gains: Vec<String> = rig.cameras.iter().zip(&stitched.gains).map(|(c, g)| format!("{} {:.2}/{:.2}/{:.2}", c.name, g[0], g[1], g[2])).collect();
        println!("overlap mean absolute difference: {before:.1} without balancing, {after:.1} with (gains R/G/B: {})", gains.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}

fn output_view(view: &View, size: Option<(u32, u32)>, cm_per_px: Option<f64>) -> anyhow::Result<View> {
    let (w, h) = size.unwrap_or((view.width_px, view.height_px));
    let scale = cm_per_px.unwrap_or(view.cm_per_px);
    anyhow::ensure!(scale.is_finite() && scale > 0.0, "--cm-per-px must be a positive number");
    Ok(view.resized(w, h, scale))
}
