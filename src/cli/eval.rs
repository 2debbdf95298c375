use super::progress;
use clap::Args;
use psvmark::ClassTable;
use psvmark::dataset::{Dataset, MaskFolder, MaskKind};
use psvmark::assets::default_model_path;
use psvmark::model::predict_folder::{BatchExtras, predict_images};
use psvmark::report::{self, ReportOptions, table_iii};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct EvalArgs {
    /// Model checkpoint (.safetensors); default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// Labelled dataset folder; repeat it to score several as one set (each at its own ground scale)
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    #[command(flatten)]
    outputs: super::report::ReportOutputs,
    /// Which split to score: train, val, test or all
    #[arg(long, default_value = "test")]
    split: String,
    /// Keep the predicted masks here (default: a temp folder)
    #[arg(long)]
    pred_out: Option<PathBuf>,
    #[command(flatten)]
    inference: super::inference::InferenceArgs,
    #[command(flatten)]
    scale: super::infer::ScaleArgs,
}

pub fn run(args: EvalArgs) -> anyhow::Result<ExitCode> {
    let model = args.model.clone().unwrap_or_else(default_model_path);
    let classes = ClassTable::for_datasets(&args.data)?;
    let temp = tempfile::tempdir()?;
    let pred_dir = args.pred_out.clone().unwrap_or_else(|| temp.path().to_path_buf());
    // Every dataset runs at its own ground scale; their labels and predictions are scored
    // as one set (one confusion matrix).
    let mut all_labels: Option<MaskFolder> = None;
    let mut all_stems = BTreeSet::new();
    // Each dataset's own stems, to score it apart too: one set's class can hide in the mean.
    let mut dataset_stems: Vec<(String, BTreeSet<String>)> = Vec::new();
    for data in &args.data {
        let dataset = Dataset::open(data)?;
        let stems = dataset.split_or_default(&args.split)?;
        anyhow::ensure!(!stems.is_empty(), "{}: the {} split has no images", data.display(), args.split);
        if let Some(shared) = stems.iter().find(|stem| all_stems.contains(*stem)) {
            anyhow::bail!("{}: image `{shared}` has the name of an image of another dataset; scored together, names must differ", data.display());
        }
        let images: Vec<(String, PathBuf)> = stems.iter().filter_map(|s| Some((s.clone(), dataset.images.get(s)?.clone()))).collect();
        let mut labels = MaskFolder::open(data)?;
        labels.files.retain(|stem, _| stems.contains(stem));
        // A label that cannot be read, or is not its image's size, cannot be scored: exit code 1.
        if let Err(unscorable) = check_image_sizes(&images, &labels, &classes) {
            eprintln!("error: {unscorable:#}");
            return Ok(ExitCode::from(1));
        }
        let scale = dataset.ground_scale(args.scale.cm_per_px, &images[0].1)?;
        let predictor = super::infer::at_ground_scale(args.inference.load(&model)?, args.scale.input_scale, scale)?;
        let bar = progress::bar(images.len(), "inferring");
        let outcome = predict_images(&predictor, &images, &pred_dir, BatchExtras::default(), &classes, &mut |_| {
            bar.inc(1);
            true
        })?;
        bar.finish_and_clear();
        // A score over fewer images than the split would pass for the split's score.
        if !outcome.skipped.is_empty() {
            let listed: Vec<String> = outcome.skipped.iter().map(|e| format!("\n  {e}")).collect();
            eprintln!("error: {} image(s) of the {} split could not be read; no report written:{}", outcome.skipped.len(), args.split, listed.concat());
            return Ok(ExitCode::from(1));
        }
        dataset_stems.push((dataset_name(data), stems.iter().cloned().collect()));
        all_stems.extend(stems);
        match &mut all_labels {
            Some(all) if all.kind != labels.kind => {
                let kind = |folder: &MaskFolder| if folder.kind == MaskKind::Polygons { "polygon label files" } else { "index masks" };
                anyhow::bail!("{} has {} and {} has {}; datasets scored together need one kind of labels", all.dir.display(), kind(all), labels.dir.display(), kind(&labels));
            }
            Some(all) => all.files.extend(labels.files),
            None => all_labels = Some(labels),
        }
    }
    let labels = all_labels.expect("clap requires one --data");

    // Only the masks just written: a reused --pred-out may hold older ones.
    let mut predictions = MaskFolder::open_as(&pred_dir, MaskKind::IndexMasks)?;
    predictions.files.retain(|stem, _| all_stems.contains(stem));
    // With one dataset its row is the whole set's; with several, each also gets its own.
    let groups: Vec<&BTreeSet<String>> = if dataset_stems.len() > 1 { dataset_stems.iter().map(|(_, stems)| stems).collect() } else { Vec::new() };
    let (report, dataset_reports) = match super::report::scored_or_listed(report::evaluate_groups(&labels, &predictions, &classes, &ReportOptions::default(), &|| {}, &groups))? {
        Ok(reports) => reports,
        Err(code) => return Ok(code),
    };
    report::write_files(&report, &args.outputs.files(), &labels, &predictions, &classes)?;
    let name = model.file_stem().unwrap_or_default().to_string_lossy().into_owned();
    let data: Vec<String> = args.data.iter().map(|d| d.display().to_string()).collect();
    println!("{} images of the {} split of {}:\n", report.summary.images, args.split, data.join(" + "));
    let mut rows = vec![(name.clone(), report)];
    rows.extend(dataset_stems.iter().zip(dataset_reports).map(|((dataset, _), report)| (format!("{name}: {dataset}"), report)));
    let rows: Vec<(&str, &report::Report)> = rows.iter().map(|(name, report)| (name.as_str(), report)).collect();
    print!("{}", table_iii(&rows));
    Ok(ExitCode::SUCCESS)
}

/// A dataset's name in the per-dataset rows: its folder's name.
fn dataset_name(data: &std::path::Path) -> String {
    let absolute = std::path::absolute(data).unwrap_or_else(|_| data.to_path_buf());
    absolute.file_name().map_or_else(|| data.display().to_string(), |name| name.to_string_lossy().into_owned())
}

/// Each image must have its label's size (predictions are never resized): checked before
/// the model runs, naming the image and the label.
fn check_image_sizes(images: &[(String, PathBuf)], labels: &MaskFolder, classes: &ClassTable) -> anyhow::Result<()> {
    for (stem, image) in images {
        let Some(label) = labels.files.get(stem) else { continue };
        let image_size = psvmark::formats::image_file::image_size(image)?;
        let label_size = labels.dimensions(stem, classes)?;
        anyhow::ensure!(
            image_size == label_size,
            "{} is {}x{} but its label {} is {}x{}",
            image.display(),
            image_size.0,
            image_size.1,
            label.display(),
            label_size.0,
            label_size.1
        );
    }
    Ok(())
}
