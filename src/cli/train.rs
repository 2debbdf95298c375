use super::progress;
use anyhow::Context;
use clap::Args;
use psvmark::ClassTable;
use psvmark::model::augment::AugmentOptions;
use psvmark::model::backend::Backend;
use psvmark::model::config::ModelConfig;
use psvmark::model::data::DatasetSamples;
use psvmark::model::loss::{Cost, LossKind};
use psvmark::model::train::{LrSchedule, SampleSource, TrainEvent, TrainOptions, check_trainable, train};
use psvmark::report::percent;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct TrainArgs {
    /// Dataset folder (images/, masks/ or labels/, splits/; 6:1:3 when splits/ is absent);
    /// repeat it to train on a mix (the train splits together, validated on the val splits together)
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Show each train image of a --data folder N times an epoch (DIR=N, repeatable), to weigh
    /// a small real set against a large synthetic one; each showing is augmented afresh
    #[arg(long = "repeat", value_name = "DIR=N", value_parser = parse_repeat)]
    repeats: Vec<(PathBuf, usize)>,
    /// Model config JSON (see configs/)
    #[arg(long)]
    config: PathBuf,
    /// Run folder: best.safetensors, last.safetensors, resume/
    #[arg(long)]
    out: PathBuf,
    /// Epochs (paper: 50)
    #[arg(long, default_value_t = TrainOptions::default().epochs, value_parser = at_least_one())]
    epochs: usize,
    /// Batch size (paper: 10)
    #[arg(long, default_value_t = TrainOptions::default().batch_size, value_parser = at_least_one())]
    batch: usize,
    /// Adam learning rate (paper: 1e-4)
    #[arg(long, default_value_t = TrainOptions::default().learning_rate)]
    lr: f64,
    /// Learning-rate schedule: constant (paper) or cosine (from --lr down to --lr-final)
    #[arg(long, default_value = "constant")]
    lr_schedule: String,
    /// Final learning rate of the cosine schedule
    #[arg(long, default_value_t = 1e-5)]
    lr_final: f64,
    /// flex (default, fast CPU), ndarray, or wgpu / cuda in a build with that feature
    #[arg(long, default_value = "flex")]
    backend: Backend,
    /// Train on N devices at once with burn's multi-device data parallelism: each step's
    /// batch is cut into N shards, their gradients summed (GPUs 0..N with cuda; on a CPU
    /// backend, N workers on its one device)
    #[arg(long, default_value_t = 1, value_parser = at_least_one())]
    devices: usize,
    /// Continue from the run folder's last completed epoch
    #[arg(long)]
    resume: bool,
    /// Start from a checkpoint's weights (same config), with a fresh optimizer
    #[arg(long, conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Random square crop at full resolution, in pixels (0 = whole images)
    #[arg(long, default_value_t = 512)]
    crop: u32,
    /// Cost function: paper (class-weighted squared error, Eq. 1-2) or ce (weighted cross-entropy)
    #[arg(long, default_value = "paper")]
    loss: String,
    /// Class weight = proportion^-power (paper: 1.0; 0.5 = inverse square root; 0 = unweighted)
    #[arg(long, default_value_t = Cost::default().class_weight_power)]
    class_weight_power: f32,
    /// Weight λ of each of the five pre-output costs in Eq. 1 (paper: 1.0)
    #[arg(long, default_value_t = Cost::default().pre_output_weight)]
    pre_output_weight: f32,
    /// Seed of the weight initialisation, the sample order and the augmentation
    #[arg(long, default_value_t = TrainOptions::default().seed)]
    seed: u64,
    /// Cap on steps per epoch (quick experiments)
    #[arg(long, value_parser = at_least_one())]
    max_steps: Option<usize>,
    /// Turn half of the crops by an angle uniform in ±DEG (0 = never, the default): rows of
    /// slots at an angle to the view, as real lots show them where the car stands askew
    #[arg(long, value_name = "DEG", default_value_t = 0.0)]
    rotate: f64,
}

fn parse_repeat(text: &str) -> Result<(PathBuf, usize), String> {
    let (dir, times) = text.rsplit_once('=').ok_or_else(|| format!("`{text}`: expected DIR=N"))?;
    match times.parse::<usize>() {
        Ok(times) if times >= 1 => Ok((PathBuf::from(dir), times)),
        _ => Err(format!("`{text}`: N must be a whole number >= 1")),
    }
}

/// How many times each --data folder's train split is listed: 1 unless --repeat names it.
fn repeat_counts(data: &[PathBuf], repeats: &[(PathBuf, usize)]) -> anyhow::Result<Vec<usize>> {
    for (dir, _) in repeats {
        anyhow::ensure!(data.contains(dir), "--repeat {}: not one of the --data folders", dir.display());
    }
    Ok(data.iter().map(|root| repeats.iter().rev().find(|(dir, _)| dir == root).map_or(1, |(_, times)| *times)).collect())
}

fn at_least_one() -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::new().range(1..)
}

pub fn run(args: TrainArgs) -> anyhow::Result<ExitCode> {
    let config = ModelConfig::from_json_file(&args.config)?;
    check_trainable(&config).with_context(|| format!("{}", args.config.display()))?;
    let classes = ClassTable::for_datasets(&args.data)?;
    let train_set = DatasetSamples::splits_repeated(&args.data, &repeat_counts(&args.data, &args.repeats)?, "train", &classes)?;
    let val_set = DatasetSamples::splits(&args.data, "val", &classes)?;
    // The ground scale it learns: the config's, else the starting checkpoint's or the resumed
    // run's, else the first dataset's; every dataset is resampled to it.
    let mut config = config;
    let resumed = args.resume.then(|| psvmark::model::train::resumed_config(&args.out)).flatten();
    let learnt = match (config.cm_per_px, &args.init, resumed) {
        (Some(cm_per_px), _, _) => cm_per_px,
        (None, Some(init), _) => psvmark::model::weights::read_checkpoint_info(init)?.config.ground_cm_per_px(),
        (None, None, Some(resumed)) => resumed.ground_cm_per_px(),
        (None, None, None) => train_set.first_ground_scale().unwrap_or(psvmark::ground_scale::PSV_CM_PER_PX),
    };
    config.cm_per_px = Some(learnt);
    let (train_set, val_set) = (train_set.at_ground_scale(learnt), val_set.at_ground_scale(learnt));
    let kind = match args.loss.as_str() {
        "paper" => LossKind::PaperWeightedL2,
        "ce" => LossKind::CrossEntropy,
        other => anyhow::bail!("unknown loss `{other}` (expected paper or ce)"),
    };
    anyhow::ensure!(args.lr.is_finite() && args.lr > 0.0, "--lr must be a positive number, not {}", args.lr);
    anyhow::ensure!(args.lr_final.is_finite() && args.lr_final >= 0.0, "--lr-final must be a number >= 0, not {}", args.lr_final);
    let schedule = match args.lr_schedule.as_str() {
        "constant" => LrSchedule::Constant,
        "cosine" => LrSchedule::Cosine { final_rate: args.lr_final },
        other => anyhow::bail!("unknown --lr-schedule `{other}` (expected constant or cosine)"),
    };
    anyhow::ensure!((0.0..=1.0).contains(&args.class_weight_power), "--class-weight-power must be in 0..=1");
    anyhow::ensure!(
        args.pre_output_weight.is_finite() && args.pre_output_weight >= 0.0,
        "--pre-output-weight must be a number >= 0, not {}",
        args.pre_output_weight
    );
    anyhow::ensure!((0.0..=45.0).contains(&args.rotate), "--rotate must be an angle from 0 to 45 degrees, not {}", args.rotate);
    let loss = Cost { kind, class_weight_power: args.class_weight_power, pre_output_weight: args.pre_output_weight };
    let options = TrainOptions {
        epochs: args.epochs,
        batch_size: args.batch,
        learning_rate: args.lr,
        schedule,
        crop_size: (args.crop > 0).then_some(args.crop),
        loss,
        seed: args.seed,
        backend: args.backend,
        devices: args.devices,
        out_dir: args.out.clone(),
        resume: args.resume,
        init: args.init.clone(),
        class_table_json: serde_json::to_string(&classes)?,
        max_steps_per_epoch: args.max_steps,
        augment: AugmentOptions { rotation_probability: if args.rotate > 0.0 { 0.5 } else { 0.0 }, max_rotation_deg: args.rotate, ..AugmentOptions::default() },
        ..TrainOptions::default()
    };
    println!(
        "training {} images, validating on {} ({:?} x {}, {} epochs, batch {}, lr {} {}, at {learnt:.3} cm per pixel)",
        train_set.len(),
        val_set.len(),
        args.backend,
        args.devices,
        args.epochs,
        args.batch,
        args.lr,
        args.lr_schedule
    );
    let bar = progress::bar(0, "epoch");
    let summary = train(&config, &options, &train_set, &val_set, &mut |event| match event {
        TrainEvent::Step { epoch, step, steps_per_epoch, loss, images_per_sec } => {
            bar.set_length(steps_per_epoch as u64);
            bar.set_position(step as u64);
            bar.set_message(format!("epoch {epoch} loss {loss:.4} {images_per_sec:.1} img/s"));
        }
        TrainEvent::Validated { epoch, miou, per_class_iou } => {
            let per_class: Vec<String> = per_class_iou.iter().map(|v| percent(*v)).collect();
            bar.suspend(|| println!("epoch {epoch}: val mIoU {} % (per class {})", percent(miou), per_class.join(" ")));
        }
        TrainEvent::Checkpoint { path } => bar.suspend(|| println!("saved {}", path.display())),
    })?;
    bar.finish_and_clear();
    println!(
        "done: {} epochs, best val mIoU {} % at epoch {}, last loss {}",
        summary.epochs_completed,
        percent(summary.best_miou),
        summary.best_epoch.map_or("–".into(), |e| e.to_string()),
        summary.last_train_loss.map_or("–".into(), |l| format!("{l:.4}"))
    );
    Ok(ExitCode::SUCCESS)
}
