use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::assets::default_model_path;
use image::{GrayImage, RgbImage};
use psvmark::dataset::{Dataset, MaskFolder};
use psvmark::formats::image_file::read_rgb;
use psvmark::formats::mask_png::write_png;
use psvmark::formats::overlay::{colorize, overlay};
use psvmark::model::infer::Predictor;
use psvmark::layout::{LayoutOptions, PARKING_SLOT_CLASS, default_cm_per_px, extract_layout};
use psvmark::model::predict_folder::predict_file;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Args)]
pub struct LayoutArgs {
    /// Run the model on these images (a dataset folder or a folder of images)
    #[arg(long, required_unless_present = "masks", conflicts_with = "masks")]
    images: Option<PathBuf>,
    /// Use these masks instead of a model: index-mask PNGs (e.g. from `infer`), polygon label files or a dataset folder
    #[arg(long)]
    masks: Option<PathBuf>,
    /// Model checkpoint (.safetensors) for --images; default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// Output folder: <stem>.json per image (psvmark.layout)
    #[arg(long)]
    out: PathBuf,
    /// Also draw the slots and lanes over each image into <out>/overlays/<stem>.png
    #[arg(long)]
    overlay: bool,
    /// Ground size of a pixel in cm (default: 1000 cm over the image's longer side, as in PSV images)
    #[arg(long, value_parser = positive_finite)]
    cm_per_px: Option<f64>,
    #[command(flatten)]
    inference: super::inference::InferenceArgs,
    /// Override the model's input scale (images at another cm per pixel than 1)
    #[arg(long)]
    input_scale: Option<f64>,
}

fn positive_finite(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{text}` is not a positive number")),
    }
}

pub fn run(args: LayoutArgs) -> anyhow::Result<ExitCode> {
    let (source, items) = match (&args.images, &args.masks) {
        (Some(images), _) => model_source(&args, images)?,
        (None, Some(masks)) => folder_source(masks)?,
        (None, None) => unreachable!("clap requires --images or --masks"),
    };
    let input = args.images.as_ref().or(args.masks.as_ref()).expect("one of them is given");
    anyhow::ensure!(!items.is_empty(), "{}: no images or masks found", input.display());
    let classes = ClassTable::for_dataset(input)?;
    let slot_class = classes
        .index_of(PARKING_SLOT_CLASS)
        .with_context(|| format!("{}: the class table has no {PARKING_SLOT_CLASS}", input.display()))?;
    let overlays = args.overlay.then(|| args.out.join("overlays"));
    let bar = progress::bar(items.len(), "finding slots and lanes");
    let (mut slots, mut lanes) = (0, 0);
    for (stem, image_path) in &items {
        let (mask, image) = source.read(stem, image_path.as_deref(), &classes)?;
        let cm_per_px = args.cm_per_px.unwrap_or_else(|| default_cm_per_px(mask.width(), mask.height()));
        let layout = extract_layout(&mask, &classes, cm_per_px, &LayoutOptions::default());
        let image_name = image_path.as_ref().map_or(String::new(), |p| p.display().to_string());
        layout.save(&args.out.join(format!("{stem}.json")), &image_name, &classes)?;
        if let Some(dir) = &overlays {
            let background = image.unwrap_or_else(|| colorize(&mask, &classes));
            let drawn = overlay(&background, &layout.drawing(slot_class), &classes, 1.0);
            write_png(&dir.join(format!("{stem}.png")), &image::DynamicImage::ImageRgb8(drawn))?;
        }
        slots += layout.slots.len();
        lanes += layout.lanes.len();
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!("{} images: {slots} parking slots and {lanes} lanes, written to {}", items.len(), args.out.display());
    Ok(ExitCode::SUCCESS)
}

/// Each image's stem and, when known, its image file.
type Items = Vec<(String, Option<PathBuf>)>;

/// Where the masks come from: a model run on the images, or a folder of masks.
enum MaskSource {
    Model(Box<Predictor>),
    Folder(MaskFolder),
}

fn model_source(args: &LayoutArgs, images: &Path) -> anyhow::Result<(MaskSource, Items)> {
    let model = args.model.clone().unwrap_or_else(default_model_path);
    let loaded = args.inference.load(&model)?;
    let dataset = Dataset::open(images)?;
    let items: Items = dataset.images.into_iter().map(|(stem, path)| (stem, Some(path))).collect();
    let Some((_, Some(first))) = items.first() else { anyhow::bail!("{}: no images (jpg or png) found", images.display()) };
    let predictor = super::infer::at_input_scale(loaded, args.input_scale, first)?;
    Ok((MaskSource::Model(Box::new(predictor)), items))
}

fn folder_source(masks: &Path) -> anyhow::Result<(MaskSource, Items)> {
    let folder = MaskFolder::open(masks)?;
    let classes = ClassTable::for_dataset(masks)?;
    let items = folder.files.keys().map(|stem| (stem.clone(), folder.image_path(stem, &classes))).collect();
    Ok((MaskSource::Folder(folder), items))
}

impl MaskSource {
    /// The mask of `stem` and, when there is one, its image (for the overlay).
    fn read(&self, stem: &str, image: Option<&Path>, classes: &ClassTable) -> anyhow::Result<(GrayImage, Option<RgbImage>)> {
        match self {
            MaskSource::Model(predictor) => {
                let path = image.expect("every image the model runs on has a path");
                let (image, mask) = predict_file(predictor, path)?;
                Ok((mask, Some(image)))
            }
            MaskSource::Folder(folder) => Ok((folder.load(stem, classes)?, image.map(read_rgb).transpose()?)),
        }
    }
}
