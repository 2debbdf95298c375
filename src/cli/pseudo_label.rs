use super::infer::{ScaleArgs, at_ground_scale};
use super::inference::InferenceArgs;
use super::progress;
use clap::Args;
use psvmark::assets::default_model_path;
use psvmark::dataset::{Dataset, MaskFolder};
use psvmark::model::pseudo_label::{KeepRule, write_pseudo_dataset};
use psvmark::output_guard::{input_folders, refuse_input_folder};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct PseudoLabelArgs {
    /// Checkpoint to pseudo-label with (default: the bundled default model)
    #[arg(long)]
    model: Option<PathBuf>,
    /// Unlabelled images: a folder of images, or a dataset folder (its dataset.json's image folder and ground scale apply)
    #[arg(long)]
    images: PathBuf,
    /// The pseudo-label dataset to write: dataset.json naming the images, pseudo/<stem>.png, splits (all train)
    #[arg(long)]
    out: PathBuf,
    /// A background pixel keeps its class when its probability (flip-averaged) is at least this; the rest trains nothing
    #[arg(long, default_value_t = KeepRule::default().min_probability)]
    min_probability: f32,
    /// A marking pixel keeps its class at this probability or more
    #[arg(long, default_value_t = KeepRule::default().min_marking_probability)]
    min_marking_probability: f32,
    /// Background this many pixels from a predicted marking is unsure (the marks' edges)
    #[arg(long, default_value_t = KeepRule::default().unsure_band_px)]
    unsure_band: u8,
    /// Leave out the images this dataset labels (a validation set), by stem (repeatable)
    #[arg(long, value_name = "DATASET")]
    except: Vec<PathBuf>,
    #[command(flatten)]
    inference: InferenceArgs,
    #[command(flatten)]
    scale: ScaleArgs,
}

pub fn run(args: PseudoLabelArgs) -> anyhow::Result<ExitCode> {
    refuse_input_folder(&args.out, &input_folders([args.images.as_path()]))?;
    let model = args.model.unwrap_or_else(default_model_path);
    let loaded = args.inference.load(&model)?;
    let dataset = Dataset::open(&args.images)?;
    let mut left_out = BTreeSet::new();
    for except in &args.except {
        left_out.extend(MaskFolder::open(except)?.files.into_keys());
    }
    let images: Vec<(String, PathBuf)> = dataset.images.clone().into_iter().filter(|(stem, _)| !left_out.contains(stem)).collect();
    anyhow::ensure!(!images.is_empty(), "{}: no images to pseudo-label (jpg or png), after leaving out {} labelled ones", args.images.display(), left_out.len());
    let scale = dataset.ground_scale(args.scale.cm_per_px, &images[0].1)?;
    let predictor = at_ground_scale(loaded, args.scale.input_scale, scale)?;
    let bar = progress::bar(images.len(), "pseudo-labelling");
    let rule = KeepRule { min_probability: args.min_probability, min_marking_probability: args.min_marking_probability, unsure_band_px: args.unsure_band };
    let made = write_pseudo_dataset(&predictor, &images, &dataset.images_dir, scale.cm_per_px, &args.out, &rule, &mut |_, _| bar.inc(1))?;
    bar.finish_and_clear();
    let mean = made.kept.iter().map(|(_, share)| share).sum::<f64>() / made.kept.len() as f64;
    let least = made.kept.iter().min_by(|a, b| a.1.total_cmp(&b.1)).expect("at least one image");
    println!(
        "pseudo-labelled {} images into {} ({} left out): {:.1} % of the pixels kept at probability >= {} (markings >= {}) (least: {} with {:.1} %)",
        made.kept.len(),
        args.out.display(),
        left_out.len(),
        100.0 * mean,
        args.min_probability,
        args.min_marking_probability,
        least.0,
        100.0 * least.1
    );
    Ok(ExitCode::SUCCESS)
}
