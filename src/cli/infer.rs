use super::inference::InferenceArgs;
use super::progress;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::Dataset;
use psvmark::assets::default_model_path;
use psvmark::model::infer::Predictor;
use psvmark::model::weights::CheckpointInfo;
use psvmark::model::predict_folder::{BatchExtras, predict_images};
use psvmark::ground_scale::{GroundScale, ScaleSource, check_cm_per_px};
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
    /// Also score each image's uncertainty and write them to this CSV, most uncertain
    /// first: the order to label them in
    #[arg(long)]
    uncertainty: Option<PathBuf>,
    /// Also write the pixels the model is sure of (index masks: a marking class whose
    /// logit leads the background's by 2 or more, else 0) to this folder, <stem>.png, for
    /// `convert --labeling-rule --sure`, which then leaves out the regions they do not back
    #[arg(long)]
    sure: Option<PathBuf>,
    #[command(flatten)]
    inference: InferenceArgs,
    #[command(flatten)]
    scale: ScaleArgs,
}

#[derive(Args)]
pub struct ScaleArgs {
    /// Ground size of a pixel in cm (default: the dataset's dataset.json, else estimated: 10 m over the image's longer side)
    #[arg(long, value_parser = cm_per_px_arg)]
    pub cm_per_px: Option<f64>,
    /// Run the model at this input scale instead of the one the ground scale calls for
    #[arg(long)]
    pub input_scale: Option<f64>,
}

pub fn run(args: InferArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.unwrap_or_else(default_model_path);
    let loaded = args.inference.load(&model)?;
    let dataset = Dataset::open(&args.images)?;
    anyhow::ensure!(!dataset.images.is_empty(), "{}: no images (jpg or png) found", args.images.display());
    let images: Vec<(String, PathBuf)> = dataset.images.clone().into_iter().collect();
    let scale = dataset.ground_scale(args.scale.cm_per_px, &images[0].1)?;
    let predictor = at_ground_scale(loaded, args.scale.input_scale, scale)?;
    let classes = ClassTable::for_dataset(&args.images)?;
    let overlays = args.overlay.then(|| args.out.join("overlays"));
    let bar = progress::bar(images.len(), "inferring");
    let extras = BatchExtras { overlays: overlays.as_deref(), sure: args.sure.as_deref(), uncertainty: args.uncertainty.is_some() };
    let outcome = predict_images(&predictor, &images, &args.out, extras, &classes, &mut |_| {
        bar.inc(1);
        true
    })?;
    bar.finish_and_clear();
    println!("wrote {} masks to {}", outcome.written, args.out.display());
    if let Some(path) = &args.uncertainty {
        let mut scores = outcome.uncertainty.clone();
        scores.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
        let csv: String = std::iter::once("image,uncertainty\n".to_string()).chain(scores.iter().map(|(stem, score)| format!("{stem},{score:.4}\n"))).collect();
        psvmark::atomic::write_atomic(path, csv.as_bytes())?;
        println!("wrote the uncertainty of {} images to {}, most uncertain first", scores.len(), path.display());
    }
    Ok(progress::finish_batch(&outcome.skipped))
}

/// The loaded model set to run on images of `scale`: at `input_scale` when given, else at
/// the input scale that shows it the ground at the resolution it learnt. Says so on stderr
/// when that differs from the model's own input scale or when the scale is a guess.
pub(super) fn at_ground_scale((predictor, info): (Predictor, CheckpointInfo), input_scale: Option<f64>, scale: GroundScale) -> anyhow::Result<Predictor> {
    if let Some(input_scale) = input_scale {
        return predictor.with_input_scale(input_scale);
    }
    let model_scale = info.config.input_scale;
    let matching = scale.input_scale(&info.config);
    if scale.source == ScaleSource::Estimated || (matching - model_scale).abs() > 1e-9 {
        let learnt = info.config.ground_cm_per_px();
        eprintln!("ground scale: {scale}; the model runs at input scale {matching:.3} (it learnt {learnt:.3} cm per pixel at {model_scale})");
    }
    predictor.with_input_scale(matching)
}

/// `--cm-per-px`: a ground scale a top view can have.
pub(super) fn cm_per_px_arg(text: &str) -> Result<f64, String> {
    let value: f64 = text.parse().map_err(|_| format!("`{text}` is not a number"))?;
    check_cm_per_px(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_argument_takes_top_view_scales_only() {
        assert_eq!(cm_per_px_arg("1.667"), Ok(1.667));
        assert!(cm_per_px_arg("x").unwrap_err().contains("not a number"));
        assert!(cm_per_px_arg("0").unwrap_err().contains("outside"));
    }
}
