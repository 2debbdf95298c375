use super::inference::InferenceArgs;
use super::progress;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::Dataset;
use psvmark::assets::default_model_path;
use psvmark::model::infer::Predictor;
use psvmark::model::weights::CheckpointInfo;
use psvmark::model::predict_folder::predict_images;
use std::path::{Path, PathBuf};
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
    inference: InferenceArgs,
    /// Override the model's input scale (images at another cm per pixel than 1)
    #[arg(long)]
    input_scale: Option<f64>,
}

pub fn run(args: InferArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.unwrap_or_else(default_model_path);
    let loaded = args.inference.load(&model)?;
    let dataset = Dataset::open(&args.images)?;
    anyhow::ensure!(!dataset.images.is_empty(), "{}: no images (jpg or png) found", args.images.display());
    let images: Vec<(String, PathBuf)> = dataset.images.into_iter().collect();
    let predictor = at_input_scale(loaded, args.input_scale, &images[0].1)?;
    let classes = ClassTable::for_dataset(&args.images)?;
    let overlays = args.overlay.then(|| args.out.join("overlays"));
    let bar = progress::bar(images.len(), "inferring");
    let outcome = predict_images(&predictor, &images, &args.out, overlays.as_deref(), &classes, &mut |_| {
        bar.inc(1);
        true
    })?;
    bar.finish_and_clear();
    println!("wrote {} masks to {}", outcome.written, args.out.display());
    Ok(progress::finish_batch(&outcome.skipped))
}

/// The loaded model set to run on images like `first_image`: at `input_scale` when given,
/// else at its own, with a note of the scale that would suit images that are not PSV-sized.
pub(super) fn at_input_scale((predictor, info): (Predictor, CheckpointInfo), input_scale: Option<f64>, first_image: &Path) -> anyhow::Result<Predictor> {
    if let Some(scale) = input_scale {
        return predictor.with_input_scale(scale);
    }
    if let Some(hint) = input_scale_hint(first_image, info.config.input_scale) {
        eprintln!("{hint}");
    }
    Ok(predictor)
}

/// PSV images (SPEC §2) are 1000 x 1000 px at 1 cm per pixel: the models learn that ground
/// resolution.
const PSV_IMAGE_SIDE: u32 = 1000;

/// A note for images of another size than a PSV image: the input scale at which the model
/// would see them at its own ground resolution, if they show the usual ~10 x 10 m.
fn input_scale_hint(image: &Path, model_scale: f64) -> Option<String> {
    let (width, height) = image::image_dimensions(image).ok()?;
    let side = width.max(height);
    (side != PSV_IMAGE_SIDE).then(|| {
        let matching = model_scale * PSV_IMAGE_SIDE as f64 / side as f64;
        format!(
            "note: {} is {width} x {height}, not the 1000 x 1000 of a PSV image (1 cm per pixel); \
             if it shows the same ground around the car, try --input-scale {matching:.2} (the model runs at {model_scale})",
            image.display()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_of_another_size_get_the_matching_input_scale() {
        let dir = tempfile::tempdir().unwrap();
        let small = dir.path().join("small.png");
        image::RgbImage::new(480, 600).save(&small).unwrap();
        let hint = input_scale_hint(&small, 0.5).unwrap();
        assert!(hint.contains("480 x 600") && hint.contains("--input-scale 0.83"), "{hint}");
        let psv = dir.path().join("psv.png");
        image::RgbImage::new(1000, 1000).save(&psv).unwrap();
        assert_eq!(input_scale_hint(&psv, 0.5), None);
    }
}
