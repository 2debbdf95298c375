use super::progress;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::Dataset;
use psvmark::model::predict_folder::{default_model_path, predict_images};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct InferArgs {
    /// Model checkpoint (.safetensors); default: the bundled assets/models/default.safetensors
    #[arg(long)]
    model: Option<PathBuf>,
    /// A dataset folder or a folder of images
    #[arg(long)]
    images: PathBuf,
    /// Output folder for index-mask PNGs (<stem>.png)
    #[arg(long)]
    out: PathBuf,
    /// Also write colour overlays to <out>/overlays/
    #[arg(long)]
    overlay: bool,
    #[command(flatten)]
    inference: super::inference::InferenceArgs,
    /// Override the model's input scale (images at another cm per pixel than 1)
    #[arg(long)]
    input_scale: Option<f64>,
}

pub fn run(args: InferArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.unwrap_or_else(default_model_path);
    let (mut predictor, _) = args.inference.load(&model)?;
    if let Some(scale) = args.input_scale {
        predictor = predictor.with_input_scale(scale)?;
    }
    let dataset = Dataset::open(&args.images)?;
    anyhow::ensure!(!dataset.images.is_empty(), "{}: no images (jpg or png) found", args.images.display());
    let images: Vec<(String, PathBuf)> = dataset.images.into_iter().collect();
    let classes = ClassTable::for_dataset(&args.images)?;
    let overlays = args.overlay.then(|| args.out.join("overlays"));
    let bar = progress::bar(images.len(), "inferring");
    let done = predict_images(&predictor, &images, &args.out, overlays.as_deref(), &classes, &mut |_| {
        bar.inc(1);
        true
    })?;
    bar.finish_and_clear();
    println!("wrote {done} masks to {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
