//! Fine-tuning a model on the labels a dataset's labelers have finished: the loop that makes
//! pre-labeling better with every labeling day. The images whose labels are done or
//! accepted train (never a `test` split image, never a rejected one); the dataset's `val`
//! split among them validates, else a held-back share of them. Training starts from the
//! model's weights with the settings below (small-set defaults), blends the last epoch's
//! weights back into the start model's (or keeps the best epoch's), calibrates them on the
//! validation images when asked, and writes one checkpoint whose metrics say what it saw
//! (`finetune` record). The run folder next to it
//! (`<model>.run/`) keeps the resume state, so an interrupted fine-tune loses at most the
//! epoch it was in.

use super::adapt::adapt;
use super::average::blend_with_start;
use super::backend::Backend;
use super::calibrate::{calibrate, default_offsets};
use super::data::DatasetSamples;
use super::infer::{FlipAveraging, Predictor};
use super::loss::{Cost, LossKind};
use super::train::{LrSchedule, SampleSource, TrainEvent, TrainOptions, TrainSummary, evaluate, resumed_config, train};
use super::weights::{load_checkpoint, read_checkpoint_info, save_checkpoint};
use crate::classes::ClassTable;
use crate::dataset::Dataset;
use crate::formats::label_file::{LabelFile, ReviewStatus};
use crate::rng::Rng;
use anyhow::{Context, ensure};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Where a dataset keeps the models fine-tuned on it.
pub const MODELS_DIR: &str = "models";

/// The settings a fine-tune runs with; the app shows, edits and remembers them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FinetuneSettings {
    pub epochs: usize,
    pub batch_size: usize,
    /// Adam's rate at the first step, falling along half a cosine to a tenth of it.
    pub learning_rate: f64,
    /// Side of the random training crop in pixels.
    pub crop: u32,
    /// Share of the finished images held back to validate when there is no `val` split.
    pub val_share: f64,
    /// Share of the start model in the weights written: the last epoch is blended into the
    /// start model at `start_share · start + (1 − start_share) · last`. 0 keeps the epoch
    /// with the best validation mIoU instead.
    pub start_share: f64,
    /// Sweep the logit offsets on the validation images afterwards (`psvmark calibrate`).
    pub calibrate: bool,
    /// First adapt the start model's batch-norm statistics to the dataset's images
    /// ([`super::adapt`]), and start from the adapted model when it scores better on the
    /// validation images.
    pub adapt: bool,
    pub seed: u64,
}

impl Default for FinetuneSettings {
    /// For tens of images on a CPU: small crops at half the rate the default model was
    /// trained with, the cost the default model's (class-weight power 0.1, pre-outputs 0.2).
    /// Trained alone, tens of images make the model forget what it knew after an epoch or
    /// two; blended a third into the start model, 20 epochs keep it and add to it. The
    /// calibration is off: swept on a handful of held-back images it costs the blend 1 to
    /// 3 points on unseen ones (both measured in docs/labeling-loop.md).
    fn default() -> Self {
        Self { epochs: 20, batch_size: 4, learning_rate: 5e-5, crop: 384, val_share: 0.2, start_share: 2.0 / 3.0, calibrate: false, adapt: false, seed: 7 }
    }
}

impl FinetuneSettings {
    pub fn validate(&self) -> anyhow::Result<()> {
        ensure!(self.epochs >= 1, "the number of epochs must be at least 1");
        ensure!(self.batch_size >= 1, "the batch size must be at least 1");
        ensure!(self.learning_rate.is_finite() && self.learning_rate > 0.0, "the learning rate must be a positive number, not {}", self.learning_rate);
        ensure!(self.crop >= 64, "the crop must be at least 64 pixels, not {}", self.crop);
        ensure!((0.0..1.0).contains(&self.val_share), "the validation share must be in 0..1, not {}", self.val_share);
        ensure!((0.0..1.0).contains(&self.start_share), "the start model's share must be in 0..1, not {}", self.start_share);
        Ok(())
    }

    pub fn cost() -> Cost {
        Cost { kind: LossKind::PaperWeightedL2, class_weight_power: 0.1, pre_output_weight: 0.2 }
    }
}

/// The images a fine-tune trains and validates on, by stem.
#[derive(Debug, Clone, PartialEq)]
pub struct FinetuneSet {
    pub train: Vec<String>,
    pub val: Vec<String>,
    /// Whether `val` is the dataset's `val` split (else a held-back share).
    pub val_from_split: bool,
}

/// The stems whose labels are finished: accepted by a reviewer, or marked done and not
/// reviewed since. Rejected labels and unfinished ones are left out; so is any image of
/// the `test` split, so that test scores stay honest.
pub fn finished_stems(dataset: &Dataset, classes: &ClassTable) -> anyhow::Result<Vec<String>> {
    let test: BTreeSet<String> = dataset.split("test")?.unwrap_or_default().into_iter().collect();
    let mut stems = Vec::new();
    for stem in dataset.images.keys().filter(|stem| !test.contains(*stem)) {
        let path = dataset.label_path(stem);
        if !path.is_file() {
            continue;
        }
        let labels = LabelFile::load(&path, classes)?;
        let finished = match labels.review.status {
            ReviewStatus::Accepted => true,
            ReviewStatus::Unreviewed => labels.done,
            ReviewStatus::Rejected => false,
        };
        if finished {
            stems.push(stem.clone());
        }
    }
    Ok(stems)
}

/// Splits `finished` into training and validation: the dataset's `val` split where it
/// names finished images, else `val_share` of them (at least one once there are three)
/// drawn with `seed`, so the same labels always give the same cut.
pub fn choose_sets(dataset: &Dataset, finished: &[String], val_share: f64, seed: u64) -> anyhow::Result<FinetuneSet> {
    let val_split: BTreeSet<String> = dataset.split("val")?.unwrap_or_default().into_iter().collect();
    if finished.iter().any(|stem| val_split.contains(stem)) {
        let (val, train) = finished.iter().cloned().partition(|stem| val_split.contains(stem));
        return Ok(FinetuneSet { train, val, val_from_split: true });
    }
    let held = if finished.len() >= 3 { ((finished.len() as f64 * val_share).round() as usize).max(1) } else { 0 };
    let mut order = finished.to_vec();
    Rng::new(seed).shuffle(&mut order);
    let held_back: BTreeSet<String> = order.into_iter().take(held).collect();
    let (val, train) = finished.iter().cloned().partition(|stem| held_back.contains(stem));
    Ok(FinetuneSet { train, val, val_from_split: false })
}

/// `<root>/models/<dataset>-<n>.safetensors` with the next free `n`: the name a new
/// fine-tune of this dataset gets in the app's model list.
pub fn next_model_path(root: &Path) -> PathBuf {
    let dataset = root
        .canonicalize()
        .ok()
        .and_then(|path| path.file_name().map(|name| name.to_string_lossy().to_string()))
        .unwrap_or_else(|| "dataset".into());
    let dir = root.join(MODELS_DIR);
    let taken = |n: usize| dir.join(format!("{dataset}-{n}.safetensors")).exists() || run_dir(&dir.join(format!("{dataset}-{n}.safetensors"))).exists();
    let n = (1..).find(|&n| !taken(n)).expect("a free number");
    dir.join(format!("{dataset}-{n}.safetensors"))
}

/// The run folder of the fine-tune that writes `model`: its epochs' checkpoints and the
/// resume state.
pub fn run_dir(model: &Path) -> PathBuf {
    model.with_extension("run")
}

/// Whether the fine-tune writing `model` was interrupted after a completed epoch and can
/// go on where it stopped.
pub fn can_resume(model: &Path) -> bool {
    resumed_config(&run_dir(model)).is_some() && !model.exists()
}

/// The checkpoints of `root`'s models folder whose fine-tune was interrupted and can go on.
pub fn interrupted_runs(root: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(root.join(MODELS_DIR)) else { return Vec::new() };
    let mut models: Vec<PathBuf> = entries
        .flatten()
        .map(|entry| entry.path())
        .filter(|path| path.is_dir() && path.extension().is_some_and(|e| e == "run"))
        .map(|run| run.with_extension("safetensors"))
        .filter(|model| can_resume(model))
        .collect();
    models.sort();
    models
}

/// One fine-tune: the dataset, the model it starts from, the checkpoint it writes.
#[derive(Debug, Clone)]
pub struct FinetuneRequest {
    pub root: PathBuf,
    pub base_model: PathBuf,
    pub out: PathBuf,
    pub settings: FinetuneSettings,
    pub backend: Backend,
    /// Go on with an interrupted run of `out` (see [`can_resume`]) instead of starting afresh.
    pub resume: bool,
    pub cancel: Option<Arc<AtomicBool>>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum FinetuneEvent {
    /// The images were chosen; training starts.
    Started { set: FinetuneSet, steps_per_epoch: usize },
    Train(TrainEvent),
    /// One image of the calibration sweep (of `total` image passes).
    Calibrating { done: usize, total: usize },
    /// One image of the batch-norm adaptation (of `total`).
    Adapting { done: usize, total: usize },
}

#[derive(Debug, Clone)]
pub struct FinetuneOutcome {
    /// The checkpoint written; `None` when it was cancelled before it was done.
    pub model: Option<PathBuf>,
    pub set: FinetuneSet,
    pub training: TrainSummary,
    /// Validation mIoU before and after the calibration, when it ran.
    pub calibration: Option<(Option<f64>, Option<f64>)>,
    /// The start model's share in the weights written ([`FinetuneSettings::start_share`]);
    /// `None`: they are the best epoch's.
    pub start_share: Option<f64>,
    /// Validation mIoU of the weights written (after any calibration); `None` without
    /// validation images.
    pub written_miou: Option<f64>,
    /// The batch-norm adaptation, when asked for.
    pub adaptation: Option<Adaptation>,
    /// Wall-clock seconds of the whole fine-tune.
    pub seconds: f64,
}

/// How the start model and the one adapted to the dataset's images scored on the validation
/// images, and which one the fine-tune started from.
#[derive(Debug, Clone, PartialEq)]
pub struct Adaptation {
    pub start_miou: Option<f64>,
    pub adapted_miou: Option<f64>,
    pub kept: bool,
}

impl Adaptation {
    pub fn summary(&self) -> String {
        let (start, adapted) = (crate::report::percent(self.start_miou), crate::report::percent(self.adapted_miou));
        let choice = if self.kept { "starting from the adapted model" } else { "starting from the model as it was" };
        format!("batch norms adapted to the images: val mIoU {start} % -> {adapted} %, {choice}")
    }
}

impl FinetuneOutcome {
    /// What the written weights are and how they score, for the CLI's and the app's last line.
    pub fn summary(&self) -> String {
        let detail = match self.start_share {
            Some(share) => format!(" at {share:.2} of it"),
            None => format!(" ({})", self.training.best_epoch.map_or("–".into(), |e| e.to_string())),
        };
        format!("{} epochs, {}{detail}: val mIoU {} %", self.training.epochs_completed, self.kept(), crate::report::percent(self.written_miou))
    }

    /// What the written weights are, as the `finetune` record names it.
    pub fn kept(&self) -> &'static str {
        if self.start_share.is_some() { "the last epoch blended into the start model" } else { "the best epoch" }
    }
}

/// Runs the fine-tune `request` describes; `on_event` sees its progress.
pub fn finetune(request: &FinetuneRequest, on_event: &mut dyn FnMut(FinetuneEvent)) -> anyhow::Result<FinetuneOutcome> {
    let started = Instant::now();
    request.settings.validate()?;
    let dataset = Dataset::open(&request.root)?;
    let classes = ClassTable::for_dataset(&request.root)?;
    let finished = finished_stems(&dataset, &classes)?;
    ensure!(
        !finished.is_empty(),
        "{}: no finished labels to fine-tune on (mark images done, or accept them)",
        request.root.display()
    );
    let set = choose_sets(&dataset, &finished, request.settings.val_share, request.settings.seed)?;
    ensure!(!set.train.is_empty(), "{}: every finished image is in the val split; none is left to train on", request.root.display());
    let base = read_checkpoint_info(&request.base_model)?;
    let cm_per_px = base.config.ground_cm_per_px();
    let train_set = DatasetSamples::new(&dataset, &set.train, &classes)?.at_ground_scale(cm_per_px);
    let val_set = DatasetSamples::new(&dataset, &set.val, &classes)?.at_ground_scale(cm_per_px);

    let run = run_dir(&request.out);
    let resume = request.resume && can_resume(&request.out);
    let settings = &request.settings;
    let device = request.backend.device();
    // A resumed run goes on from the start it chose the first time.
    let adaptation = if settings.adapt && !resume { Some(adapt_start(request, &run, &val_set, &device, on_event)?) } else { None };
    let start_model = match &adaptation {
        Some((adaptation, adapted)) if adaptation.kept => adapted.clone(),
        _ => request.base_model.clone(),
    };
    let options = TrainOptions {
        epochs: settings.epochs,
        batch_size: settings.batch_size,
        learning_rate: settings.learning_rate,
        schedule: LrSchedule::Cosine { final_rate: settings.learning_rate / 10.0 },
        crop_size: Some(settings.crop),
        loss: FinetuneSettings::cost(),
        seed: settings.seed,
        backend: request.backend,
        out_dir: run.clone(),
        resume,
        init: (!resume).then(|| start_model.clone()),
        class_table_json: serde_json::to_string(&classes)?,
        cancel: request.cancel.clone(),
        ..TrainOptions::default()
    };
    let mut config = base.config.clone();
    config.cm_per_px = Some(cm_per_px);
    on_event(FinetuneEvent::Started { set: set.clone(), steps_per_epoch: set.train.len().div_ceil(settings.batch_size) });
    let training = train(&config, &options, &train_set, &val_set, &mut |event| on_event(FinetuneEvent::Train(event)))
        .with_context(|| format!("fine-tuning {} on {}", request.base_model.display(), request.root.display()))?;
    let adaptation = adaptation.map(|(adaptation, _)| adaptation);
    let mut outcome = FinetuneOutcome { model: None, set, training, calibration: None, start_share: None, written_miou: None, adaptation, seconds: 0.0 };
    if outcome.training.cancelled {
        outcome.seconds = started.elapsed().as_secs_f64();
        return Ok(outcome);
    }

    let last = outcome.training.last_checkpoint.clone().context("the training wrote no checkpoint")?;
    // A resumed run blends into the model its first part started from, whatever is chosen now.
    let start = outcome.training.init.clone().unwrap_or_else(|| request.base_model.clone());
    let chosen = if settings.start_share > 0.0 {
        let blend = run.join("blended.safetensors");
        blend_with_start(&start, &last, settings.start_share as f32, &blend)?;
        outcome.start_share = Some(settings.start_share);
        blend
    } else {
        outcome.training.best_checkpoint.clone().unwrap_or(last)
    };
    let (mut model, mut info) = load_checkpoint(&chosen, &device)?;
    if settings.calibrate && !val_set.is_empty() {
        let total = super::calibrate::CALIBRATION_PASSES * val_set.len();
        let mut done = 0;
        let calibrated;
        (model, info, calibrated) = calibrate(model, &info, &val_set, &default_offsets(), FlipAveraging::Off, &device, &mut || {
            done += 1;
            on_event(FinetuneEvent::Calibrating { done, total });
        })?;
        outcome.calibration = Some((calibrated.uncalibrated().matrix.miou(), calibrated.chosen().matrix.miou()));
        outcome.written_miou = calibrated.chosen().matrix.miou();
    } else if !val_set.is_empty() {
        let predictor = Predictor::new(model.clone(), info.config.clone(), device.clone());
        outcome.written_miou = evaluate(&predictor, &val_set)?.miou();
    }
    outcome.seconds = started.elapsed().as_secs_f64();
    let mut metrics: serde_json::Value = serde_json::from_str(&info.metrics_json).unwrap_or_else(|_| json!({}));
    metrics["finetune"] = json!({
        "dataset": request.root.canonicalize().unwrap_or_else(|_| request.root.clone()).display().to_string(),
        "base_model": super::cache::model_name(&start),
        "labels_seen": outcome.set.train.len(),
        "validation_images": outcome.set.val.len(),
        "validation": if outcome.set.val_from_split { "val split" } else { "held back" },
        "best_epoch": outcome.training.best_epoch,
        "validation_miou": outcome.written_miou,
        "kept": outcome.kept(),
        "start_share": outcome.start_share,
        "epochs": outcome.training.epochs_completed,
        "seconds": outcome.seconds.round(),
        "trained_on": outcome.set.train,
        "adaptation": outcome.adaptation.as_ref().map(|a| json!({ "start_miou": a.start_miou, "adapted_miou": a.adapted_miou, "kept": a.kept })),
    });
    info.metrics_json = metrics.to_string();
    if let Some(folder) = request.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(folder).with_context(|| format!("cannot create {}", folder.display()))?;
    }
    save_checkpoint(&request.out, &model, &info)?;
    outcome.model = Some(request.out.clone());
    Ok(outcome)
}

/// Adapts the start model's batch norms to the dataset's images ([`adapt`]) into the run
/// folder and scores both models on the validation images: the adapted one is the start only
/// when it scores better (on a domain whose content differs from the training scenes the
/// adaptation can cost points; without validation images nothing says it helps, so the
/// start model stays).
fn adapt_start(
    request: &FinetuneRequest,
    run: &Path,
    val_set: &DatasetSamples,
    device: &burn::prelude::Device,
    on_event: &mut dyn FnMut(FinetuneEvent),
) -> anyhow::Result<(Adaptation, PathBuf)> {
    let adapted = run.join("adapted.safetensors");
    adapt(&request.base_model, std::slice::from_ref(&request.root), &adapted, 0.0, device, &mut |done, total| on_event(FinetuneEvent::Adapting { done, total }))?;
    let score = |path: &Path| -> anyhow::Result<Option<f64>> {
        if val_set.is_empty() {
            return Ok(None);
        }
        let (model, info) = load_checkpoint(path, device)?;
        Ok(evaluate(&Predictor::new(model, info.config, device.clone()), val_set)?.miou())
    };
    let (start_miou, adapted_miou) = (score(&request.base_model)?, score(&adapted)?);
    let kept = matches!((start_miou, adapted_miou), (Some(start), Some(adapted)) if adapted > start);
    Ok((Adaptation { start_miou, adapted_miou, kept }, adapted))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::RgbImage;

    fn dataset_with(labels: &[(&str, Option<ReviewStatus>, bool)]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        for sub in ["images", "labels"] {
            std::fs::create_dir(dir.path().join(sub)).unwrap();
        }
        for (stem, status, done) in labels {
            RgbImage::new(8, 8).save(dir.path().join(format!("images/{stem}.png"))).unwrap();
            let Some(status) = status else { continue };
            let mut label = LabelFile::new(format!("../images/{stem}.png"), 8, 8);
            label.push_region("parking_slot", vec![[0.0, 0.0], [4.0, 0.0], [4.0, 8.0]]);
            label.done = *done;
            label.review.status = *status;
            label.save(&dir.path().join(format!("labels/{stem}.json"))).unwrap();
        }
        dir
    }

    #[test]
    fn only_accepted_or_done_labels_outside_the_test_split_are_finished() {
        use ReviewStatus::*;
        let dir = dataset_with(&[
            ("accepted", Some(Accepted), false),
            ("done", Some(Unreviewed), true),
            ("drafted", Some(Unreviewed), false),
            ("rejected", Some(Rejected), true),
            ("unlabelled", None, false),
            ("tested", Some(Accepted), true),
        ]);
        std::fs::create_dir(dir.path().join("splits")).unwrap();
        std::fs::write(dir.path().join("splits/test.txt"), "tested\n").unwrap();
        let dataset = Dataset::open(dir.path()).unwrap();
        assert_eq!(finished_stems(&dataset, &ClassTable::default()).unwrap(), ["accepted", "done"]);
    }

    #[test]
    fn validation_is_the_val_split_else_a_fixed_held_back_share() {
        let stems: Vec<(String, Option<ReviewStatus>, bool)> = (0..10).map(|i| (format!("s{i}"), Some(ReviewStatus::Accepted), true)).collect();
        let refs: Vec<(&str, Option<ReviewStatus>, bool)> = stems.iter().map(|(s, r, d)| (s.as_str(), *r, *d)).collect();
        let dir = dataset_with(&refs);
        let dataset = Dataset::open(dir.path()).unwrap();
        let finished = finished_stems(&dataset, &ClassTable::default()).unwrap();
        let held = choose_sets(&dataset, &finished, 0.2, 7).unwrap();
        assert_eq!((held.train.len(), held.val.len(), held.val_from_split), (8, 2, false));
        assert_eq!(held, choose_sets(&dataset, &finished, 0.2, 7).unwrap(), "the same labels give the same cut");
        assert!(held.val.iter().all(|stem| !held.train.contains(stem)));
        assert_eq!(choose_sets(&dataset, &finished[..2], 0.2, 7).unwrap().val.len(), 0, "two images both train");
        assert_eq!(choose_sets(&dataset, &finished[..3], 0.2, 7).unwrap().val.len(), 1);

        std::fs::create_dir(dir.path().join("splits")).unwrap();
        std::fs::write(dir.path().join("splits/val.txt"), "s3\ns9\n").unwrap();
        let dataset = Dataset::open(dir.path()).unwrap();
        let from_split = choose_sets(&dataset, &finished, 0.2, 7).unwrap();
        assert_eq!((from_split.val, from_split.val_from_split, from_split.train.len()), (vec!["s3".to_string(), "s9".into()], true, 8));
    }

    #[test]
    fn new_models_are_numbered_after_the_dataset_and_skip_names_in_use() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("lot");
        std::fs::create_dir(&root).unwrap();
        assert_eq!(next_model_path(&root), root.join("models/lot-1.safetensors"));
        std::fs::create_dir_all(root.join("models/lot-1.run")).unwrap();
        assert_eq!(next_model_path(&root), root.join("models/lot-2.safetensors"), "an interrupted run keeps its name");
        assert!(!can_resume(&root.join("models/lot-1.safetensors")), "no completed epoch yet");
        assert!(FinetuneSettings { crop: 10, ..Default::default() }.validate().is_err());
        assert!(FinetuneSettings::default().validate().is_ok());
    }

    /// Four accepted 64 x 64 images with one white line each, at 1 cm per pixel, and an untrained tiny model:
    /// the dataset's root, the model and how to make another like it.
    fn tiny_lot(dir: &Path) -> (PathBuf, PathBuf, impl Fn(&Path)) {
        use crate::model::config::{Architecture, ModelConfig};
        use crate::model::network::SegmentationNet;
        use crate::model::weights::CheckpointInfo;
        let root = dir.join("lot");
        for sub in ["images", "labels"] {
            std::fs::create_dir_all(root.join(sub)).unwrap();
        }
        // At the model's own ground scale (the estimate for a 64 px image is 15.6 cm per pixel).
        std::fs::write(root.join("dataset.json"), r#"{"format":"psvmark.dataset","version":1,"cm_per_px":1.0}"#).unwrap();
        for index in 0..4u32 {
            let stem = format!("s{index}");
            let left = 10 + 9 * index;
            let white = |x: u32| (left..left + 6).contains(&x);
            RgbImage::from_fn(64, 64, |x, _| if white(x) { image::Rgb([235, 235, 235]) } else { image::Rgb([90, 90, 90]) })
                .save(root.join(format!("images/{stem}.png")))
                .unwrap();
            let mut label = LabelFile::new(format!("../images/{stem}.png"), 64, 64);
            let (x0, x1) = (left as f64, (left + 6) as f64);
            label.push_region("white_solid", vec![[x0, 0.0], [x1, 0.0], [x1, 64.0], [x0, 64.0]]);
            label.review.status = ReviewStatus::Accepted;
            label.save(&root.join(format!("labels/{stem}.json"))).unwrap();
        }
        let config = ModelConfig { arch: Architecture::VhHfcn, vh_kernel: 3, width: None, channels: Some([4, 8, 8, 16, 16]), input_scale: 1.0, ..Default::default() };
        let info = CheckpointInfo { config: config.clone(), class_table_json: serde_json::to_string(&ClassTable::default()).unwrap(), metrics_json: "{}".into() };
        let make = move |path: &Path| save_checkpoint(path, &SegmentationNet::new(&config, &Backend::Flex.device()), &info).unwrap();
        let base = dir.join("base.safetensors");
        make(&base);
        (root, base, make)
    }

    #[test]
    fn fine_tunes_a_model_on_the_finished_labels_and_records_what_it_saw() {
        let dir = tempfile::tempdir().unwrap();
        let (root, base, make_model) = tiny_lot(dir.path());

        let out = next_model_path(&root);
        let settings = FinetuneSettings { epochs: 2, batch_size: 2, crop: 64, learning_rate: 1e-2, calibrate: true, ..Default::default() };
        let request = FinetuneRequest { root: root.clone(), base_model: base, out: out.clone(), settings, backend: Backend::Flex, resume: false, cancel: None };
        let mut events = Vec::new();
        let outcome = finetune(&request, &mut |event| events.push(event)).unwrap();
        assert_eq!(outcome.model.as_deref(), Some(out.as_path()));
        assert_eq!((outcome.set.train.len(), outcome.set.val.len()), (3, 1));
        assert!(matches!(events[0], FinetuneEvent::Started { steps_per_epoch: 2, .. }), "{:?}", events[0]);
        assert_eq!(events.iter().filter(|e| matches!(e, FinetuneEvent::Train(TrainEvent::Validated { .. }))).count(), 2);
        assert!(events.iter().any(|e| matches!(e, FinetuneEvent::Calibrating { .. })));
        assert!(outcome.calibration.is_some());
        let metrics: serde_json::Value = serde_json::from_str(&read_checkpoint_info(&out).unwrap().metrics_json).unwrap();
        assert_eq!(metrics["finetune"]["labels_seen"], 3);
        assert_eq!(metrics["finetune"]["base_model"], "base");
        assert_eq!(metrics["finetune"]["trained_on"].as_array().unwrap().len(), 3);
        assert_eq!(metrics["finetune"]["kept"], "the last epoch blended into the start model");
        assert!(metrics["blended"]["tuned"].as_str().unwrap().ends_with("last.safetensors"));
        assert!(metrics["calibration"].is_object());
        // The run folder keeps the resume state; with the model gone it could go on.
        assert!(resumed_config(&run_dir(&out)).is_some());
        assert!(!can_resume(&out), "a finished fine-tune is not resumed");
        std::fs::remove_file(&out).unwrap();
        assert!(can_resume(&out));
        assert_eq!(interrupted_runs(&root), std::slice::from_ref(&out));
        // Resumed with another model chosen, the run still blends into the one it started from.
        let other = dir.path().join("other.safetensors");
        make_model(&other);
        let resumed = FinetuneRequest { base_model: other, resume: true, ..request };
        finetune(&resumed, &mut |_| {}).unwrap();
        let metrics: serde_json::Value = serde_json::from_str(&read_checkpoint_info(&out).unwrap().metrics_json).unwrap();
        assert_eq!(metrics["finetune"]["base_model"], "base");
        assert!(metrics["blended"]["start"].as_str().unwrap().ends_with("base.safetensors"), "{}", metrics["blended"]);
    }

    #[test]
    fn adapting_first_starts_from_the_adapted_model_only_when_it_validates_better() {
        let dir = tempfile::tempdir().unwrap();
        let (root, base, _) = tiny_lot(dir.path());
        let out = root.join("models/adapted-first.safetensors");
        let settings = FinetuneSettings { epochs: 1, batch_size: 2, crop: 64, learning_rate: 1e-2, adapt: true, ..Default::default() };
        let request = FinetuneRequest { root: root.clone(), base_model: base, out: out.clone(), settings, backend: Backend::Flex, resume: false, cancel: None };
        let mut events = Vec::new();
        let outcome = finetune(&request, &mut |event| events.push(event)).unwrap();
        // All four images adapt (the dataset has no val or test split); then training starts.
        let adapting = events.iter().position(|e| matches!(e, FinetuneEvent::Adapting { done: 4, total: 4 })).expect("adapting progress");
        assert!(adapting < events.iter().position(|e| matches!(e, FinetuneEvent::Started { .. })).unwrap());
        let adaptation = outcome.adaptation.clone().expect("adapted");
        let (start, adapted) = (adaptation.start_miou.unwrap(), adaptation.adapted_miou.unwrap());
        assert_eq!(adaptation.kept, adapted > start);
        let metrics: serde_json::Value = serde_json::from_str(&read_checkpoint_info(&out).unwrap().metrics_json).unwrap();
        assert_eq!(metrics["finetune"]["adaptation"]["kept"], adaptation.kept);
        let blended_from = metrics["blended"]["start"].as_str().unwrap().to_string();
        assert_eq!(blended_from.ends_with("adapted.safetensors"), adaptation.kept, "{blended_from}");
        assert!(run_dir(&out).join("adapted.safetensors").is_file());
        assert!(adaptation.summary().contains("batch norms adapted to the images: val mIoU"));
    }
}
