//! A simulated labeler working through a labelled dataset, to measure what the labeling
//! loop saves: take the next images, pre-label each with the current model and count the
//! clicks to reach its true labels ([`prelabel_clicks`]), accept them, and every `every`
//! images fine-tune ([`finetune`]) on all labels so far, from the starting model. Three
//! ways are compared: never fine-tuning, fine-tuning and taking images in list order,
//! fine-tuning and taking the most uncertain images first ([`super::uncertainty`]).

use super::backend::Backend;
use super::finetune::{FinetuneRequest, FinetuneSettings, finetune};
use super::infer::{Predictor, RunSettings};
use crate::classes::ClassTable;
use crate::dataset::Dataset;
use crate::dataset_file::DatasetFile;
use crate::formats::image_file::read_rgb;
use crate::formats::label_file::{LabelFile, ReviewStatus};
use crate::metrics::ConfusionMatrix;
use crate::prelabel::prelabel_clicks;
use anyhow::Context;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// The file that marks a strategy's folder as the simulation's own, to clear on the next run.
const MADE_BY_SIMULATION: &str = ".made-by-bench-loop";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    NoFinetune,
    ListOrder,
    MostUncertain,
}

impl Strategy {
    pub const ALL: [Strategy; 3] = [Strategy::NoFinetune, Strategy::ListOrder, Strategy::MostUncertain];

    pub fn name(self) -> &'static str {
        match self {
            Strategy::NoFinetune => "no fine-tuning",
            Strategy::ListOrder => "fine-tune, list order",
            Strategy::MostUncertain => "fine-tune, most uncertain first",
        }
    }

    fn folder(self) -> &'static str {
        match self {
            Strategy::NoFinetune => "no-finetune",
            Strategy::ListOrder => "list-order",
            Strategy::MostUncertain => "most-uncertain",
        }
    }
}

/// One labeled image of the simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct LabeledImage {
    pub stem: String,
    /// Images labelled before it.
    pub position: usize,
    pub from_scratch: usize,
    pub with_prelabel: usize,
}

/// One fine-tune of the simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct FinetuneRun {
    pub labelled: usize,
    pub wall_seconds: f64,
    /// CPU time of the whole process during it (all threads), where the system says.
    pub cpu_seconds: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LoopResult {
    pub strategy: Strategy,
    pub images: Vec<LabeledImage>,
    /// mIoU of the current model on the images not yet labelled, by how many were.
    pub remaining_miou: BTreeMap<usize, Option<f64>>,
    pub finetunes: Vec<FinetuneRun>,
}

impl LoopResult {
    /// Clicks per image with pre-labeling and from scratch, over the images labelled after
    /// the first `after`.
    pub fn clicks_per_image(&self, after: usize) -> (f64, f64) {
        let later: Vec<&LabeledImage> = self.images.iter().filter(|image| image.position >= after).collect();
        let mean = |count: &dyn Fn(&LabeledImage) -> usize| later.iter().map(|image| count(image) as f64).sum::<f64>() / later.len().max(1) as f64;
        (mean(&|image| image.with_prelabel), mean(&|image| image.from_scratch))
    }
}

#[derive(Debug, Clone)]
pub struct LoopOptions {
    pub every: usize,
    pub settings: FinetuneSettings,
    pub run: RunSettings,
    pub backend: Backend,
}

/// Simulates `strategy` on the labelled dataset `source` (every image with finished labels),
/// starting from `base_model`; fine-tuned models and their runs are written under `work`.
/// `on_progress` gets a line of what is happening.
pub fn simulate(source: &Path, base_model: &Path, work: &Path, strategy: Strategy, options: &LoopOptions, on_progress: &mut dyn FnMut(&str)) -> anyhow::Result<LoopResult> {
    anyhow::ensure!(options.every >= 1, "the images between fine-tunes must be at least 1");
    let dataset = Dataset::open(source)?;
    let classes = ClassTable::for_dataset(source)?;
    let truth: BTreeMap<String, LabelFile> = dataset
        .images
        .keys()
        .map(|stem| Ok((stem.clone(), LabelFile::load(&dataset.label_path(stem), &classes)?)))
        .collect::<anyhow::Result<_>>()
        .with_context(|| format!("{}: the simulation needs every image's true labels", source.display()))?;
    // The labeler's dataset: the same images, labels appearing as they are finished.
    let root = work.join(strategy.folder());
    if root.exists() {
        // Only a folder an earlier simulation made is cleared, never one that was there.
        anyhow::ensure!(
            root.join(MADE_BY_SIMULATION).is_file(),
            "{} exists and was not made by a simulation; choose another work folder",
            root.display()
        );
        std::fs::remove_dir_all(&root).with_context(|| format!("cannot clear {}", root.display()))?;
    }
    std::fs::create_dir_all(root.join("labels"))?;
    std::fs::write(root.join(MADE_BY_SIMULATION), "").with_context(|| format!("cannot write in {}", root.display()))?;
    let images_dir = root.join("images");
    std::fs::create_dir_all(&images_dir)?;
    for path in dataset.images.values() {
        std::fs::copy(path, images_dir.join(path.file_name().expect("an image file"))).with_context(|| format!("cannot copy {}", path.display()))?;
    }
    DatasetFile { cm_per_px: dataset.settings.cm_per_px, ..DatasetFile::default() }.save(&root)?;

    let mut result = LoopResult { strategy, images: Vec::new(), remaining_miou: BTreeMap::new(), finetunes: Vec::new() };
    let mut model = base_model.to_path_buf();
    let mut remaining: Vec<String> = truth.keys().cloned().collect();
    while !remaining.is_empty() {
        let labelled = result.images.len();
        on_progress(&format!("{}: predicting {} images with {}", strategy.name(), remaining.len(), model.display()));
        let (predictor, _) = Predictor::from_checkpoint(&model, options.backend.device())?;
        let predictor = options.run.apply(predictor)?;
        let mut matrices = Vec::new();
        let mut predicted = BTreeMap::new();
        for stem in &remaining {
            let image = read_rgb(&dataset.images[stem])?;
            let prediction = predictor.predict_for_labeling(&image)?;
            let mut matrix = ConfusionMatrix::new();
            matrix.add_masks(truth[stem].to_mask(&classes).as_raw(), prediction.mask.as_raw())?;
            matrices.push(matrix);
            predicted.insert(stem.clone(), (image, prediction));
        }
        // Without fine-tuning the model never changes: the rest after k images is the list
        // from k on, all predicted now.
        let later = if strategy == Strategy::NoFinetune { (0..remaining.len()).step_by(options.every).collect() } else { vec![0] };
        for skip in later {
            let mut pooled = ConfusionMatrix::new();
            matrices[skip..].iter().for_each(|matrix| pooled.merge(matrix));
            result.remaining_miou.insert(labelled + skip, pooled.miou());
        }
        if strategy == Strategy::MostUncertain {
            remaining.sort_by(|a, b| predicted[b].1.uncertainty.total_cmp(&predicted[a].1.uncertainty).then_with(|| a.cmp(b)));
        }
        let take = if strategy == Strategy::NoFinetune { remaining.len() } else { options.every.min(remaining.len()) };
        for stem in remaining.drain(..take) {
            let (image, prediction) = &predicted[&stem];
            let clicks = prelabel_clicks(&truth[&stem], &prediction.mask, Some(&prediction.sure), image, &classes);
            result.images.push(LabeledImage { stem: stem.clone(), position: result.images.len(), from_scratch: clicks.from_scratch, with_prelabel: clicks.with_prelabel });
            let mut finished = truth[&stem].clone();
            finished.image = format!("../images/{}", dataset.images[&stem].file_name().expect("an image file").to_string_lossy());
            finished.review.status = ReviewStatus::Accepted;
            finished.save(&root.join("labels").join(format!("{stem}.json")))?;
        }
        if remaining.is_empty() || strategy == Strategy::NoFinetune {
            continue;
        }
        let labelled = result.images.len();
        on_progress(&format!("{}: fine-tuning on {labelled} labelled images", strategy.name()));
        let out = root.join(super::finetune::MODELS_DIR).join(format!("after-{labelled}.safetensors"));
        let request = FinetuneRequest { root: root.clone(), base_model: base_model.to_path_buf(), out: out.clone(), settings: options.settings.clone(), backend: options.backend, resume: false, cancel: None };
        let (started, cpu_before) = (Instant::now(), process_cpu_seconds());
        finetune(&request, &mut |_| {})?;
        let cpu_seconds = process_cpu_seconds().zip(cpu_before).map(|(after, before)| after - before);
        result.finetunes.push(FinetuneRun { labelled, wall_seconds: started.elapsed().as_secs_f64(), cpu_seconds });
        model = out;
    }
    Ok(result)
}

/// User plus system CPU time of this process, all threads, from `/proc/self/stat` (Linux;
/// `None` elsewhere). Its clock ticks are taken as 100 a second, the Linux default.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The fields after the command name, which is in parentheses and may hold spaces.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = |index: usize| fields.get(index)?.parse::<f64>().ok();
    Some((ticks(11)? + ticks(12)?) / 100.0)
}

/// The measurement as a Markdown table.
pub fn markdown(results: &[LoopResult], after: usize) -> String {
    let checkpoints = [10, 20, 40];
    let mut text = format!(
        "| strategy | clicks per image, all | from scratch | clicks per image after {after} | share of scratch after {after} | {} | fine-tunes, wall s (CPU s) |\n|---|---:|---:|---:|---:|{}---|\n",
        checkpoints.map(|k| format!("mIoU of the rest after {k}")).join(" | "),
        "---:|".repeat(checkpoints.len())
    );
    for result in results {
        let (all, scratch) = result.clicks_per_image(0);
        let (later, later_scratch) = result.clicks_per_image(after);
        let miou = |k: usize| {
            result.remaining_miou.get(&k).copied().flatten().map_or("–".into(), |v| format!("{:.1} %", v * 100.0))
        };
        let times: Vec<String> = result
            .finetunes
            .iter()
            .map(|run| format!("{:.0} ({})", run.wall_seconds, run.cpu_seconds.map_or("–".into(), |cpu| format!("{cpu:.0}"))))
            .collect();
        text.push_str(&format!(
            "| {} | {all:.1} | {scratch:.1} | {later:.1} | {:.0} % | {} | {} |\n",
            result.strategy.name(),
            100.0 * later / later_scratch.max(1e-9),
            checkpoints.map(miou).join(" | "),
            if times.is_empty() { "–".into() } else { times.join(", ") }
        ));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::{Architecture, ModelConfig};
    use crate::model::infer::FlipAveraging;
    use crate::model::network::SegmentationNet;
    use crate::model::weights::{CheckpointInfo, save_checkpoint};

    #[test]
    fn simulates_each_strategy_and_never_clears_a_folder_it_did_not_make() {
        let dir = tempfile::tempdir().unwrap();
        let source = dir.path().join("scenes");
        crate::synth::dataset::write_dataset(&source, 6, 3, 96, &ClassTable::default(), &|| {}).unwrap();
        let config = ModelConfig { arch: Architecture::VhHfcn, vh_kernel: 3, width: None, channels: Some([4, 8, 8, 16, 16]), input_scale: 1.0, ..Default::default() };
        let base = dir.path().join("base.safetensors");
        let info = CheckpointInfo { config: config.clone(), class_table_json: serde_json::to_string(&ClassTable::default()).unwrap(), metrics_json: "{}".into() };
        save_checkpoint(&base, &SegmentationNet::new(&config, &Backend::Flex.device()), &info).unwrap();
        let settings = FinetuneSettings { epochs: 1, batch_size: 2, crop: 64, learning_rate: 1e-2, calibrate: false, ..Default::default() };
        let options = LoopOptions { every: 2, settings, run: RunSettings::psv(FlipAveraging::Off), backend: Backend::Flex };
        let work = dir.path().join("work");
        let mut results = Vec::new();
        for strategy in Strategy::ALL {
            let result = simulate(&source, &base, &work, strategy, &options, &mut |_| {}).unwrap();
            assert_eq!(result.images.len(), 6, "{}", strategy.name());
            assert!(result.images.iter().all(|image| image.from_scratch > 0 && image.with_prelabel > 0));
            let mut stems: Vec<&str> = result.images.iter().map(|image| image.stem.as_str()).collect();
            stems.sort();
            stems.dedup();
            assert_eq!(stems.len(), 6, "each image is labelled once");
            // Fine-tunes after 2 and 4 images (none after the last); the rest scored after 0, 2, 4.
            let expected_finetunes = if strategy == Strategy::NoFinetune { 0 } else { 2 };
            assert_eq!(result.finetunes.len(), expected_finetunes, "{}", strategy.name());
            assert_eq!(result.remaining_miou.keys().copied().collect::<Vec<_>>(), [0, 2, 4]);
            results.push(result);
        }
        let table = markdown(&results, 2);
        assert_eq!(table.lines().count(), 5, "{table}");
        assert!(table.contains("| fine-tune, most uncertain first |") && table.contains("clicks per image after 2"), "{table}");

        // A strategy folder that was there before is never cleared.
        let foreign = dir.path().join("other");
        std::fs::create_dir_all(foreign.join("list-order")).unwrap();
        std::fs::write(foreign.join("list-order/notes.txt"), "mine").unwrap();
        let error = simulate(&source, &base, &foreign, Strategy::ListOrder, &options, &mut |_| {}).unwrap_err().to_string();
        assert!(error.contains("was not made by a simulation"), "{error}");
        assert_eq!(std::fs::read_to_string(foreign.join("list-order/notes.txt")).unwrap(), "mine");
    }
}
