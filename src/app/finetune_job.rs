//! A fine-tune running on a worker thread for the Models tab: its events become plain
//! state the panel draws (progress, time left, the loss and validation curves), and the
//! flag the Cancel button sets. See [`crate::model::finetune`].

use crate::model::finetune::{FinetuneEvent, FinetuneOutcome, FinetuneRequest, finetune};
use crate::model::train::TrainEvent;
use super::models::checkpoint_info;
use crate::model::weights::CheckpointInfo;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::Instant;

/// How a fine-tune ended, and the info of the checkpoint it wrote.
struct Finished {
    outcome: Result<FinetuneOutcome, String>,
    model_info: Option<Result<CheckpointInfo, String>>,
}

enum Message {
    Event(FinetuneEvent),
    /// Boxed: it comes once, after thousands of small events.
    Done(Box<Finished>),
}

pub struct FinetuneJob {
    /// The checkpoint it writes.
    pub out: PathBuf,
    pub train_images: usize,
    pub val_images: usize,
    pub epochs: usize,
    pub steps_per_epoch: usize,
    /// Optimisation steps done, over all epochs (a resumed run starts past 0).
    pub steps_done: usize,
    /// Training loss by step: the chart's line.
    pub losses: Vec<[f64; 2]>,
    /// Validation mIoU (percent) by epoch, at the step it was measured.
    pub val_miou: Vec<[f64; 2]>,
    /// `done` of `total` images of the batch-norm adaptation while it runs (before training).
    pub adapting: Option<(usize, usize)>,
    /// `done` of `total` image passes of the calibration, once it runs.
    pub calibrating: Option<(usize, usize)>,
    /// How it ended; `None` while it runs.
    pub outcome: Option<Result<FinetuneOutcome, String>>,
    /// The written checkpoint's info, read by the worker once it was done.
    pub model_info: Option<Result<CheckpointInfo, String>>,
    /// The longest frame the app drew while it ran (eframe's CPU time of a frame), in ms:
    /// how responsive the app stayed.
    pub slowest_frame_ms: Option<f32>,
    started: Instant,
    /// Steps done when this job started (a resumed run's earlier epochs), and when.
    first_step: Option<(usize, Instant)>,
    cancel: Arc<AtomicBool>,
    messages: Receiver<Message>,
}

impl FinetuneJob {
    pub fn start(mut request: FinetuneRequest) -> Self {
        let (sender, messages) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        request.cancel = Some(cancel.clone());
        let mut job = Self {
            out: request.out.clone(),
            train_images: 0,
            val_images: 0,
            epochs: request.settings.epochs,
            steps_per_epoch: 0,
            steps_done: 0,
            losses: Vec::new(),
            val_miou: Vec::new(),
            adapting: None,
            calibrating: None,
            outcome: None,
            model_info: None,
            slowest_frame_ms: None,
            started: Instant::now(),
            first_step: None,
            cancel,
            messages,
        };
        let spawned = std::thread::Builder::new().name("psvmark-finetune".into()).spawn(move || {
            let events = sender.clone();
            let result = finetune(&request, &mut |event| {
                let _ = events.send(Message::Event(event));
            });
            // The new checkpoint's info and fingerprint (remembered for the prediction
            // cache) are read here, not in a frame of the UI thread.
            let model = result.as_ref().ok().and_then(|outcome| outcome.model.as_deref());
            let info = model.map(checkpoint_info);
            if let Some(model) = model {
                let _ = crate::model::cache::fingerprint(model);
            }
            let _ = sender.send(Message::Done(Box::new(Finished { outcome: result.map_err(|e| format!("{e:#}")), model_info: info })));
        });
        if let Err(error) = spawned {
            job.outcome = Some(Err(format!("cannot start a worker thread: {error}")));
        }
        job
    }

    pub fn is_running(&self) -> bool {
        self.outcome.is_none()
    }

    /// Asks the worker to stop after the step it is on; the epochs completed stay resumable.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    pub fn is_cancelling(&self) -> bool {
        self.cancel.load(Ordering::Relaxed) && self.is_running()
    }

    pub fn total_steps(&self) -> usize {
        self.epochs * self.steps_per_epoch
    }

    /// Share of the training done, 0..1.
    pub fn fraction(&self) -> f32 {
        if self.total_steps() == 0 { 0.0 } else { self.steps_done as f32 / self.total_steps() as f32 }
    }

    /// Seconds left, from the pace of the steps this job ran (validation included).
    pub fn seconds_left(&self) -> Option<f64> {
        let (first, at) = self.first_step?;
        let ran = self.steps_done.checked_sub(first).filter(|&n| n > 0)?;
        let per_step = at.elapsed().as_secs_f64() / ran as f64;
        Some(per_step * self.total_steps().saturating_sub(self.steps_done) as f64)
    }

    pub fn seconds_running(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Takes in what the worker sent since the last frame, and the last frame's CPU time
    /// when the platform measured it. Returns the outcome when it has just finished.
    pub fn poll(&mut self, frame_ms: Option<f32>) -> Option<&Result<FinetuneOutcome, String>> {
        if let Some(ms) = frame_ms.filter(|_| self.is_running()) {
            self.slowest_frame_ms = Some(self.slowest_frame_ms.map_or(ms, |slowest| slowest.max(ms)));
        }
        let mut finished = false;
        for message in self.messages.try_iter().collect::<Vec<_>>() {
            match message {
                Message::Event(event) => self.take(event),
                Message::Done(done) => {
                    let Finished { outcome, model_info } = *done;
                    self.outcome = Some(outcome);
                    self.model_info = model_info;
                    finished = true;
                }
            }
        }
        if finished { self.outcome.as_ref() } else { None }
    }

    fn take(&mut self, event: FinetuneEvent) {
        match event {
            FinetuneEvent::Started { set, steps_per_epoch } => {
                (self.train_images, self.val_images, self.steps_per_epoch) = (set.train.len(), set.val.len(), steps_per_epoch);
                self.adapting = None;
            }
            FinetuneEvent::Train(TrainEvent::Step { epoch, step, steps_per_epoch, loss, .. }) => {
                self.steps_per_epoch = steps_per_epoch;
                self.steps_done = (epoch - 1) * steps_per_epoch + step;
                self.first_step.get_or_insert((self.steps_done - 1, Instant::now()));
                self.losses.push([self.steps_done as f64, loss]);
            }
            FinetuneEvent::Train(TrainEvent::Validated { miou, .. }) => {
                if let Some(miou) = miou {
                    self.val_miou.push([self.steps_done as f64, miou * 100.0]);
                }
            }
            FinetuneEvent::Train(TrainEvent::Checkpoint { .. }) => {}
            FinetuneEvent::Calibrating { done, total } => self.calibrating = Some((done, total)),
            FinetuneEvent::Adapting { done, total } => self.adapting = Some((done, total)),
        }
    }
}
