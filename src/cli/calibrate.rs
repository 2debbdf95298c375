use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::model::calibrate::{CALIBRATION_PASSES, calibrate, default_offsets};
use psvmark::model::data::DatasetSamples;
use psvmark::assets::default_model_path;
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
    /// Split to calibrate on: train, val, test or all (not the one you report on)
    #[arg(long, default_value = "val")]
    split: String,
    /// Calibrated checkpoint to write (may be --model itself; written atomically)
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    inference: super::inference::InferenceArgs,
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    // Found now rather than when the checkpoint is written, after the whole sweep.
    anyhow::ensure!(!args.out.is_dir(), "{}: is a folder; --out names the checkpoint file to write", args.out.display());
    // The sweep scores logit offsets on the flip-averaged logits at the input scale alone.
    let why = "fits the logit offsets of the flip-averaged logits at the input scale";
    anyhow::ensure!(!args.inference.align_rows, "--align-rows: calibrate {why}; it runs without --align-rows");
    args.inference.refuse_pixel_mask_options("calibrate", why)?;
    let model_path = args.model.clone().unwrap_or_else(default_model_path);
    let device = args.inference.backend.device();
    let (model, info) = load_checkpoint(&model_path, &device)?;
    let classes = ClassTable::for_dataset(&args.data)?;
    let samples = DatasetSamples::split(&args.data, &args.split, &classes)?;
    anyhow::ensure!(!samples.is_empty(), "{}: the {} split has no labelled images", args.data.display(), args.split);
    let bar = progress::bar(CALIBRATION_PASSES * samples.len(), "calibrating");
    let (calibrated, info, calibration) = calibrate(model, &info, &samples, &default_offsets(), args.inference.flip_averaging(), &device, &mut || bar.inc(1))
        .with_context(|| format!("calibrating {} on {}", model_path.display(), args.data.display()))?;
    bar.finish_and_clear();

    println!("logit offsets on {} {} images (the background stays at 0):\n", samples.len(), args.split);
    println!("| class | best offset | {} mIoU with it alone |\n|---|---:|---:|", args.split);
    println!("| (none) | | {} |", percent(calibration.uncalibrated().matrix.miou()));
    for (class, &index) in calibration.best_per_class.iter().enumerate().skip(1) {
        let score = &calibration.sweep[index];
        println!("| {} | {:+.2} | {} |", classes.name(class as u8), score.offsets[class], percent(score.matrix.miou()));
    }
    println!("| all together | | {} |", percent(calibration.combined.matrix.miou()));
    save_checkpoint(&args.out, &calibrated, &info)?;
    let chosen: Vec<String> = calibration.chosen().offsets.iter().map(|offset| format!("{offset:+.2}")).collect();
    println!(
        "\nwrote {} (offsets {}: {} mIoU {} % -> {} %)",
        args.out.display(),
        chosen.join(" "),
        args.split,
        percent(calibration.uncalibrated().matrix.miou()),
        percent(calibration.chosen().matrix.miou())
    );
    Ok(ExitCode::SUCCESS)
}
