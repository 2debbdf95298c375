use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::assets::default_model_path;
use image::{GrayImage, RgbImage};
use psvmark::dataset::{Dataset, MaskFolder, files_by_stem};
use psvmark::formats::ps2::{PS2_EXTENSIONS, Ps2Labels, SLOTS_DIR, is_ps2_file};
use std::collections::BTreeMap;
use psvmark::formats::mask_png::write_png;
use psvmark::formats::overlay::{colorize, overlay};
use psvmark::model::infer::Predictor;
use psvmark::layout::score::LayoutScore;
use psvmark::dataset_file::DatasetFile;
use psvmark::ground_scale::GroundScale;
use psvmark::layout::{LayoutOptions, PARKING_SLOT_CLASS, SceneLayout, SlotSources, extract_layout};
use psvmark::model::predict_folder::BatchOutcome;
use psvmark::output_guard::{dataset_root, input_folders, refuse_input_folder};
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
    #[command(flatten)]
    scale: super::infer::ScaleArgs,
    #[command(flatten)]
    inference: super::inference::InferenceArgs,
    /// Only the images of this split of a dataset folder (train, val, test or all)
    #[arg(long)]
    split: Option<String>,
    /// Score the slots and lanes against those of these labels: a dataset folder, label files
    /// or masks, or ps2.0 slot files (JSON; a dataset's slots/ folder, as synth writes, gives
    /// the slots and marking points, its labels the lanes)
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Which slot finders run: both (default), or lines / points alone to compare them
    #[arg(long, value_enum, default_value_t = SlotSources::Both)]
    slots: SlotSources,
    /// Write that score as JSON: the counts behind it (slots labelled, found and matched,
    /// entrance errors, lane lengths in cm per class), from which the table is computed
    #[arg(long, requires = "truth")]
    score_out: Option<PathBuf>,
}

pub fn run(args: LayoutArgs) -> anyhow::Result<ExitCode> {
    let (source, mut items) = match (&args.images, &args.masks) {
        (Some(images), _) => model_source(&args, images)?,
        (None, Some(masks)) => folder_source(masks)?,
        (None, None) => unreachable!("clap requires --images or --masks"),
    };
    let input = args.images.as_ref().or(args.masks.as_ref()).expect("one of them is given");
    if let Some(split) = &args.split {
        let stems = Dataset::open(&dataset_root(input))?.split_or_default(split)?;
        items.retain(|(stem, _)| stems.contains(stem));
    }
    anyhow::ensure!(!items.is_empty(), "{}: no images or masks found", input.display());
    refuse_input_folder(&args.out, &input_folders([Some(input.as_path()), args.truth.as_deref()].into_iter().flatten()))?;
    let truth = args.truth.as_deref().map(Truth::open).transpose()?;
    let settings = DatasetFile::load(&dataset_root(input))?;
    let mut score = LayoutScore::default();
    let classes = ClassTable::for_dataset(input)?;
    let slot_class = classes
        .index_of(PARKING_SLOT_CLASS)
        .with_context(|| format!("{}: the class table has no {PARKING_SLOT_CLASS}", input.display()))?;
    let overlays = args.overlay.then(|| args.out.join("overlays"));
    let outputs = |extension: &'static str| items.iter().map(move |(stem, _)| format!("{stem}.{extension}"));
    psvmark::output_guard::claim_outputs(&args.out, outputs("json"))?;
    if let Some(dir) = &overlays {
        psvmark::output_guard::claim_outputs(dir, outputs("png"))?;
    }
    let bar = progress::bar(items.len(), "finding slots and lanes");
    let (mut slots, mut lanes) = (0, 0);
    let mut outcome = BatchOutcome::default();
    for (stem, image_path) in &items {
        bar.inc(1);
        let Some((mask, image)) = source.read(stem, image_path.as_deref(), args.overlay, &classes, &mut outcome)? else { continue };
        let cm_per_px = GroundScale::resolve(args.scale.cm_per_px, settings.cm_per_px, mask.dimensions()).cm_per_px;
        let layout = extract_layout(&mask, &classes, cm_per_px, &LayoutOptions { slot_sources: args.slots, ..LayoutOptions::default() });
        if let Some(truth) = &truth {
            let labelled = truth.layout(stem, &mask, &classes, cm_per_px)?;
            score.add(&labelled, &layout);
        }
        let image_name = image_path.as_ref().map_or(String::new(), |p| p.display().to_string());
        layout.save(&args.out.join(format!("{stem}.json")), &image_name, &classes)?;
        if let Some(dir) = &overlays {
            let background = image.unwrap_or_else(|| colorize(&mask, &classes));
            let drawn = overlay(&background, &layout.drawing(slot_class), &classes, 1.0);
            write_png(&dir.join(format!("{stem}.png")), &image::DynamicImage::ImageRgb8(drawn))?;
        }
        slots += layout.slots.len();
        lanes += layout.lanes.len();
        outcome.written += 1;
    }
    bar.finish_and_clear();
    println!("{} images: {slots} parking slots and {lanes} lanes, written to {}", outcome.written, args.out.display());
    if let Some(truth) = &truth {
        println!("\nscored against {}", truth.describe());
        print_score(&score, &classes);
    }
    if let Some(path) = &args.score_out {
        let json = serde_json::to_string_pretty(&score).context("serialising the score")?;
        psvmark::atomic::write_atomic(path, json.as_bytes())?;
    }
    Ok(progress::finish_batch(&outcome.skipped))
}

/// What found layouts are scored against: the layouts of labels (polygons or masks), the
/// slots of ps2.0 files, or both (lanes from the labels, slots from the files).
struct Truth {
    labels: Option<MaskFolder>,
    slots: Option<(PathBuf, BTreeMap<String, PathBuf>)>,
}

impl Truth {
    fn open(dir: &Path) -> anyhow::Result<Self> {
        let slot_files = |folder: &Path| -> anyhow::Result<Option<(PathBuf, BTreeMap<String, PathBuf>)>> {
            let files = files_by_stem(folder, &PS2_EXTENSIONS)?;
            Ok(files.values().next().is_some_and(|first| is_ps2_file(first)).then(|| (folder.to_path_buf(), files)))
        };
        if let Some(slots) = slot_files(dir)? {
            return Ok(Self { labels: None, slots: Some(slots) });
        }
        let slots = if dir.join(SLOTS_DIR).is_dir() { slot_files(&dir.join(SLOTS_DIR))? } else { None };
        let has_labels = ["labels", "masks"].iter().any(|sub| dir.join(sub).is_dir()) || slots.is_none();
        Ok(Self { labels: has_labels.then(|| MaskFolder::open(dir)).transpose()?, slots })
    }

    fn describe(&self) -> String {
        match (&self.labels, &self.slots) {
            (Some(_), Some(_)) => "the slots and marking points of the ps2.0 files, the lanes of the labels",
            (None, Some(_)) => "the slots and marking points of the ps2.0 files (no lanes)",
            _ => "the slots, marking points and lanes of the labels",
        }
        .to_string()
    }

    /// The labelled layout of `stem`, whose masks must be the size of `mask`.
    fn layout(&self, stem: &str, mask: &GrayImage, classes: &ClassTable, cm_per_px: f64) -> anyhow::Result<SceneLayout> {
        let (width, height) = mask.dimensions();
        let mut layout = match &self.labels {
            Some(labels) => {
                anyhow::ensure!(labels.files.contains_key(stem), "{}: no labels for {stem}", labels.dir.display());
                let truth = labels.load(stem, classes)?;
                anyhow::ensure!(truth.dimensions() == mask.dimensions(), "{}: the labels of {stem} are {:?}, its mask {:?}", labels.dir.display(), truth.dimensions(), mask.dimensions());
                extract_layout(&truth, classes, cm_per_px, &LayoutOptions::default())
            }
            None => SceneLayout { width, height, cm_per_px, marking_points: Vec::new(), slots: Vec::new(), lanes: Vec::new() },
        };
        if let Some((dir, files)) = &self.slots {
            let path = files.get(stem).with_context(|| format!("{}: no slot file for {stem}", dir.display()))?;
            let slots = Ps2Labels::load(path)?.to_layout(width, height, cm_per_px, &LayoutOptions::default());
            (layout.marking_points, layout.slots) = (slots.marking_points, slots.slots);
        }
        Ok(layout)
    }
}

fn print_score(score: &LayoutScore, classes: &ClassTable) {
    let percent = psvmark::report::percent;
    let cm = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.1}"));
    println!("({} images)\n", score.images);
    println!("| slots | labels | found | matched | precision | recall | F1 | entrance error (cm) |\n|---|---:|---:|---:|---:|---:|---:|---:|");
    println!(
        "| entrance midpoint within 50 cm, 15° | {} | {} | {} | {} | {} | {} | {} |",
        score.slots_labelled,
        score.slots_found,
        score.slots_matched,
        percent(score.slot_precision()),
        percent(score.slot_recall()),
        percent(score.slot_f1()),
        cm(score.mean_entrance_error_cm())
    );
    let counts = |labels: usize, found: usize, matched: usize, precision: Option<f64>, recall: Option<f64>| {
        format!("{labels} | {found} | {matched} | {} | {}", percent(precision), percent(recall))
    };
    let by_points = counts(score.slots_labelled, score.slots_found, score.slots_matched_by_points, score.slot_precision_by_points(), score.slot_recall_by_points());
    println!("| ps2.0: both entrance ends within 16.7 cm | {by_points} | | |");
    println!("\n| marking points (ps2.0: within 16.7 cm and 10°) | labels | found | matched | precision | recall |\n|---|---:|---:|---:|---:|---:|");
    let points = counts(score.points_labelled, score.points_found, score.points_matched, score.point_precision(), score.point_recall());
    println!("| | {points} |");
    println!("\n| lanes | labels (m) | found (m) | recall | precision |\n|---|---:|---:|---:|---:|");
    for class in classes.markings().filter(|c| c.name != PARKING_SLOT_CLASS) {
        let i = class.index as usize;
        println!(
            "| {} | {:.1} | {:.1} | {} | {} |",
            class.name,
            score.lane_labelled_cm[i] / 100.0,
            score.lane_found_cm[i] / 100.0,
            percent(score.lane_recall(class.index)),
            percent(score.lane_precision(class.index))
        );
    }
}

/// Each image's stem and, when known, its image file.
type Items = Vec<(String, Option<PathBuf>)>;

/// Where the masks come from: a model run on the images, or a folder of masks.
enum MaskSource {
    Model(Box<Predictor>),
    Folder(MaskFolder),
}

fn model_source(args: &LayoutArgs, images: &Path) -> anyhow::Result<(MaskSource, Items)> {
    args.inference.refuse_pixel_mask_options("layout", "finds slots and lanes on the network's classes at the input scale (Predictor::predict_layout_mask); the option changes only the pixel masks of infer and eval")?;
    let model = args.model.clone().unwrap_or_else(default_model_path);
    let loaded = args.inference.load(&model)?;
    let dataset = Dataset::open(images)?;
    let items: Items = dataset.images.iter().map(|(stem, path)| (stem.clone(), Some(path.clone()))).collect();
    let Some((_, Some(first))) = items.first() else { anyhow::bail!("{}: no images (jpg or png) found", images.display()) };
    let scale = dataset.ground_scale(args.scale.cm_per_px, first)?;
    let predictor = super::infer::at_ground_scale(loaded, args.scale.input_scale, scale)?;
    Ok((MaskSource::Model(Box::new(predictor)), items))
}

fn folder_source(masks: &Path) -> anyhow::Result<(MaskSource, Items)> {
    let folder = MaskFolder::open(masks)?;
    let classes = ClassTable::for_dataset(masks)?;
    let items = folder.files.keys().map(|stem| (stem.clone(), folder.image_path(stem, &classes))).collect();
    Ok((MaskSource::Folder(folder), items))
}

impl MaskSource {
    /// The mask of `stem` and its image when the model needs it or `for_overlay` asks for
    /// it, or `None` with the unreadable file recorded in `outcome`. A failure that is not
    /// about an input file (inference) is an error.
    fn read(
        &self,
        stem: &str,
        image: Option<&Path>,
        for_overlay: bool,
        classes: &ClassTable,
        outcome: &mut BatchOutcome,
    ) -> anyhow::Result<Option<(GrayImage, Option<RgbImage>)>> {
        match self {
            MaskSource::Model(predictor) => {
                let path = image.expect("every image the model runs on has a path");
                let Some(image) = outcome.read_image(path) else { return Ok(None) };
                let mask = predictor.predict_layout_mask(&image).with_context(|| format!("{}: inference failed", path.display()))?;
                Ok(Some((mask, Some(image))))
            }
            MaskSource::Folder(folder) => {
                let mask = match folder.load(stem, classes) {
                    Ok(mask) => mask,
                    Err(unreadable) => {
                        outcome.skipped.push(unreadable);
                        return Ok(None);
                    }
                };
                // Labels of another size than their image describe another picture: their
                // slots would be drawn and measured in the wrong place.
                if let Some(path) = image {
                    match image::image_dimensions(path) {
                        Ok(size) if size != mask.dimensions() => {
                            let (width, height) = mask.dimensions();
                            let problem = format!("is {width}x{height} but its image {} is {}x{}", path.display(), size.0, size.1);
                            outcome.skipped.push(psvmark::Error::invalid(&folder.files[stem], problem));
                            return Ok(None);
                        }
                        Ok(_) => {}
                        Err(unreadable) => {
                            outcome.skipped.push(psvmark::Error::image(path, unreadable));
                            return Ok(None);
                        }
                    }
                }
                match image.filter(|_| for_overlay) {
                    Some(path) => Ok(outcome.read_image(path).map(|image| (mask, Some(image)))),
                    None => Ok(Some((mask, None))),
                }
            }
        }
    }
}
