use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::model::calibrate::{calibrate, default_offsets};
use psvmark::model::data::DatasetSamples;
use psvmark::model::predict_folder::default_model_path;
use psvmark::model::train::SampleSource;
use psvmark::model::weights::{load_checkpoint, save_checkpoint};
use psvmark::report::percent;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct CalibrateArgs {
    /// Model checkpoint (.safetensors); default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// Labelled dataset folder
    #[arg(long)]
    data: PathBuf,
    /// Split to calibrate on (not the one you report on)
    #[arg(long, default_value = "val")]
    split: String,
    /// Calibrated checkpoint to write (may be --model itself; written atomically)
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    inference: super::inference::InferenceArgs,
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    let model_path = args.model.clone().unwrap_or_else(default_model_path);
    let device = args.inference.backend.device();
    let (model, info) = load_checkpoint(&model_path, &device)?;
    let classes = ClassTable::for_dataset(&args.data)?;
    let samples = DatasetSamples::split(&args.data, &args.split, &classes)?;
    anyhow::ensure!(!samples.is_empty(), "{}: the {} split has no labelled images", args.data.display(), args.split);
    let bar = progress::bar(samples.len(), "calibrating");
    let (calibrated, info, calibration) = calibrate(model, &info, &samples, &default_offsets(), args.inference.mirror_averaging(), &device, &mut || bar.inc(1))
        .with_context(|| format!("calibrating {} on {}", model_path.display(), args.data.display()))?;
    bar.finish_and_clear();

    println!("background-logit offset on {} {} images:\n", samples.len(), args.split);
    println!("| offset | pacc | mIoU |\n|---:|---:|---:|");
    for (index, score) in calibration.scores.iter().enumerate() {
        let mark = if index == calibration.chosen { " <- chosen" } else { "" };
        println!("| {:+.2} | {} | {} |{mark}", score.offset, percent(score.matrix.pixel_accuracy()), percent(score.matrix.miou()));
    }
    save_checkpoint(&args.out, &calibrated, &info)?;
    println!(
        "\nwrote {} (background offset {:+.2}: {} mIoU {} % -> {} %)",
        args.out.display(),
        calibration.chosen().offset,
        args.split,
        percent(calibration.uncalibrated().matrix.miou()),
        percent(calibration.chosen().matrix.miou())
    );
    Ok(ExitCode::SUCCESS)
}
