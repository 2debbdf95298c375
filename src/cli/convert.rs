use clap::{Args, ValueEnum};
use psvmark::ClassTable;
use psvmark::convert::{self, LabelledImage, MaskTracing, SourceFormat, TargetFormat};
use psvmark::geometry::polygonize::PolygonizeOptions;
use psvmark::output_guard::{input_folders, refuse_input_folder};
use psvmark::prelabel::PrelabelOptions;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct ConvertArgs {
    /// Source format
    #[arg(long, value_enum)]
    from: SourceFormat,
    /// Target format
    #[arg(long, value_enum)]
    to: TargetFormat,
    /// Source folder: a dataset folder (psvmark), .json files beside their images (labelme), <stem>.png masks (masks), ps2.0 .mat or .json slot files (ps2), the .json files `psvmark layout` wrote (layout)
    #[arg(long = "in")]
    input: PathBuf,
    /// Output folder
    #[arg(long)]
    out: PathBuf,
    /// Simplification tolerance in pixels when tracing masks into polygons
    #[arg(long, default_value_t = PolygonizeOptions::default().tolerance)]
    tolerance: f64,
    /// Drop mask regions smaller than this many pixels
    #[arg(long, default_value_t = 1)]
    min_area: u64,
    /// Trace masks by the labeling rule, as pre-labeling does: the dashes of a lane one
    /// band over dashes and gaps, slot markings one region per painted stroke (separator,
    /// T bar, L). Without it every connected area is one region, exactly the mask's pixels
    #[arg(long)]
    labeling_rule: bool,
    /// With --labeling-rule: leave out the regions under 5 % sure pixels of their class,
    /// as the app's pre-labels do; DIR holds the sure masks `infer --sure DIR` wrote
    #[arg(long, value_name = "DIR", requires = "labeling_rule")]
    sure: Option<PathBuf>,
    /// Also read label files' images from this folder, though it lies outside the dataset
    /// (repeatable); without it an image path leading out of the dataset is refused
    #[arg(long = "allow-images-in", value_name = "DIR")]
    image_folders: Vec<PathBuf>,
}

pub fn run(args: ConvertArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.tolerance.is_finite() && args.tolerance >= 0.0, "--tolerance must be a number of pixels >= 0, not {}", args.tolerance);
    let inputs = input_folders([args.input.as_path()]);
    if args.from.holds_slots() || args.to.holds_slots() {
        anyhow::ensure!(
            args.from.holds_slots() && args.to.holds_slots(),
            "--from {} --to {}: parking slots (ps2, layout) convert only to ps2, and regions only to region formats",
            value_name(&args.from),
            value_name(&args.to)
        );
        refuse_input_folder(&args.out, &inputs)?;
        let items = convert::read_slots(args.from, &args.input)?;
        let written = convert::write_slots(&items, &args.out)?;
        let (marks, slots) = items.iter().fold((0, 0), |(m, s), item| (m + item.labels.marks.len(), s + item.labels.slots.len()));
        println!("converted {} images from {} to ps2: {slots} slots, {marks} marking points, {written} file(s) in {}", items.len(), value_name(&args.from), args.out.display());
        return Ok(ExitCode::SUCCESS);
    }
    let classes = ClassTable::for_dataset(&args.input)?;
    anyhow::ensure!(!args.labeling_rule || args.from == SourceFormat::Masks, "--labeling-rule traces masks: use it with --from masks");
    let polygonize = PolygonizeOptions { tolerance: args.tolerance, min_area: args.min_area };
    let tracing = if args.labeling_rule {
        MaskTracing::LabelingRule { options: PrelabelOptions { polygonize, min_region_px: args.min_area, ..PrelabelOptions::default() }, sure: args.sure.clone() }
    } else {
        MaskTracing::Outlines(polygonize)
    };
    for folder in convert::output_folders(args.to, &args.out) {
        refuse_input_folder(&folder, &inputs)?;
    }
    let items = convert::read_source(args.from, &args.input, &classes, &tracing, &args.image_folders)?;
    let without_image: Vec<&LabelledImage> = items.iter().filter(|item| item.image.is_none()).collect();
    if let Some(first) = without_image.first() {
        eprintln!(
            "note: {} of {} label files name an image that is not there (first: {} names `{}`); it is not copied{}",
            without_image.len(),
            items.len(),
            first.source.display(),
            first.labels.image,
            if args.to == TargetFormat::Overlay { " and the labels are drawn on black" } else { "" }
        );
    }
    let written = convert::write_target(args.to, &items, &args.out, &classes)?;
    println!("converted {} images from {} to {}: {} file(s) in {}", items.len(), value_name(&args.from), value_name(&args.to), written, args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// A format as the command line spells it (`labelme`, not `Labelme`).
fn value_name(value: &impl ValueEnum) -> String {
    value.to_possible_value().map_or_else(String::new, |possible| possible.get_name().to_string())
}
