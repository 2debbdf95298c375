//! Custom training loop: Adam, the paper's deep-supervised cost, per-epoch validation mIoU,
//! `best.safetensors` / `last.safetensors` checkpoints and resumption.
//!
//! Resumption: besides `last.safetensors`, every epoch writes `resume/model-E.bpk` (burnpack,
//! which keeps burn's parameter ids), `resume/optimizer-E.bpk` (Adam moments, keyed by those
//! ids) for epoch E, then `resume/state.json` (progress) atomically, and only then removes the
//! previous epoch's pair: a crash at any point leaves a state file whose epoch names a complete
//! pair of weights and moments from that same epoch. With `resume: true` training goes on
//! after the last completed epoch with the Adam state restored. The data order and the
//! augmentation of each epoch depend only on (seed, epoch), so a resumed run sees the same
//! batches as an uninterrupted one, and ends with the same weights bit for bit
//! (`tests/model_cli.rs` kills a training process a dozen times to check it).

use std::{
    path::{Path, PathBuf},
    sync::{
        Arc,
        atomic::{AtomicBool, Ordering},
    },
    time::Instant,
};

use anyhow::{Context, bail, ensure};
use burn::{
    optim::{AdamConfig, GradientsParams, ModuleOptimizer},
    prelude::*,
    store::{BurnpackStore, ModuleSnapshot},
};
use image::{GrayImage, RgbImage};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    augment::{AugmentOptions, augment},
    backend::Backend,
    config::ModelConfig,
    data_parallel::{DataParallel, Shard},
    infer::{Predictor, images_to_tensor, prepare_for_network},
    loss::{Cost, label_targets, total_loss},
    network::SegmentationNet,
    weights::{CheckpointInfo, save_checkpoint},
};
use crate::atomic::write_atomic;
use crate::classes::NUM_CLASSES;
use crate::metrics::ConfusionMatrix;
use crate::rng::Rng;

/// A dataset split: image `index` and its index mask (same size, values 0..6).
pub trait SampleSource: Sync {
    fn len(&self) -> usize;
    fn load(&self, index: usize) -> anyhow::Result<(RgbImage, GrayImage)>;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub epochs: usize,
    pub batch_size: usize,
    /// Adam's learning rate at the first step; `schedule` says how it changes after.
    pub learning_rate: f64,
    pub schedule: LrSchedule,
    /// Side of the random square crop taken at full resolution, before `input_scale`;
    /// `None` trains on whole images (they must then share one size).
    pub crop_size: Option<u32>,
    pub loss: Cost,
    pub seed: u64,
    pub backend: Backend,
    /// Devices to train on at once (data parallel, [`super::data_parallel`]): each step's
    /// batch is cut into this many shards. CPU backends have one device, which then runs
    /// that many workers.
    pub devices: usize,
    pub out_dir: PathBuf,
    /// Continue from `out_dir/resume/` instead of starting afresh.
    pub resume: bool,
    /// Start from these weights (a checkpoint of the same config) with a fresh optimizer:
    /// how a shipped model is trained further in a later session.
    pub init: Option<PathBuf>,
    pub augment: AugmentOptions,
    /// Stored verbatim in every checkpoint (JSON).
    pub class_table_json: String,
    /// Cap on optimisation steps per epoch (quick runs); `None` = the whole training set.
    pub max_steps_per_epoch: Option<usize>,
    /// Set from another thread to stop after the current step; the summary says `cancelled`.
    pub cancel: Option<Arc<AtomicBool>>,
}

impl Default for TrainOptions {
    /// The paper's settings (§V.A): batch 10, learning rate 1e-4, 50 epochs.
    fn default() -> Self {
        Self {
            epochs: 50,
            batch_size: 10,
            learning_rate: 1e-4,
            schedule: LrSchedule::Constant,
            crop_size: Some(512),
            loss: Cost::default(),
            seed: 42,
            backend: Backend::Flex,
            devices: 1,
            out_dir: PathBuf::from("runs/vh-hfcn"),
            resume: false,
            init: None,
            augment: AugmentOptions::default(),
            class_table_json: "null".into(),
            max_steps_per_epoch: None,
            cancel: None,
        }
    }
}

/// How the learning rate moves over the run (the paper keeps it constant).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LrSchedule {
    Constant,
    /// Half a cosine from the initial rate down to `final_rate` at the last step of the last
    /// epoch: long runs settle without hand-stepping the rate down.
    Cosine { final_rate: f64 },
}

impl LrSchedule {
    /// Rate for step `step` (0-based) of `total` steps, starting from `initial`.
    pub fn rate(self, initial: f64, step: usize, total: usize) -> f64 {
        match self {
            LrSchedule::Constant => initial,
            LrSchedule::Cosine { final_rate } => {
                let progress = step as f64 / total.saturating_sub(1).max(1) as f64;
                final_rate
                    + 0.5 * (initial - final_rate) * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
            }
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum TrainEvent {
    Step {
        epoch: usize,
        step: usize,
        steps_per_epoch: usize,
        loss: f64,
        images_per_sec: f64,
    },
    Validated {
        epoch: usize,
        miou: Option<f64>,
        per_class_iou: [Option<f64>; NUM_CLASSES],
    },
    Checkpoint {
        path: PathBuf,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Epochs finished, counting those of a resumed run (1-based numbering).
    pub epochs_completed: usize,
    pub last_train_loss: Option<f64>,
    pub best_epoch: Option<usize>,
    pub best_miou: Option<f64>,
    pub last_checkpoint: Option<PathBuf>,
    /// Written only when there is a validation set.
    pub best_checkpoint: Option<PathBuf>,
    /// The checkpoint the run started from (`TrainOptions::init`; a resumed run's is the
    /// one its first part started from, as recorded in its resume state).
    pub init: Option<PathBuf>,
    pub cancelled: bool,
}

/// Progress saved with the resume state.
#[derive(Debug, Serialize, Deserialize)]
struct ResumeState {
    config: ModelConfig,
    epochs_completed: usize,
    best_epoch: Option<usize>,
    best_miou: Option<f64>,
    /// Absolute, so that a run resumed from another folder finds it.
    #[serde(default)]
    init: Option<PathBuf>,
}

/// Whether `train` can train a model of `config`: a valid config predicting the PSV classes.
pub fn check_trainable(config: &ModelConfig) -> anyhow::Result<()> {
    config.validate()?;
    ensure!(
        config.num_classes == NUM_CLASSES,
        "num_classes is {}, training needs {NUM_CLASSES} (the PSV class table)",
        config.num_classes
    );
    Ok(())
}

pub fn train(
    config: &ModelConfig,
    options: &TrainOptions,
    train: &dyn SampleSource,
    val: &dyn SampleSource,
    on_event: &mut dyn FnMut(TrainEvent),
) -> anyhow::Result<TrainSummary> {
    check_trainable(config)?;
    ensure!(!train.is_empty(), "the training set is empty");
    ensure!(options.batch_size > 0, "batch_size must be at least 1");
    ensure!(options.epochs > 0, "the number of epochs must be at least 1");
    ensure!(options.devices > 0, "the number of devices must be at least 1");
    ensure!(
        options.devices <= options.batch_size,
        "{} devices need a batch of at least {} images, one for each (the batch is {})",
        options.devices,
        options.devices,
        options.batch_size
    );
    // Before any data is read: a device that is refused needs no validation samples.
    let devices = options.backend.devices(options.devices);
    let base_device = devices[0].clone();
    // A CPU backend lists its one device N times: check each device once.
    let mut distinct = devices.clone();
    distinct.dedup();
    for device in &distinct {
        super::backend::check_long_reductions(device)?;
    }
    // A broken sample would otherwise surface mid-epoch (training) or after a whole epoch
    // (validation), hours into a run. Reading them all costs about as much as a few steps.
    for (source, role) in [(train, "training"), (val, "validation")] {
        for index in 0..source.len() {
            load_sample(source, index, role)?;
        }
    }

    base_device.seed(options.seed);
    let device = base_device.clone().autodiff();
    let parallel = (devices.len() > 1).then(|| DataParallel::new(devices.iter().map(|d| d.clone().autodiff()).collect()));
    let mut model = SegmentationNet::new(config, &device);
    if let Some(path) = &options.init {
        let (initial, info) = super::weights::load_checkpoint(path, &device)?;
        ensure!(info.config.same_network(config), "{}: its model config differs from the one being trained", path.display());
        model = initial;
    }
    // Created once the inputs are known to be good, so a failed start leaves no empty run;
    // a resumed run has it already (and without it there is nothing to resume).
    if !options.resume {
        std::fs::create_dir_all(resume_dir(&options.out_dir))
            .with_context(|| format!("cannot create output folder {}", options.out_dir.display()))?;
    }
    let mut optimizer = AdamConfig::new().init();
    let mut summary = TrainSummary {
        epochs_completed: 0,
        last_train_loss: None,
        best_epoch: None,
        best_miou: None,
        last_checkpoint: None,
        best_checkpoint: None,
        init: options.init.as_ref().map(|path| path.canonicalize().unwrap_or_else(|_| path.clone())),
        cancelled: false,
    };
    if options.resume {
        let state;
        (model, optimizer, state) = load_resume_state(&options.out_dir, config, model, optimizer)?;
        summary.epochs_completed = state.epochs_completed;
        summary.best_epoch = state.best_epoch;
        summary.best_miou = state.best_miou;
        summary.init = state.init;
        // Written before the state each epoch, so they hold the epochs it names; a run cut
        // off after its last epoch has no epoch left to write them again.
        let existing = |name: &str| Some(options.out_dir.join(name)).filter(|path| path.is_file());
        summary.last_checkpoint = existing("last.safetensors");
        summary.best_checkpoint = existing("best.safetensors").filter(|_| state.best_epoch.is_some());
    }

    let steps_in_data = train.len().div_ceil(options.batch_size);
    let steps_per_epoch = options
        .max_steps_per_epoch
        .map_or(steps_in_data, |cap| cap.clamp(1, steps_in_data));
    for epoch in summary.epochs_completed + 1..=options.epochs {
        let mut order: Vec<usize> = (0..train.len()).collect();
        Rng::for_item(options.seed, 0, epoch as u64).shuffle(&mut order);
        let mut loss_sum = 0.0;
        for (step, indices) in order
            .chunks(options.batch_size)
            .take(steps_per_epoch)
            .enumerate()
        {
            if options
                .cancel
                .as_ref()
                .is_some_and(|flag| flag.load(Ordering::Relaxed))
            {
                summary.cancelled = true;
                return Ok(summary);
            }
            let started = Instant::now();
            let learning_rate = options.schedule.rate(
                options.learning_rate,
                (epoch - 1) * steps_per_epoch + step,
                options.epochs * steps_per_epoch,
            );
            let loss;
            (model, loss) = match &parallel {
                None => {
                    let (images, targets) = load_batch(train, indices, config, options, epoch, &device)?;
                    train_step(model, &mut optimizer, images, targets, learning_rate, options.loss)
                }
                Some(parallel) => {
                    let shards = load_shards(parallel, train, indices, config, options, epoch)?;
                    parallel.step(model, &mut optimizer, shards, learning_rate)?
                }
            };
            // Weights that produced a NaN or infinite loss are broken too: stop before any
            // checkpoint of them is saved.
            ensure!(
                loss.is_finite(),
                "epoch {epoch}, step {}: the loss is {loss} (learning rate {learning_rate:.3e}); \
                 the training diverged, try a lower --lr (nothing of this epoch was saved)",
                step + 1
            );
            loss_sum += loss;
            let images_per_sec = indices.len() as f64 / started.elapsed().as_secs_f64();
            on_event(TrainEvent::Step {
                epoch,
                step: step + 1,
                steps_per_epoch,
                loss,
                images_per_sec,
            });
        }
        let train_loss = loss_sum / steps_per_epoch as f64;
        summary.last_train_loss = Some(train_loss);

        let mut metrics = serde_json::json!({ "epoch": epoch, "train_loss": train_loss });
        let mut improved = false;
        if !val.is_empty() {
            let predictor = Predictor::new(model.clone(), config.clone(), base_device.clone());
            let matrix = evaluate(&predictor, val)?;
            let (miou, per_class_iou) = (matrix.miou(), matrix.iou());
            on_event(TrainEvent::Validated {
                epoch,
                miou,
                per_class_iou,
            });
            metrics["miou"] = serde_json::json!(miou);
            metrics["per_class_iou"] = serde_json::json!(per_class_iou);
            metrics["pixel_accuracy"] = serde_json::json!(matrix.pixel_accuracy());
            improved = miou.unwrap_or(0.0) > summary.best_miou.unwrap_or(f64::NEG_INFINITY);
            if improved {
                (summary.best_epoch, summary.best_miou) = (Some(epoch), Some(miou.unwrap_or(0.0)));
            }
        }

        let info = CheckpointInfo {
            config: config.clone(),
            class_table_json: options.class_table_json.clone(),
            metrics_json: metrics.to_string(),
        };
        let last = options.out_dir.join("last.safetensors");
        save_checkpoint(&last, &model, &info)?;
        on_event(TrainEvent::Checkpoint { path: last.clone() });
        summary.last_checkpoint = Some(last);
        if improved {
            let best = options.out_dir.join("best.safetensors");
            save_checkpoint(&best, &model, &info)?;
            on_event(TrainEvent::Checkpoint { path: best.clone() });
            summary.best_checkpoint = Some(best);
        }
        summary.epochs_completed = epoch;
        let state = ResumeState {
            config: config.clone(),
            epochs_completed: epoch,
            best_epoch: summary.best_epoch,
            best_miou: summary.best_miou,
            init: summary.init.clone(),
        };
        save_resume_state(&options.out_dir, &model, &optimizer, &state)?;
    }
    Ok(summary)
}

/// One optimisation step (forward, deep-supervised loss, backward, Adam); returns the loss.
pub fn train_step(
    model: SegmentationNet,
    optimizer: &mut ModuleOptimizer,
    images: Tensor<4>,
    targets: Tensor<4>,
    learning_rate: f64,
    cost: Cost,
) -> (SegmentationNet, f64) {
    let loss = total_loss(model.forward(images), targets, cost);
    let loss_value = loss.clone().into_scalar::<f64>();
    let gradients = GradientsParams::from_grads(loss.backward(), &model);
    (optimizer.step(learning_rate, model, gradients), loss_value)
}

/// Sample `index` of `source`, checked to have its label at the image's size.
pub(super) fn load_sample(source: &dyn SampleSource, index: usize, role: &str) -> anyhow::Result<(RgbImage, GrayImage)> {
    let (image, label) = source.load(index).with_context(|| format!("cannot load {role} sample {index}"))?;
    ensure!(
        image.dimensions() == label.dimensions(),
        "{role} sample {index}: image is {:?} but label is {:?}",
        image.dimensions(),
        label.dimensions()
    );
    Ok((image, label))
}

/// Confusion matrix of `predictor` over every sample, at each image's own resolution.
pub fn evaluate(
    predictor: &Predictor,
    samples: &dyn SampleSource,
) -> anyhow::Result<ConfusionMatrix> {
    let mut matrix = ConfusionMatrix::new();
    for index in 0..samples.len() {
        let (image, label) = load_sample(samples, index, "validation")?;
        let prediction = predictor.predict(&image)?;
        matrix
            .add_masks(label.as_raw(), prediction.as_raw())
            .with_context(|| format!("validation sample {index}"))?;
    }
    Ok(matrix)
}

/// Loads, augments and resizes one batch in parallel; each sample's randomness depends only
/// on (seed, epoch, sample index).
fn load_batch(
    source: &dyn SampleSource,
    indices: &[usize],
    config: &ModelConfig,
    options: &TrainOptions,
    epoch: usize,
    device: &Device,
) -> anyhow::Result<(Tensor<4>, Tensor<4>)> {
    let samples: Vec<(RgbImage, GrayImage)> = indices
        .par_iter()
        .map(|&index| {
            let (image, label) = load_sample(source, index, "training")?;
            let mut rng = Rng::for_item(options.seed, epoch as u64, index as u64);
            let (image, label) = augment(
                &image,
                &label,
                options.crop_size,
                &options.augment,
                &mut rng,
            );
            Ok((prepare_for_network(&image, config), label))
        })
        .collect::<anyhow::Result<_>>()?;
    let size = samples[0].0.dimensions();
    if let Some(index) = samples
        .iter()
        .position(|(image, _)| image.dimensions() != size)
    {
        bail!(
            "training sample {} has another size than the rest of its batch; set crop_size",
            indices[index]
        );
    }
    let (images, labels): (Vec<_>, Vec<_>) = samples.into_iter().unzip();
    let targets = label_targets(&labels, size, config.num_classes, device)?;
    Ok((images_to_tensor(&images, device), targets))
}

/// [`load_batch`] for each device's shard of the batch `indices`, on its device; each
/// sample is augmented as on one device.
fn load_shards(
    parallel: &DataParallel,
    source: &dyn SampleSource,
    indices: &[usize],
    config: &ModelConfig,
    options: &TrainOptions,
    epoch: usize,
) -> anyhow::Result<Vec<Shard>> {
    parallel
        .split(indices)
        .into_iter()
        .zip(parallel.devices())
        .map(|(part, device)| {
            let (images, targets) = load_batch(source, part, config, options, epoch, device)?;
            let share = part.len() as f64 / indices.len() as f64;
            Ok(Shard { images, targets, share, cost: options.loss })
        })
        .collect()
}

fn resume_dir(out_dir: &Path) -> PathBuf {
    out_dir.join("resume")
}

/// The model and optimizer files of one epoch's resume state.
fn resume_files(out_dir: &Path, epoch: usize) -> [PathBuf; 2] {
    let dir = resume_dir(out_dir);
    [dir.join(format!("model-{epoch}.bpk")), dir.join(format!("optimizer-{epoch}.bpk"))]
}

fn save_resume_state(
    out_dir: &Path,
    model: &SegmentationNet,
    optimizer: &ModuleOptimizer,
    state: &ResumeState,
) -> anyhow::Result<()> {
    let [model_path, optimizer_path] = resume_files(out_dir, state.epochs_completed);
    model
        .valid()
        .save_into(&mut BurnpackStore::from_file(&model_path).overwrite(true))
        .map_err(|error| anyhow::anyhow!("cannot save {}: {error}", model_path.display()))?;
    optimizer
        .save(&optimizer_path)
        .map_err(|error| anyhow::anyhow!("cannot save {}: {error}", optimizer_path.display()))?;
    let dir = resume_dir(out_dir);
    write_atomic(&dir.join("state.json"), serde_json::to_string_pretty(state)?.as_bytes())?;
    // Only now is the previous epoch's pair no longer needed.
    let current = [model_path, optimizer_path];
    for entry in std::fs::read_dir(&dir)?.flatten() {
        let path = entry.path();
        if path.extension().is_some_and(|e| e == "bpk") && !current.contains(&path) {
            std::fs::remove_file(&path).with_context(|| format!("cannot remove {}", path.display()))?;
        }
    }
    Ok(())
}

/// The config of the run in `out_dir` that `--resume` would continue, if it has one.
pub fn resumed_config(out_dir: &Path) -> Option<ModelConfig> {
    let text = std::fs::read_to_string(resume_dir(out_dir).join("state.json")).ok()?;
    serde_json::from_str::<ResumeState>(&text).ok().map(|state| state.config)
}

fn load_resume_state(
    out_dir: &Path,
    config: &ModelConfig,
    mut model: SegmentationNet,
    optimizer: ModuleOptimizer,
) -> anyhow::Result<(SegmentationNet, ModuleOptimizer, ResumeState)> {
    let state_path = resume_dir(out_dir).join("state.json");
    let text = std::fs::read_to_string(&state_path)
        .with_context(|| format!("nothing to resume: cannot read {}", state_path.display()))?;
    let state: ResumeState = serde_json::from_str(&text)
        .with_context(|| format!("corrupt resume state {}", state_path.display()))?;
    ensure!(
        state.config.same_network(config) && state.config.ground_cm_per_px() == config.ground_cm_per_px(),
        "{} was trained with another model config:\n{}",
        state_path.display(),
        state.config.to_json()
    );
    let [model_path, optimizer_path] = resume_files(out_dir, state.epochs_completed);
    model
        .load_from(&mut BurnpackStore::from_file(&model_path))
        .map_err(|error| anyhow::anyhow!("cannot load {}: {error}", model_path.display()))?;
    let optimizer = optimizer
        .load(&optimizer_path)
        .map_err(|error| anyhow::anyhow!("cannot load {}: {error}", optimizer_path.display()))?;
    Ok((model, optimizer, state))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::Architecture;
    use image::{Luma, Rgb};

    /// Grey images with white vertical stripes (class 2) and a yellow horizontal one (class 4),
    /// at positions that vary per sample.
    struct Stripes;

    impl SampleSource for Stripes {
        fn len(&self) -> usize {
            4
        }
        fn load(&self, index: usize) -> anyhow::Result<(RgbImage, GrayImage)> {
            let (size, offset) = (64, 7 * index as u32);
            let white = |x: u32| (x + offset) % 24 < 4;
            let yellow = |y: u32| (20 + offset..25 + offset).contains(&y);
            let image = RgbImage::from_fn(size, size, |x, y| match (yellow(y), white(x)) {
                (true, _) => Rgb([220, 190, 40]),
                (false, true) => Rgb([235, 235, 235]),
                _ => Rgb([90, 90, 90]),
            });
            let label = GrayImage::from_fn(size, size, |x, y| {
                Luma([if yellow(y) {
                    4
                } else if white(x) {
                    2
                } else {
                    0
                }])
            });
            Ok((image, label))
        }
    }

    fn options(dir: &Path, epochs: usize) -> TrainOptions {
        TrainOptions {
            epochs,
            batch_size: 2,
            learning_rate: 1e-2,
            crop_size: Some(48),
            augment: AugmentOptions::none(),
            out_dir: dir.to_path_buf(),
            class_table_json: r#"["background","parking_slot","white_solid","white_dashed","yellow_solid","yellow_dashed"]"#.into(),
            ..Default::default()
        }
    }

    fn config() -> ModelConfig {
        ModelConfig {
            arch: Architecture::VhHfcn,
            vh_kernel: 3,
            width: None,
            channels: Some([4, 8, 8, 16, 16]),
            input_scale: 1.0,
            // 10 cm per pixel: the 64 px stripes are 6.4 m lanes, long enough for solid lanes.
            cm_per_px: Some(10.0),
            ..Default::default()
        }
    }

    #[test]
    fn overfits_synthetic_stripes_and_resumes() {
        let dir = tempfile::tempdir().unwrap();
        let (mut losses, mut mious) = (Vec::new(), Vec::new());
        let mut record = |event: TrainEvent| match event {
            TrainEvent::Step { loss, .. } => losses.push(loss),
            TrainEvent::Validated { miou, .. } => mious.push(miou.unwrap()),
            TrainEvent::Checkpoint { .. } => {}
        };
        let summary = train(
            &config(),
            &options(dir.path(), 12),
            &Stripes,
            &Stripes,
            &mut record,
        )
        .unwrap();
        eprintln!("losses {losses:.3?}\nmIoU {mious:.3?}");
        assert!(
            losses[losses.len() - 2..].iter().sum::<f64>() < 0.5 * losses[..2].iter().sum::<f64>()
        );
        assert!(
            mious.last().unwrap() > &(mious[0] + 0.2),
            "mIoU did not rise: {mious:?}"
        );
        assert_eq!(summary.epochs_completed, 12);
        assert!(
            dir.path().join("best.safetensors").exists()
                && dir.path().join("last.safetensors").exists()
        );
        // only the last epoch's resume pair is kept, next to the state that names it
        let mut resume_files: Vec<String> = std::fs::read_dir(dir.path().join("resume"))
            .unwrap()
            .map(|entry| entry.unwrap().file_name().into_string().unwrap())
            .collect();
        resume_files.sort();
        assert_eq!(resume_files, ["model-12.bpk", "optimizer-12.bpk", "state.json"]);

        // resuming continues after epoch 12 from the saved weights and Adam state
        let mut resumed_mious = Vec::new();
        let options = TrainOptions {
            resume: true,
            ..options(dir.path(), 13)
        };
        let resumed = train(&config(), &options, &Stripes, &Stripes, &mut |event| {
            if let TrainEvent::Validated { miou, epoch, .. } = event {
                assert_eq!(epoch, 13);
                resumed_mious.push(miou.unwrap());
            }
        })
        .unwrap();
        assert_eq!(resumed.epochs_completed, 13);
        assert!(
            resumed_mious[0] > mious[0] + 0.2,
            "resumed run restarted from scratch: {resumed_mious:?}"
        );
    }

    #[test]
    fn learns_on_two_devices_and_refuses_more_devices_than_a_batch_has_images() {
        let dir = tempfile::tempdir().unwrap();
        let mut mious = Vec::new();
        let two_devices = TrainOptions { devices: 2, ..options(dir.path(), 12) };
        let summary = train(&config(), &two_devices, &Stripes, &Stripes, &mut |event| {
            if let TrainEvent::Validated { miou, .. } = event {
                mious.push(miou.unwrap());
            }
        })
        .unwrap();
        assert_eq!(summary.epochs_completed, 12);
        assert!(mious.last().unwrap() > &(mious[0] + 0.2), "mIoU did not rise on two devices: {mious:?}");

        let three_devices = TrainOptions { devices: 3, ..options(dir.path(), 1) };
        let error = train(&config(), &three_devices, &Stripes, &Stripes, &mut |_| {}).unwrap_err();
        assert!(error.to_string().contains("3 devices need a batch of at least 3 images"), "{error}");
    }

    #[test]
    fn cosine_schedule_falls_from_initial_to_final_rate() {
        let cosine = LrSchedule::Cosine { final_rate: 1e-5 };
        let rates: Vec<f64> = (0..101).map(|step| cosine.rate(1e-3, step, 101)).collect();
        assert!((rates[0] - 1e-3).abs() < 1e-12 && (rates[100] - 1e-5).abs() < 1e-12);
        // half way down the cosine: the mean of the two rates
        assert!((rates[50] - (1e-3 + 1e-5) / 2.0).abs() < 1e-12);
        assert!(rates.windows(2).all(|pair| pair[1] < pair[0]));
        assert_eq!(LrSchedule::Constant.rate(3e-4, 77, 100), 3e-4);
        // a one-step run and steps past the end stay finite and at the final rate
        assert_eq!(cosine.rate(1e-3, 0, 1), 1e-3);
        assert!((cosine.rate(1e-3, 500, 101) - 1e-5).abs() < 1e-12);
    }

    #[test]
    fn resume_without_state_or_with_another_config_fails_clearly() {
        let dir = tempfile::tempdir().unwrap();
        let options = TrainOptions {
            resume: true,
            ..options(dir.path(), 1)
        };
        let message = format!(
            "{:#}",
            train(&config(), &options, &Stripes, &Stripes, &mut |_| {}).unwrap_err()
        );
        assert!(
            message.contains("nothing to resume") && message.contains("state.json"),
            "{message}"
        );

        train(
            &config(),
            &TrainOptions {
                resume: false,
                ..options.clone()
            },
            &Stripes,
            &Stripes,
            &mut |_| {},
        )
        .unwrap();
        let other = ModelConfig {
            vh_kernel: 5,
            ..config()
        };
        let message = format!(
            "{:#}",
            train(&other, &options, &Stripes, &Stripes, &mut |_| {}).unwrap_err()
        );
        assert!(message.contains("another model config"), "{message}");
    }

    /// Validation samples, the last of them unreadable.
    struct BrokenLast;

    impl SampleSource for BrokenLast {
        fn len(&self) -> usize {
            3
        }
        fn load(&self, index: usize) -> anyhow::Result<(RgbImage, GrayImage)> {
            anyhow::ensure!(index < 2, "images/broken.jpg: cannot decode image");
            Stripes.load(index)
        }
    }

    #[test]
    fn a_broken_validation_sample_stops_training_before_it_starts() {
        let dir = tempfile::tempdir().unwrap();
        let mut steps = 0;
        let error = train(&config(), &options(dir.path(), 1), &Stripes, &BrokenLast, &mut |event| {
            steps += usize::from(matches!(event, TrainEvent::Step { .. }));
        })
        .unwrap_err();
        assert!(format!("{error:#}").contains("validation sample 2") && format!("{error:#}").contains("broken.jpg"), "{error:#}");
        assert_eq!(steps, 0);
        assert!(!dir.path().join("resume").exists());
    }
}
