use clap::Args;
use psvmark::ClassTable;
use psvmark::convert::{self, SourceFormat, TargetFormat};
use psvmark::geometry::polygonize::PolygonizeOptions;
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
    /// Source folder: a dataset folder (psvmark), .json files beside their images (labelme), <stem>.png masks (masks)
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
}

pub fn run(args: ConvertArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.tolerance.is_finite() && args.tolerance >= 0.0, "--tolerance must be a number of pixels >= 0, not {}", args.tolerance);
    let classes = ClassTable::for_dataset(&args.input)?;
    let options = PolygonizeOptions { tolerance: args.tolerance, min_area: args.min_area };
    let items = convert::read_source(args.from, &args.input, &classes, &options)?;
    let written = convert::write_target(args.to, &items, &args.out, &classes)?;
    println!("converted {} images from {:?} to {:?}: {} file(s) in {}", items.len(), args.from, args.to, written, args.out.display());
    Ok(ExitCode::SUCCESS)
}
