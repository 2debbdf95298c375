use super::progress;
use clap::Args;
use psvmark::assets::default_model_path;
use psvmark::model::backend::Backend;
use psvmark::model::finetune::{FinetuneEvent, FinetuneRequest, FinetuneSettings, can_resume, finetune, next_model_path, run_dir};
use psvmark::model::train::TrainEvent;
use psvmark::report::percent;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub struct FinetuneArgs {
    /// Dataset folder; its accepted and done labels train (never the test split)
    #[arg(long)]
    data: PathBuf,
    /// Model to start from; default: the bundled model
    #[arg(long)]
    model: Option<PathBuf>,
    /// Checkpoint to write; default: <data>/models/<dataset>-<n>.safetensors with the next free n
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    settings: SettingsArgs,
    /// Start afresh even when an interrupted run of --out could go on
    #[arg(long)]
    restart: bool,
    #[arg(long, default_value = "flex")]
    backend: Backend,
}

/// The fine-tune settings on the command line (`finetune`, `bench-loop`), defaulting to
/// [`FinetuneSettings::default`].
#[derive(Args)]
pub struct SettingsArgs {
    #[arg(long, default_value_t = FinetuneSettings::default().epochs)]
    epochs: usize,
    #[arg(long, default_value_t = FinetuneSettings::default().batch_size)]
    batch: usize,
    /// Adam learning rate at the start (cosine down to a tenth of it)
    #[arg(long, default_value_t = FinetuneSettings::default().learning_rate)]
    lr: f64,
    /// Random training crop, in pixels
    #[arg(long, default_value_t = FinetuneSettings::default().crop)]
    crop: u32,
    /// Share of the finished images held back to validate when there is no val split
    #[arg(long, default_value_t = FinetuneSettings::default().val_share)]
    val_share: f64,
    /// Share of the start model in the weights written (the last epoch is blended into it);
    /// 0 keeps the epoch with the best validation mIoU instead
    #[arg(long, default_value_t = FinetuneSettings::default().start_share)]
    start_share: f64,
    /// Sweep the logit offsets on the validation images afterwards (off by default: on a
    /// handful of images the sweep fits them, not the domain)
    #[arg(long)]
    calibrate: bool,
    /// Adapt the start model's batch norms to the dataset's images first (`psvmark adapt`),
    /// and start from the adapted model when it scores better on the validation images
    #[arg(long)]
    adapt: bool,
    #[arg(long, default_value_t = FinetuneSettings::default().seed)]
    seed: u64,
}

impl SettingsArgs {
    pub fn settings(&self) -> FinetuneSettings {
        FinetuneSettings {
            epochs: self.epochs,
            batch_size: self.batch,
            learning_rate: self.lr,
            crop: self.crop,
            val_share: self.val_share,
            start_share: self.start_share,
            calibrate: self.calibrate,
            adapt: self.adapt,
            seed: self.seed,
        }
    }
}

pub fn run(args: FinetuneArgs) -> anyhow::Result<ExitCode> {
    let out = args.out.clone().unwrap_or_else(|| next_model_path(&args.data));
    anyhow::ensure!(!out.is_dir(), "{}: is a folder; --out names the checkpoint file to write", out.display());
    let settings = args.settings.settings();
    let resume = !args.restart && can_resume(&out);
    if resume {
        println!("going on with the interrupted run in {} (--restart starts afresh)", run_dir(&out).display());
    }
    let request = FinetuneRequest {
        root: args.data.clone(),
        base_model: args.model.clone().unwrap_or_else(default_model_path),
        out,
        settings,
        backend: args.backend,
        resume,
        cancel: None,
    };
    let bar = progress::bar(0, "epoch");
    let outcome = finetune(&request, &mut |event| match event {
        FinetuneEvent::Started { set, .. } => bar.suspend(|| {
            let validation = if set.val_from_split { "the val split" } else { "held back" };
            println!("fine-tuning on {} finished images, validating on {} ({validation})", set.train.len(), set.val.len());
        }),
        FinetuneEvent::Train(TrainEvent::Step { epoch, step, steps_per_epoch, loss, images_per_sec }) => {
            bar.set_length(steps_per_epoch as u64);
            bar.set_position(step as u64);
            bar.set_message(format!("epoch {epoch} loss {loss:.4} {images_per_sec:.1} img/s"));
        }
        FinetuneEvent::Train(TrainEvent::Validated { epoch, miou, .. }) => bar.suspend(|| println!("epoch {epoch}: val mIoU {} %", percent(miou))),
        FinetuneEvent::Train(TrainEvent::Checkpoint { .. }) => {}
        FinetuneEvent::Calibrating { done, total } | FinetuneEvent::Adapting { done, total } => {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            bar.set_message(if matches!(event, FinetuneEvent::Adapting { .. }) { "adapting" } else { "calibrating" });
        }
    })?;
    bar.finish_and_clear();
    if let Some(adaptation) = &outcome.adaptation {
        println!("{}", adaptation.summary());
    }
    if let Some((before, after)) = outcome.calibration {
        println!("calibrated on the validation images: mIoU {} % -> {} %", percent(before), percent(after));
    }
    let model = outcome.model.as_ref().expect("a fine-tune without a cancel flag finishes");
    println!("wrote {} ({}; {:.0} s)", model.display(), outcome.summary(), outcome.seconds);
    Ok(ExitCode::SUCCESS)
}
